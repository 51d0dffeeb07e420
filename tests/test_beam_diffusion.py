"""The beam-diffusion models (pbd, pbd-ad): closed forms, second methods and the Monte Carlo."""

import math

import numpy as np
import pytest
from multilayer_skin.addon.physics import beam_diffusion as bd
from multilayer_skin.addon.physics.fresnel import diffuse_fresnel_reflectance_exact
from multilayer_skin.addon.physics.layers import Layer, Stack
from multilayer_skin.addon.physics.montecarlo import simulate_stack
from multilayer_skin.addon.physics.profile import compute_profile, total_reflectance
from multilayer_skin.addon.skin.parameters import SkinParameters, skin_stack
from multilayer_skin.addon.skin.presets import load_library
from scipy import integrate
from test_profile import HARD  # the same hard cases the multipole is held to

K = np.concatenate([[0.0], np.geomspace(1e-3, 1e3, 25)])


def _pbrt_fresnel_moment1(eta):
    """pbrt-v3 FresnelMoment1 polynomial fit (eta ≥ 1), an independent published fit."""
    e2, e3, e4, e5 = eta**2, eta**3, eta**4, eta**5
    return -4.61686 + 11.1136 * eta - 10.4646 * e2 + 5.11455 * e3 - 1.27198 * e4 + 0.12746 * e5


def _pbrt_fresnel_moment2(eta):
    r = 1 / eta
    return (-547.033 + 45.3087 * r**3 - 218.725 * r**2 + 458.843 * r + 404.557 * eta - 189.519 * eta**2
            + 54.9327 * eta**3 - 9.00603 * eta**4 + 0.63942 * eta**5)


@pytest.mark.parametrize("eta", [1.2, 1.33, 1.4, 1.5])
def test_fresnel_moments(eta):
    c1, c2 = bd.fresnel_moments(eta)
    assert 2 * c1 == pytest.approx(diffuse_fresnel_reflectance_exact(eta), abs=1e-6)  # F_dr = 2C₁ by definition
    assert c1 == pytest.approx(_pbrt_fresnel_moment1(eta), abs=3e-3)
    assert c2 == pytest.approx(_pbrt_fresnel_moment2(eta), abs=3e-3)
    assert bd.fresnel_moments(1.0) == (0.0, 0.0)


@pytest.mark.parametrize("a,s,length,q", [(0.0, 5.0, 0.3, 2.0), (0.1, 5.0, 0.3, 5.0), (0.2, 3.0, 1.0, 40.0)])
def test_depth_integrals_against_quadrature(a, s, length, q):
    near = integrate.quad(lambda c: s * math.exp(-s * c) * math.exp(-(a + c) * q), 0, length)[0]
    b = length + a
    far = integrate.quad(lambda c: s * math.exp(-s * c) * math.exp(-(b - c) * q), 0, length)[0]
    arr = lambda x: np.array([[x]])  # noqa: E731
    assert float(bd._near(arr(a), arr(s), arr(length), arr(q))[0, 0]) == pytest.approx(near, rel=1e-12)
    assert float(bd._far(arr(b), arr(s), arr(length), arr(q))[0, 0]) == pytest.approx(far, rel=1e-9)


@pytest.mark.parametrize("g", [0.0, 0.8])
@pytest.mark.parametrize("d", [0.05, 0.5, math.inf])
def test_layered_solver_matches_image_series(g, d):
    """Solving the boundary-value problem and summing the images are two routes to one slab."""
    layer = Layer.create([0.53], sigma_s=[3.04 / (1 - g)], g=[g], thickness_mm=d, eta=1.4)
    R, T, _ = bd.layered_spectra_beam(Stack((layer,), 1.0, 1.0), K)
    R2, T2, _ = bd.slab_spectra_beam(layer.sigma_a, layer.sigma_s_reduced, layer.g, d, 1.4, 1.4, K)
    assert np.allclose(R, R2, rtol=1e-9, atol=1e-15) and np.allclose(T, T2, rtol=1e-9, atol=1e-15)


