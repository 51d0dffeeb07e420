"""Property-based robustness (Hypothesis): every valid stack gets an answer or a clear refusal from every model,
within a time bound, finite, non-negative, with R + T ≤ 1 and a profile that integrates to its total; every
malformed input is refused with one line naming the field. Bounded in examples so CI stays fast; a failure prints Hypothesis' seed and reproduction blob.
The long run is ``scripts/fuzz.py`` (README "Robustness"). Failures found so far are kept as explicit examples.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from multilayer_skin.addon.cli import main
from multilayer_skin.addon.errors import InputError
from multilayer_skin.addon.physics.layers import LIMITS, Layer, Stack
from multilayer_skin.addon.physics.models import MODELS, get_model
from multilayer_skin.addon.physics.stackfile import stack_from_dict, stack_to_dict
from multilayer_skin.addon.studies.robustness import RANGES, run_case, violations

#: time bound per case (s): the fast models answer in milliseconds, the slowest transport case seen took 6 s
SECONDS = {"multipole": 10, "dipole": 10, "multipole-ad": 10, "pbd": 20, "pbd-ad": 20, "transport": 60}
EXAMPLES = {"multipole": 60, "dipole": 40, "multipole-ad": 40, "pbd": 25, "pbd-ad": 25, "transport": 10}
#: Derandomized: every CI run tries the same examples (a gate must not depend on luck); scripts/fuzz.py explores.
FUZZ = settings(deadline=None, print_blob=True, derandomize=True,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])


def log_uniform(lo: float, hi: float):
    return st.floats(math.log10(lo), math.log10(hi)).map(lambda x: 10.0 ** x)


@st.composite
def layer_rows(draw, last: bool):
    d = math.inf if last and draw(st.booleans()) else draw(log_uniform(*RANGES["thickness_mm"]))
    return (draw(log_uniform(*RANGES["sigma_a"])), draw(log_uniform(*RANGES["sigma_s"])),
            draw(st.floats(*RANGES["g"])), d, draw(st.floats(*RANGES["eta"])))


@st.composite
def stacks(draw):
    n = draw(st.integers(1, 3))
    rows = [draw(layer_rows(i == n - 1)) for i in range(n)]
    if draw(st.booleans()):  # half the stacks share one index (what the one-index models need)
        rows = [(*r[:4], rows[0][4]) for r in rows]
    rough = draw(st.one_of(st.just(0.0), st.floats(0.0, 1.0)))  # half smooth, half a rough top face
    return (tuple(rows), draw(st.floats(*RANGES["outside_eta"])), draw(st.floats(*RANGES["below_eta"])), rough)


def build(case) -> Stack:
    rows, above, below, *rough = case
    return Stack(tuple(Layer.create([sa], sigma_s=[ss], g=[g], thickness_mm=d, eta=eta, name=f"layer{i + 1}")
                       for i, (sa, ss, g, d, eta) in enumerate(rows)), above, below,
                 roughness=rough[0] if rough else 0.0)


#: failures found by the fuzz runs (issue #19), kept as regression cases
REGRESSIONS = [
    # adding-doubling never converged with the layer less dense than the medium above (hang > 120 s)
    (((0.1, 10.0, 0.5, math.inf, 1.002),), 1.381, 1.0),
    # pbd: a δ-Eddington shift longer than the next (thin) layer put sources below it → NaN in the spline
    (((6.8634828318730425e-06, 36.957841433910424, 0.18972259931322488, 0.003579475837239404, 1.4253172833560952),
      (1.9477556072718525e-06, 0.2020728628253221, 0.16586235994070753, 0.02940581969264018, 1.4253172833560952),
      (0.05591860422677743, 0.7866023299824999, 0.7316882452028074, 0.23849696597084313, 1.4253172833560952)),
     1.2845314791348268, 1.1598477066713782),
    # transport: T of an optically thick slab (τ = 200) as the difference of (R + T) and (R − T) from its
    # eigenmodes came out −5e-88 (the true ~8e-85); the mirror-image amplitudes are now formed without it
    (((100.0, 100.0, 0.0, 1.0, 1.0), (1.0, 1.0, 0.0, 1.0, 1.0)), 1.0, 1.0),
    # transport: OverflowError in the δ-M beam ratio of a thick forward-scattering layer
    (((0.01, 100.0, 0.9, 30.0, 1.4),), 1.0, 1.0),
    # pbd: negative diffuse reflectance (κ correction larger than the diffusion reflectance)
    (((2.036396769794807e-06, 0.0036789699940005553, 0.5512971131337934, 0.029806947601991467, 1.064),
      (19.5638928756329, 42.60866471222348, 0.4274885748094572, 0.014716898452823307, 1.609),
      (5.724675671851839e-06, 1690.5720565175493, 0.012716035955203752, 0.0005870803366818624, 1.421)),
     1.418, 1.447),
    # ∫R 2πr dr != R_total (the profile's energy balance, now held for every model):
    # multipole: a negative lobe of T(r) hid R's unconverged tail from the default radii (R 9 % short)
    (((0.00035431870946761536, 70.52014075711246, 0.9015133571976329, 0.13088420195689301, 1.5910878184485853),),
     1.5959466961921618, 1.0036755981356973),
    # multipole: a clear layer over two films; the k-grid's wrap-around floor was read as the profile's tail
    (((4.0553879391971544e-05, 0.001077487058157524, 0.525776548938554, 0.4019506994812087, 1.866421611171245),
      (11.32410584132894, 24.634454690814945, 0.9100014993146457, 0.0018780027726180801, 1.866421611171245),
      (0.000642498043280976, 29.033359837655844, 0.17670420028929884, 0.0017212721571819999, 1.866421611171245)),
     1.583952110823672, 1.1556004430260889),
    # pbd: a film's single scattering lies wholly inside the k-grid's first radius (R(r) was 0 everywhere)
    (((2.8093776997344435e-06, 0.6350628477008843, 0.8589213572291523, 0.00449839474649964, 1.9941515725884225),),
     1.0781521023334895, 1.2155486313675286),
    # pbd: a film thinner than the first depth sample of the single-scattering estimator
    (((0.0006548567122078437, 3.1786960052617683, 0.7255608718490496, 0.0008531194508530242, 1.6166723281215183),
      (16.2139670431829, 0.12276272906235562, 0.9330142747662117, 0.008177813815766712, 1.6166723281215183)),
     1.1033883959171773, 1.4393572320490733),
    # pbd: a negative multiply-scattered part (its total < 0) that the default radii did not follow
    (((0.15383301333355082, 33.41481662382439, 0.7816412425353821, 0.0007404790854015793, 1.4463131958143998),
      (254.10307465611336, 0.002182064907542563, 0.41114998229492133, 0.24216079416262032, 1.4463131958143998),
      (483.70412974157506, 0.0017045325246850206, 0.47829682081706587, math.inf, 1.4463131958143998)),
     1.4224850229377988, 1.0893241194828354),
    # transport: a clear forward-scattering layer between films rings; 128 radii missed the total by 3 % of ∫|R|
    (((1.0, 1.0, 0.0, 0.001, 1.0), (0.1, 0.1, 0.9375, 10.0 ** 0.8125, 1.0), (1.0, 1.0, 0.0, math.inf, 1.0)),
     1.0, 1.0),
    # transport: ray effects in a clear layer ring ±2× R_total; the balance holds relative to ∫|R|
    (((8.825882228053009e-05, 0.0013740473865581115, 0.32381995280963166, 0.7356875911805992, 1.9246130171629798),
      (0.5393500203862458, 4.586156738779745, 0.5815486132538751, 0.05075191968944555, 1.9246130171629798),
      (46.794807083226, 0.00382545329919447, 0.7829682379667315, math.inf, 1.9246130171629798)),
     1.4376495741411697, 1.0074023444628242),
]


def check_answer(model: str, case) -> None:
    stack = build(case)
    out = run_case(stack, model, SECONDS[model])
    assert out.kind != "timeout", f"{model}: no answer within {SECONDS[model]} s"
    assert out.kind != "crash", f"{model}: {out.detail}"
    if out.kind == "refused":
        assert "\n" not in out.detail and out.detail.strip(), out.detail
        return
    assert out.kind == "ok", f"{model}: {out.detail}"  # finite, ≥ 0, R + T ≤ 1 and the energy balance


def _model_test(model: str):
    @settings(FUZZ, max_examples=EXAMPLES[model])
    @given(case=stacks())
    def run(case):
        if get_model(model).supports.one_semi_infinite_layer:
            rows, above, below, *rest = case
            case = ((rows[0][:3] + (math.inf, rows[0][4]),), above, below, *rest)
        check_answer(model, case)

    for reg in REGRESSIONS:
        run = example(case=reg)(run)
    return run


@pytest.mark.parametrize("model", MODELS)
def test_every_valid_stack_gets_an_answer_or_a_clear_refusal(model):
    _model_test(model)()


@settings(FUZZ, max_examples=40)
@given(case=stacks())
def test_half_space_profiles_integrate_to_their_totals(case):
    """One semi-infinite layer (no thin-layer blending, no interfaces inside): ∫R 2πr dr = R_total − R_collimated
    + R_clamped within 3 % (+1e-6) for the dipole (closed form in r) and the multipole (inverse transform)."""
    from multilayer_skin.addon.physics.profile import compute_profile
    from multilayer_skin.addon.studies.robustness import reflected_energy

    rows, above, below, *_ = case  # smooth: the diffusion models do not model a rough face
    stack = build(((rows[0][:3] + (math.inf, rows[0][4]),), above, below))
    for model in ("dipole", "multipole"):
        prof = compute_profile(stack, model=model)
        got, want = reflected_energy(prof), prof.R_total - prof.R_collimated + prof.R_clamped
        assert np.all(np.abs(got - want) <= 0.03 * prof.R_total + 1e-6), (model, got, want, prof.warnings)


def test_transport_totals_agree_with_adding_doubling_on_random_stacks():
    """Issue #19 found multipole and transport totals more than 2× apart in 42 of 192 random channels. The exact
    adding-doubling totals (iadpython, a second method) side with transport: on 40 seeded random one-index
    stacks its R and T are within 5 % + 0.01 (the multipole, a diffusion model, is not in near-transparent films;
    it warns there, and multipole-ad carries the exact totals)."""
    from multilayer_skin.addon.physics.adding_doubling import stack_totals
    from multilayer_skin.addon.studies.robustness import random_stack

    rng, done = np.random.default_rng(11), 0
    while done < 40:
        stack = random_stack(rng, one_index=True)
        try:
            R_ad, T_ad = stack_totals(stack)
        except InputError:  # adding-doubling's own limits (η below the medium above, other media below)
            continue
        R, T = get_model("transport").totals(stack)[:2]
        assert np.all(np.abs(R - R_ad) <= 0.05 * R_ad + 0.01), (stack_to_dict(stack), R, R_ad)
        assert np.all(np.abs(T - T_ad) <= 0.05 * T_ad + 0.01), (stack_to_dict(stack), T, T_ad)
        done += 1


def test_violations_detects_broken_invariants():
    """The checker itself: a profile that loses energy, goes negative or breaks R + T ≤ 1 is flagged."""
    from multilayer_skin.addon.physics.profile import compute_profile

    prof = compute_profile(build((((0.1, 10.0, 0.0, math.inf, 1.4),), 1.0, 1.0)))
    assert violations(prof) == []
    prof.R_total = prof.R_total * 1.2
    assert "∫R 2πr dr != R_total" in violations(prof)
    prof.T_total = np.ones_like(prof.T_total)
    assert "R + T > 1" in violations(prof)
    prof.R = -prof.R
    assert violations(prof) == ["negative R"]


# --------------------------------------------------------------------------- malformed input
GOOD = stack_to_dict(build((((0.1, 10.0, 0.8, 0.25, 1.4), (0.02, 5.0, 0.8, math.inf, 1.4)), 1.0, 1.0)))
BAD_VALUES = st.one_of(st.booleans(), st.none(), st.text(max_size=5), st.just(float("nan")), st.just(float("inf")),
                       st.just(-1.0), st.just(1e300), st.just(-1e-300), st.lists(st.booleans(), min_size=1, max_size=2),
                       st.just([1.0, 2.0, 3.0]), st.dictionaries(st.text(max_size=3), st.integers(), max_size=1))
LAYER_FIELDS = ["thickness_mm", "eta", "sigma_a", "sigma_s", "g", "name", "bogus"]


@settings(FUZZ, max_examples=150)
@given(where=st.sampled_from(["outside_eta", "below_eta", "channels", "layers"] + LAYER_FIELDS),
       value=BAD_VALUES, layer=st.integers(0, 1))
def test_malformed_stack_values_are_refused_with_the_field(where, value, layer):
    import copy

    data = copy.deepcopy(GOOD)
    if where in LAYER_FIELDS:
        data["layers"][layer][where] = value
    else:
        data[where] = value
    try:
        stack = stack_from_dict(data, where="stack.toml")
    except InputError as exc:
        msg = str(exc)
        assert "\n" not in msg and msg.startswith("stack.toml")
        return
    # accepted: then every value is a valid, in-range one (e.g. a name, or a semi-infinite last layer)
    for lay in stack.layers:
        assert LIMITS["eta"][0] <= lay.eta <= LIMITS["eta"][1]
        assert math.isinf(lay.thickness_mm) or LIMITS["thickness_mm"][0] <= lay.thickness_mm <= LIMITS["thickness_mm"][1]
        assert np.all(np.isfinite(lay.sigma_a)) and np.all(lay.sigma_a >= 0)
        assert lay.g is None or np.all((lay.g >= 0) & (lay.g <= LIMITS["g"][1]))
    assert LIMITS["eta"][0] <= stack.outside_eta <= LIMITS["eta"][1]


FLAG_VALUES = st.one_of(st.sampled_from(["nan", "inf", "-1", "1e300", "", "abc", "true", "0", "-0.0", "3,4"]),
                        st.floats(allow_nan=True, allow_infinity=True).map(repr))


@settings(FUZZ, max_examples=60)
@given(command=st.sampled_from(["profile", "bake", "coefficients", "reference"]),
       flag=st.sampled_from(["--melanin", "--hemoglobin", "--oxygenation", "--epidermis-mm", "--eta", "--anisotropy",
                             "--melanin-blend", "--dermis-mm", "--tolerance", "--r-mm", "--wavelengths-nm",
                             "--blender-version", "--max-lobes", "--photons", "--seed", "--spectral-step",
                             "--roughness"]),
       value=FLAG_VALUES)
def test_bad_flag_values_exit_2_with_one_line(command, flag, value, capsys):
    argv = [command, "--preset", "fitzpatrick_iii", flag, value, "--json"] + (["--model", "multipole"] if command == "bake" else [])
    if command == "reference" and flag != "--photons":
        argv += ["--photons", "200"]
    if command == "reference" and flag == "--r-mm":
        return  # any positive radii are valid bins
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse: unknown flag for this command, or a type error
        code = exc.code
    out, err = capsys.readouterr()
    if code == 0:  # a valid value: the output is one JSON object
        assert out.strip().startswith("{") and not err.strip().count("\n")
        return
    assert code == 2, (argv, err)
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and "error" in lines[0], err
    assert out == ""


def test_thin_dense_film_keeps_r_plus_t_below_one():
    """Found by the fuzz run: a 0.01 mm film (σa = σs = 1/mm, η = 2 in air). The multipole's unscattered share
    (no exit Fresnel) exceeded the exact adding-doubling total, so multipole-ad reported R + T = 1.07."""
    from multilayer_skin.addon.physics.layers import Layer, Stack
    from multilayer_skin.addon.physics.profile import compute_profile

    stack = Stack((Layer.create([1.0], sigma_s=[1.0], g=[0.0], thickness_mm=0.01, eta=2.0),), 1.0, 1.0)
    for model in ("multipole-ad", "pbd-ad", "transport"):
        p = compute_profile(stack, None, model=model)
        assert float(p.R_total[0] + p.T_total[0]) <= 1.0 + 1e-9, model
        assert 0.0 <= float(p.T_collimated[0]) <= float(p.T_total[0]) + 1e-12, model


def test_transmission_profiles_account_for_what_they_clamp():
    """Issue #13 defect 7: T(r) that rings below zero is reported as 0 like R(r), and the energy that adds is named
    (T_clamped, with a warning) instead of vanishing: ∫T 2πr dr = T_total − T_collimated + T_clamped on seeded
    random finite one-index stacks (transport rings in clear films; seed 5 has such stacks)."""
    from multilayer_skin.addon.physics.profile import compute_profile, disk_energy
    from multilayer_skin.addon.studies.robustness import random_stack

    rng, done, clamped = np.random.default_rng(5), 0, 0
    while done < 12:
        stack = random_stack(rng, one_index=True, semi_infinite=False)
        prof = compute_profile(stack, model="transport")
        got = disk_energy(prof.T, prof.r_mm)
        want = prof.T_total - prof.T_collimated + prof.T_clamped
        assert np.all(np.abs(got - want) <= 0.02 * prof.T_total + 1e-6), (got, want)
        if np.any(prof.T_clamped > 1e-3 * prof.T_total + 1e-9):  # an opaque stack (T ~ 1e-27) is no case
            clamped += 1
            assert any("T_clamped" in w for w in prof.warnings)
        done += 1
    assert clamped >= 1