@pytest.mark.parametrize("g", [0.0, 0.8])
def test_cutting_a_medium_into_layers_changes_nothing(g):
    """A homogeneous half-space cut at 0.1 and 0.4 mm (thinner than the δ-Eddington source shift)."""
    mk = lambda d: Layer.create([0.53], sigma_s=[3.04 / (1 - g)], g=[g], thickness_mm=d, eta=1.4)  # noqa: E731
    whole = bd.layered_spectra_beam(Stack((mk(math.inf),), 1.0, 1.4), K)[0]
    cut = bd.layered_spectra_beam(Stack((mk(0.1), mk(0.3), mk(math.inf)), 1.0, 1.4), K)[0]
    assert np.allclose(cut, whole, rtol=1e-10, atol=1e-15)


@pytest.mark.parametrize("albedo", [0.5, 0.9, 0.99])
def test_single_scattering_total_closed_form(albedo):
    """Index-matched isotropic half-space, normal incidence: R₁ = (α/2)(1 − ln 2)."""
    total = bd.single_scattering_total(1 - albedo, albedo, 0.0, 1.0, math.inf)
    assert total == pytest.approx(albedo / 2 * (1 - math.log(2)), rel=1e-8)


def test_single_scattering_anisotropic_against_angular_integral():
    """R₁ = 2πα ∫₀¹ p_HG(−μ) μ/(1 + μ) dμ for η = 1 (integrated over exit angle, not over r)."""
    g, alb = 0.8, 0.9
    p = lambda mu: (1 - g * g) / (4 * math.pi * (1 + g * g + 2 * g * mu) ** 1.5)  # noqa: E731
    exact = 2 * math.pi * alb * integrate.quad(lambda mu: p(mu) * mu / (1 + mu), 0, 1)[0]
    assert bd.single_scattering_total(1 - alb, alb, g, 1.0, math.inf) == pytest.approx(exact, rel=1e-7)


@pytest.mark.parametrize("case", [(0.5, 30.0, 0.8, 1.4, 0.1, None, 0.0), (0.5, 30.0, 0.8, 1.4, 0.1, 25.0, 0.4),
                                  (0.05, 10.0, 0.0, 1.4, math.inf, None, 0.0), (1.0, 5.0, 0.9, 1.33, 0.02, None, 0.2),
                                  (0.1, 100.0, 0.95, 1.4, 5.0, None, 0.0), (0.3, 20.0, -0.3, 1.0, 0.2, None, 0.0),
                                  (0.3, 20.0, 0.5, 0.8, 0.2, None, 0.0)])
def test_single_scattering_total_is_the_surface_integral_of_the_profile(case):
    """Two methods for the once-scattered total under a Fresnel (smooth, rough) or index-matched face, thin and
    thick layers, g from −0.3 to 0.95, η < 1 too: the total over exit directions against ∫ R_ss(r) 2πr dr, R_ss
    from its own depth quadrature (:func:`single_scattering`, 96 nodes) at 320 Gauss nodes in ln r over 10⁻⁶–60
    mean free paths. Within 2e-4."""
    sa, ss, g, eta, d, st, rough = case
    sigma_t = st or sa + ss
    x, w = np.polynomial.legendre.leggauss(320)
    lo, hi = math.log(1e-6 / sigma_t), math.log(60.0 / sigma_t)
    r = np.exp(0.5 * (hi - lo) * x + 0.5 * (hi + lo))
    f = bd.single_scattering(sa, ss, g, eta, d, r, n=96, sigma_t=st, roughness=rough)
    surface = float(np.sum(f * 2 * np.pi * r * r * w) * 0.5 * (hi - lo))
    assert bd.single_scattering_total(sa, ss, g, eta, d, st, rough) == pytest.approx(surface, rel=2e-4)


def test_single_scattering_totals_together_equal_each_alone():
    """The batched totals (one vectorised pass per face) against each layer integrated alone with a cleared memo:
    smooth, rough and index-matched faces mixed, half-spaces, a layer that does not scatter, repeats. The values
    themselves are held to the surface integral above."""
    layers = [(0.5, 30.0, 0.8, 1.4, 0.1, None, 0.0), (0.5, 30.0, 0.8, 1.4, 0.1, 25.0, 0.4),
              (0.05, 10.0, 0.0, 1.4, math.inf), (1.0, 5.0, 0.9, 1.33, 0.02, None, 0.2), (0.3, 0.0, 0.5, 1.4, 0.2),
              (0.3, 20.0, -0.3, 1.0, 0.2, None, 0.0), (0.3, 20.0, 0.5, 0.8, 0.2), (0.5, 30.0, 0.8, 1.4, 0.1)]
    bd.clear_single_scattering_totals()
    together = bd.single_scattering_totals(layers)
    alone = []
    for layer in layers:
        bd.clear_single_scattering_totals()
        alone.append(bd.single_scattering_total(*layer))
    assert together[4] == 0.0 and together[0] == together[-1] and np.all(together[[0, 1, 2, 3, 5, 6]] > 0)
    assert np.allclose(together, alone, rtol=1e-13, atol=0)



@pytest.mark.parametrize("case", [(0.1, 20.0, 0.0, 1.4, 0.1), (0.1, 20.0, 0.8, 1.4, math.inf),
                                  (2.0, 10.0, 0.9, 1.33, 0.02), (0.3, 20.0, 0.5, 1.0, 0.2), (0.3, 20.0, -0.3, 0.8, 0.2)])
def test_smooth_face_single_scattering_against_adaptive_quadrature(case):
    """The once-scattered R(r) under a smooth face (η > 1 with its critical depth, η = 1, η < 1), thin and thick
    layers, against scipy's adaptive quadrature over depth of the same integrand, from 10⁻⁶ to 50 mean free paths:
    within 1e-9 (measured 3e-13; the uniform nodes in s before the u² substitution were 2.5e-4 off, the √ of
    the Fresnel transmission at the critical angle limiting them)."""
    sa, ss, g, eta, d = case
    st = sa + ss

    def f(t, r):
        dist = math.hypot(r, t)
        c = t / dist
        den = 1 + g * g + 2 * g * c
        trans = 1 - float(bd.fresnel_unpolarised(np.array([c]), eta)[0])
        return ss * math.exp(-st * (t + dist)) * (1 - g * g) / (4 * math.pi * den**1.5) * trans * c / dist**2

    for r in np.geomspace(1e-6, 50.0, 12) / st:
        t_c = r * math.sqrt(max(eta * eta - 1, 0.0))
        hi = min(d, t_c + 45.0 / st)
        want = 0.0 if hi <= t_c else integrate.quad(
            f, t_c, hi, args=(r,), points=[p for p in (r, 10 * r, 1 / st) if t_c < p < hi] or None,
            limit=800, epsrel=1e-12, epsabs=0.0)[0]
        got = bd.single_scattering(sa, ss, g, eta, d, np.array([r]))[0]
        assert got == pytest.approx(want, rel=1e-9, abs=1e-300), r


@pytest.mark.parametrize("tau", [0.003, 0.01, 0.3, 3.0])
def test_single_scattering_of_thin_slabs_closed_form(tau):
    """Index-matched isotropic slab of optical thickness τ, normal incidence (Chandrasekhar's single-scattering
    reflection function integrated over the exit angle): R₁ = ∫₀¹ 2μ α/(4(1 + μ)) (1 − e^{−τ(1 + 1/μ)}) dμ. A slab
    far thinner than a mean free path used to get no depth sample at all (R_ss(r) = 0 with a non-zero total)."""
    sigma_t, albedo = 2.0, 0.8
    exact = integrate.quad(lambda mu: 2 * mu * albedo / (4 * (1 + mu)) * -math.expm1(-tau * (1 + 1 / mu)), 0, 1)[0]
    total = bd.single_scattering_total(sigma_t * (1 - albedo), sigma_t * albedo, 0.0, 1.0, tau / sigma_t)
    assert total == pytest.approx(exact, rel=1e-7)
    r = np.concatenate([[0.0], np.geomspace(1e-6, 60.0, 4000)]) / sigma_t
    R = bd.single_scattering(sigma_t * (1 - albedo), sigma_t * albedo, 0.0, 1.0, tau / sigma_t, r, n=256)
    assert integrate.trapezoid(R * 2 * np.pi * r, r) == pytest.approx(exact, rel=2e-2)

#: The Donner & Jensen (2006) skin this comparison was measured on (the fitzpatrick_iii preset before the presets
#: were fitted to measured skin colour): melanin 1.2 %, blood 2 %, epidermis 0.25 mm, dermis σs′ half the epidermis.
DJ_MEDIUM_SKIN = SkinParameters(melanin=0.012, melanin_blend=0.7, hemoglobin=0.02, epidermis_mm=0.25)


def _mc_case(name, lam, photons, seed=9):
    skin = DJ_MEDIUM_SKIN if name == "dj_medium" else load_library("/nonexistent").get(name).skin
    stack = skin_stack(skin, [lam])
    ell_d = float(stack.layers[-1].mean_free_path[0])
    r = np.geomspace(2 * ell_d, 8 * ell_d, 6)
    return stack, r, simulate_stack(stack, photons, r, seed=seed)


def test_pbd_ad_radial_profile_against_monte_carlo():
    """D&J medium skin at 550 nm, g = 0.8: the multipole shape is 40–45 % low beyond 2ℓ; pbd-ad is within 10 %."""
    stack, r, mc = _mc_case("dj_medium", 550.0, 300_000)
    err = lambda m: np.abs(compute_profile(stack, r, model=m).R[0] / mc.R[0] - 1)  # noqa: E731
    tol = 0.10 + 3 * mc.R_se[0] / mc.R[0]
    assert np.all(err("pbd-ad") < tol)
    assert np.all(err("multipole-ad") > 0.3)


def test_pbd_ad_totals_and_default():
    stack, _, mc = _mc_case("fitzpatrick_vi", 650.0, 60_000)
    total = total_reflectance(stack, "pbd-ad")[0]
    assert abs(total / mc.R_total[0] - 1) < 0.01 + 3 * mc.R_total_se[0] / mc.R_total[0]
    prof = compute_profile(stack, model="pbd-ad")
    assert prof.R_total[0] == pytest.approx(total, rel=1e-12)
    # the profile carries the total: ∫R 2πr dr over the default radii
    r = prof.r_mm
    assert np.trapz(prof.R[0] * 2 * np.pi * r, r) == pytest.approx(total, rel=0.03)


@pytest.mark.parametrize("model", ["pbd", "pbd-ad"])
@pytest.mark.parametrize("case", sorted(HARD))
def test_hard_cases(model, case):
    sa, ssr, d, eta = HARD[case]
    ell = 1 / (sa[0] + ssr[0])
    stack = Stack((Layer.create(sa, ssr, d, eta),), 1.0, 1.0)
    prof = compute_profile(stack, [0.0, ell, 10 * ell, 1e4 * ell], model=model)
    for arr in (prof.R, prof.T, prof.R_total, prof.T_total):
        assert np.all(np.isfinite(arr)) and np.all(arr >= 0)
    assert prof.R_total[0] + prof.T_total[0] <= 1 + 1e-9


def test_non_absorbing_half_space_returns_everything():
    stack = Stack((Layer.create([0.0], [2.0], math.inf, 1.4),), 1.0, 1.4)
    assert total_reflectance(stack, "pbd")[0] == pytest.approx(1.0, abs=1e-6)


def test_random_stacks_are_finite():
    rng = np.random.default_rng(7)
    for trial in range(60):
        layers = []
        n = int(rng.integers(1, 4))
        for i in range(n):
            d = math.inf if i == n - 1 and rng.random() < 0.5 else float(10 ** rng.uniform(-4, 1))
            layers.append(Layer.create(10 ** rng.uniform(-6, 2, 2), 10 ** rng.uniform(-2, 2, 2), d,
                                       float(rng.uniform(1.0, 1.6))))
        stack = Stack(tuple(layers), 1.0, float(rng.uniform(1.0, 1.6)))
        prof = compute_profile(stack, model="pbd")
        assert np.all(np.isfinite(prof.R)) and np.all(prof.R >= 0) and np.all(prof.T >= 0), trial
        assert np.all(prof.R_total + prof.T_total <= 1 + 1e-9), trial


def test_collimated_transmission_is_the_unscattered_beam_in_every_model():
    """Issue #13 defect 8: T_collimated is e^{−σt d} (1 − F) (σt unreduced, F the normal Fresnel loss at the
    bottom face) in pbd, pbd-ad and transport alike — δ-Eddington's forward peak (pbd reported 0.37 here) is
    diffuse transmission now, so the totals stay: pbd-ad's T is adding-doubling's, ∫T(r) 2πr dr = T − T_coll."""
    from multilayer_skin.addon.physics.adding_doubling import stack_totals

    g, sa, ssr = 0.8, 0.1, 1.0
    ell = 1.0 / (sa + ssr)
    stack = Stack((Layer(np.array([sa]), np.array([ssr]), ell, 1.4, "slab", np.array([g])),), 1.0, 1.0)
    want = math.exp(-(sa + ssr / (1 - g)) * ell) * (1 - (0.4 / 2.4) ** 2)  # ≈ 0.0094
    _, t_ad = stack_totals(stack)
    for model in ("pbd", "pbd-ad", "transport"):
        p = compute_profile(stack, None, model=model)
        assert float(p.T_collimated[0]) == pytest.approx(want, rel=1e-6), model
        energy = np.trapz(p.T[0] * 2 * np.pi * p.r_mm, p.r_mm)
        assert energy == pytest.approx(float(p.T_total[0] - p.T_collimated[0]), rel=0.01), model
        if model == "pbd-ad":
            assert float(p.T_total[0]) == pytest.approx(float(t_ad[0]), rel=1e-6)


def test_totals_only_energy_guard_is_a_warning():
    """Issue #13 defect 7: plain pbd double-counts near the entry point of a thin, bright slab (R + T > 1 before the
    guard); the totals-only path scaled R down silently. Now it warns, names the model and keeps R + T ≤ 1, and a
    profile of the same stack says the same in its warnings."""
    import warnings

    from multilayer_skin.addon.physics.beam_stack import EnergyGuardWarning
    from multilayer_skin.addon.physics.layers import Layer, Stack
    from multilayer_skin.addon.physics.models import get_model
    from multilayer_skin.addon.physics.profile import compute_profile

    stack = Stack((Layer.create([0.1], sigma_s=[9.9], g=[0.0], thickness_mm=0.1, eta=1.0),), 1.0)
    get_model("pbd").clear_caches()
    with pytest.warns(EnergyGuardWarning, match="pbd R \\+ T exceeded 1"):
        R, T = get_model("pbd").totals(stack)
    assert float(R[0] + T[0]) <= 1.0 + 1e-12
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", EnergyGuardWarning)
        prof = compute_profile(stack, model="pbd")
    assert any("R + T exceeded 1" in w for w in prof.warnings)


@pytest.mark.parametrize("case", [
    (0.5, 40.0, 0.8, 1.4, 0.1, 0.5 + 40.0 * (1 - 0.8**8), 0.4),  # a skin epidermis, δ-M σt*, the skin's face
    (2.0, 8.0, 0.9, 1.4, 0.02, None, 0.8),  # thin (τ 0.2), very rough
    (0.01, 30.0, 0.0, 1.33, 2.0, None, 0.2),  # thick (τ 60), isotropic, water's index
    (1.0, 9.0, -0.3, 1.0, 0.0002, None, 0.4),  # τ 2e-3, back-scattering, η = 1 (no kink)
    (0.3, 3.0, 0.5, 0.8, 0.5, None, 0.4),  # η < 1
])
def test_dimensionless_rows_equal_integrating_at_each_node(case, monkeypatch):
    """Under a rough face the table of a finite layer comes from rows of ln(X F(X; τ)) in the dimensionless
    X = σt r, τ = σt d (R_ss = σs σt F): against the same table integrated at each of its nodes (the rows' range
    emptied: the second method), at 1500 radii out to 60 mean free paths, within 1e-4 wherever R_ss is above 1e-9 of
    its largest value (measured ≤ 3.5e-5 over 150 random layers: g −0.3…0.95, η 0.8…1.55, roughness 0.05…0.8,
    τ 10⁻³…10²), and never negative."""
    sa, ss, g, eta, d, st, rough = case
    sigma_t = sa + ss if st is None else st
    assert bd.SS_TAU_RANGE[0] <= sigma_t * d <= bd.SS_TAU_RANGE[1]
    r = np.geomspace(1e-7 / sigma_t, 60.0 / sigma_t, 1500)
    read, from_rows = [], bd._dimensionless_ln_xfs
    monkeypatch.setattr(bd, "_dimensionless_ln_xfs", lambda *a: read.extend(from_rows(*a)) or read[-1:])
    bd.clear_single_scattering_tables()
    rows = bd.single_scattering_fast(sa, ss, g, eta, d, r, sigma_t=st, roughness=rough)
    assert len(read) == 1 and read[0] is not None  # the table came from the rows
    monkeypatch.setattr(bd, "SS_TAU_RANGE", (1e30, 1e31))
    bd.clear_single_scattering_tables()
    direct = bd.single_scattering_fast(sa, ss, g, eta, d, r, sigma_t=st, roughness=rough)
    bd.clear_single_scattering_tables()
    keep = direct > 1e-9 * direct.max()
    assert keep.sum() > 500 and np.all(rows >= 0.0)
    assert np.max(np.abs(rows[keep] / direct[keep] - 1.0)) < 1e-4


@pytest.mark.parametrize("case", [
    (0.5, 40.0, 0.8, 1.4, 0.1, 0.5 + 40.0 * (1 - 0.8**8), 0.4),  # a skin epidermis, δ-M σt*, rough face
    (0.05, 20.0, 0.8, 1.4, math.inf, None, 0.4),  # a dermis half-space under a rough face
    (0.05, 20.0, 0.0, 1.4, math.inf, None, 0.0),  # smooth face, thick: interpolated
    (1.0, 1.0, 0.0, 1.0, 0.5, None, 0.0),  # η = 1
    (0.01, 100.0, 0.95, 1.4, 0.001, None, 0.8),  # a film far thinner than a mean free path
    (0.1, 0.9, 0.0, 1.4, 2.0, None, 0.0),  # smooth face, thin: zero beyond the cut, evaluated exactly
])
def test_fast_single_scattering_matches_a_finer_quadrature(case):
    """The interpolated once-scattered R(r) against the exact integral with twice the Gauss nodes (n = 96, the
    second method) at 2000 radii from 1e-7 to 80 mean free paths: within 5e-4 wherever R_ss is above 1e-6 of its
    value at one mean free path (measured ≤ 3.0e-4 under a rough face, as close as the 48-node integral it
    interpolates; under a smooth face, where that integral is exact, the interpolation's own 3.3e-5), 0 beyond 60
    mean free paths, and never negative."""
    sa, ss, g, eta, d, st, rough = case
    sigma_t = sa + ss if st is None else st
    r = np.geomspace(1e-7 / sigma_t, 80.0 / sigma_t, 2000)
    fast = bd.single_scattering_fast(sa, ss, g, eta, d, r, sigma_t=st, roughness=rough)
    fine = bd.single_scattering(sa, ss, g, eta, d, r, n=96, sigma_t=st, roughness=rough)
    ref = bd.single_scattering(sa, ss, g, eta, d, np.array([1.0 / sigma_t]), n=96, sigma_t=st, roughness=rough)[0]
    keep = fine > 1e-6 * ref
    assert np.max(np.abs(fast[keep] / fine[keep] - 1.0)) < 5e-4
    assert np.all(fast >= 0.0) and np.all(fast[r * sigma_t >= 60.0] == 0.0)
