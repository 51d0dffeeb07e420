"""Profiles and totals against closed forms, a second method and exact-transport tables."""

import math

import numpy as np
import pytest
from conftest import jensen_profile, jensen_total, slab_totals_by_images
from multilayer_skin.addon.errors import InputError
from multilayer_skin.addon.physics.fresnel import boundary_factor
from multilayer_skin.addon.physics.layers import Layer, Stack
from multilayer_skin.addon.physics.multipole import slab_profile_images
from multilayer_skin.addon.physics.profile import compute_profile
from scipy import integrate

SKIN1 = (0.032, 0.74, 1.3)  # Jensen 2001 Skin1, red (σa, σs′, η)
HALF_SPACES = [SKIN1, (0.17, 0.88, 1.3), (0.48, 1.01, 1.3), (0.0014, 0.70, 1.3), (3.0, 6.0, 1.4), (0.01, 1.0, 1.0)]


def one_layer(sa, ssr, eta, d=math.inf, outside=1.0, below=1.0):
    return Stack((Layer.create([sa], [ssr], d, eta),), outside, below)


@pytest.mark.parametrize("sa,ssr,eta", HALF_SPACES)
def test_dipole_total_closed_form(sa, ssr, eta):
    prof = compute_profile(one_layer(sa, ssr, eta), [0.0])
    assert prof.R_total[0] == pytest.approx(jensen_total(sa, ssr, eta), rel=1e-12)


@pytest.mark.parametrize("sa,ssr,eta", HALF_SPACES)
def test_dipole_total_equals_integral_of_profile(sa, ssr, eta):
    stack = one_layer(sa, ssr, eta)
    f = lambda t: float(compute_profile(stack, [math.exp(t)], model="dipole").R[0, 0]) * 2 * math.pi * math.exp(2 * t)  # noqa: E731
    val, _ = integrate.quad(f, -12, 8, limit=400, epsabs=1e-12)
    assert val == pytest.approx(compute_profile(stack, [0.0]).R_total[0], rel=1e-6)


@pytest.mark.parametrize("sa,ssr,eta", HALF_SPACES)
def test_inverse_transform_matches_exact_dipole(sa, ssr, eta):
    prof = compute_profile(one_layer(sa, ssr, eta))
    exact = jensen_profile(sa, ssr, eta, prof.r_mm)
    keep = exact > 1e-6 * exact[0]
    assert keep.sum() > 60
    rel = np.abs(prof.R[0, keep] / exact[keep] - 1)
    assert rel.max() < 0.01
    assert np.median(rel) < 1e-4


def test_default_grid_reaches_remaining_energy_tolerance():
    prof = compute_profile(one_layer(*SKIN1))
    r_end = prof.r_mm[-1]
    inside, _ = integrate.quad(lambda r: jensen_profile(*SKIN1, np.array([r]))[0] * 2 * math.pi * r, 0, r_end, limit=400)
    assert 1 - inside / jensen_total(*SKIN1) <= 2e-4
    assert prof.r_mm[0] == 0.0 and np.all(np.diff(prof.r_mm) > 0) and prof.r_mm.size == 128


@pytest.mark.parametrize("tau", [1.3, 3.0, 10.0])
@pytest.mark.parametrize("sa,ssr", [(0.032, 0.74), (0.1, 4.5), (0.01, 1.0)])
def test_slab_profile_matches_image_sum(sa, ssr, tau):
    """Frequency-space closed form + FFTLog vs the r-space image sum (second method), d = τℓ."""
    eta, below = 1.4, 1.0
    d = tau / (sa + ssr)
    stack = one_layer(sa, ssr, eta, d, 1.0, below)
    prof = compute_profile(stack)
    R, T = slab_profile_images(sa, ssr, d, boundary_factor(eta), boundary_factor(eta / below), prof.r_mm, 400)
    for got, ref in ((prof.R[0], R), (prof.T[0], T)):
        keep = ref > 1e-6 * ref.max()
        assert np.abs(got[keep] / ref[keep] - 1).max() < 0.01


def test_thick_slab_is_dipole():
    sa, ssr, eta = SKIN1
    slab = compute_profile(one_layer(sa, ssr, eta, 200.0), [0.0, 0.1, 1.0, 5.0, 10.0])
    assert slab.R_total[0] == pytest.approx(jensen_total(sa, ssr, eta), rel=1e-6)
    assert slab.T_total[0] < 1e-6
    assert np.allclose(slab.R[0], jensen_profile(sa, ssr, eta, slab.r_mm), rtol=1e-3)


@pytest.mark.parametrize("ssr,d,eta_top,eta_bot", [(1.0, 2.0, 1.4, 1.4), (2.0, 3.0, 1.3, 1.0), (5.0, 0.5, 1.0, 1.0)])
def test_non_absorbing_slab_conserves_energy(ssr, d, eta_top, eta_bot):
    stack = Stack((Layer.create([0.0], [ssr], d, 1.4),), 1.4 / eta_top, 1.4 / eta_bot)
    prof = compute_profile(stack, [0.0])
    D = 1 / (3 * ssr)
    ell = 1 / ssr
    zb0 = 2 * boundary_factor(eta_top) * D
    zbd = 2 * boundary_factor(eta_bot) * D
    P = d + zb0 + zbd
    assert prof.R_total[0] == pytest.approx((d + zbd - ell) / P, rel=1e-9)
    assert prof.T_total[0] == pytest.approx((ell + zb0) / P, rel=1e-9)
    assert prof.R_total[0] + prof.T_total[0] == pytest.approx(1.0, abs=1e-12)


@pytest.mark.parametrize("sa,ssr,d,et,eb", [(0.032, 0.74, 2.0, 1.4, 1.0), (0.0014, 0.7, 2.0, 1.3, 1.3), (0.1, 4.5, 0.3, 1.4, 0.97)])
def test_slab_totals_match_long_image_sum(sa, ssr, d, et, eb):
    stack = Stack((Layer.create([sa], [ssr], d, 1.4),), 1.4 / et, 1.4 / eb)
    prof = compute_profile(stack, [0.0])
    R, T = slab_totals_by_images(sa, ssr, d, et, eb, n=20000)
    assert prof.R_total[0] == pytest.approx(R, rel=1e-6)
    assert prof.T_total[0] == pytest.approx(T, rel=1e-6)


def test_two_layer_totals_follow_adding_equations():
    """Stack totals = adding equations at k = 0 on each layer's own closed-form totals."""
    epi = (0.45, 6.0, 0.4)
    derm = (0.05, 3.0, 2.0)
    n_air, n_epi, n_derm, n_below = 1.0, 1.4, 1.44, 1.0
    stack = Stack(
        (Layer.create([epi[0]], [epi[1]], epi[2], n_epi), Layer.create([derm[0]], [derm[1]], derm[2], n_derm)),
        n_air,
        n_below,
    )
    r1d, t1d = slab_totals_by_images(*epi, n_epi / n_air, n_epi / n_derm)
    r1u, t1u = slab_totals_by_images(*epi, n_epi / n_derm, n_epi / n_air)
    r2d, t2d = slab_totals_by_images(*derm, n_derm / n_epi, n_derm / n_below)
    aware_R = r1d + t1d * r2d * t1u / (1 - r1u * r2d)
    aware_T = t1d * t2d / (1 - r1u * r2d)
    sym_R = r1d + t1d * r2d * t1d / (1 - r1d * r2d)
    prof = compute_profile(stack, [0.0])
    assert prof.R_total[0] == pytest.approx(aware_R, rel=1e-6)
    assert prof.T_total[0] == pytest.approx(aware_T, rel=1e-6)
    assert compute_profile(stack, [0.0], combine="symmetric").R_total[0] == pytest.approx(sym_R, rel=1e-6)


# physics.md §3.2: exact transport (adding-doubling), D&J symmetric and direction-aware values
EXACT_TWO_LAYER = [
    ((0.1, 4.5, 0.25), (0.015, 2.4), 0.6133, 0.7181),
    ((0.45, 6.0, 0.25), (0.05, 3.0), 0.3783, 0.4576),
    ((3.0, 6.0, 0.25), (0.05, 3.0), 0.1054, 0.1324),
    ((0.45, 6.0, 1.0), (0.05, 3.0), 0.3160, 0.3365),
]


@pytest.mark.parametrize("epi,derm,exact,symmetric", EXACT_TWO_LAYER)
def test_two_layer_against_exact_transport(epi, derm, exact, symmetric):
    stack = Stack((Layer.create([epi[0]], [epi[1]], epi[2], 1.4), Layer.create([derm[0]], [derm[1]], 20.0, 1.4)), 1.0, 1.4)
    sym = compute_profile(stack, [0.0], combine="symmetric").R_total[0]
    aware = compute_profile(stack, [0.0]).R_total[0]
    thin = epi[2] * (epi[0] + epi[1]) < 1.25  # case 1 (d = 1.15ℓ) uses the thin-layer blend
    assert sym == pytest.approx(symmetric, rel=0.01 if thin else 1e-3)  # D&J as printed, reproduced
    limit = 0.25 if epi[0] > 1 else 0.07  # dark epidermis: diffusion's own error (+24 %)
    assert abs(aware / exact - 1) < limit
    assert abs(aware / exact - 1) < abs(sym / exact - 1)


def test_two_layer_radial_profile_against_monte_carlo_table():
    """physics.md §3.2 case 2, MC per entering photon (independent code): aware within 15 % at 0.4–1.6 mm."""
    stack = Stack((Layer.create([0.45], [6.0], 0.25, 1.4), Layer.create([0.05], [3.0], 20.0, 1.4)), 1.0, 1.4)
    prof = compute_profile(stack, [0.41, 0.81, 1.61])
    mc = np.array([0.0967, 0.0210, 3.55e-3])
    assert np.all(np.abs(prof.R[0] / mc - 1) < 0.15)


HARD = {
    "albedo_one": ([0.0], [2.0], math.inf, 1.4),
    "albedo_zero": ([2.0], [0.0], 0.5, 1.4),
    "albedo_zero_halfspace": ([2.0], [0.0], math.inf, 1.4),
    "eta_one": ([0.05], [2.0], 1.0, 1.0),
    "thin": ([0.1], [4.0], 0.01, 1.4),
    "very_thin": ([0.1], [4.0], 1e-6, 1.4),
    "thick": ([0.05], [3.0], 500.0, 1.4),
    "tiny_absorption": ([1e-9], [1.0], 3.0, 1.4),
    "dark": ([50.0], [6.0], 0.25, 1.4),
}


@pytest.mark.parametrize("case", sorted(HARD))
def test_hard_cases_are_finite_and_conserve_energy(case):
    sa, ssr, d, eta = HARD[case]
    ell = 1 / (sa[0] + ssr[0])
    stack = Stack((Layer.create(sa, ssr, d, eta),), 1.0, 1.0)
    prof = compute_profile(stack, [0.0, ell, 10 * ell, 1e4 * ell])
    for arr in (prof.R, prof.T, prof.R_total, prof.T_total):
        assert np.all(np.isfinite(arr)) and np.all(arr >= 0)
    assert prof.R_total[0] + prof.T_total[0] <= 1 + 1e-12
    default = compute_profile(stack)
    assert np.all(np.isfinite(default.R)) and np.all(default.R >= 0)


def test_internal_interface_with_eta_below_one():
    """Epidermis 1.4 over dermis 1.44: epidermis bottom sees η = 1.4/1.44 < 1."""
    stack = Stack((Layer.create([0.45], [6.0], 0.25, 1.4), Layer.create([0.05], [3.0], math.inf, 1.44)), 1.0, 1.0)
    prof = compute_profile(stack)
    assert np.all(np.isfinite(prof.R)) and np.all(prof.R >= 0)
    assert 0 < prof.R_total[0] < 1


def test_thin_layer_continuity():
    sa, ssr = 0.1, 4.5
    ell = 1 / (sa + ssr)
    values = []
    for d in (1.25 * ell * (1 - 1e-7), 1.25 * ell * (1 + 1e-7)):
        stack = Stack((Layer.create([sa], [ssr], d, 1.4), Layer.create([0.05], [3.0], math.inf, 1.4)), 1.0, 1.0)
        values.append(compute_profile(stack, [0.0, 0.2]))
    assert values[0].R_total[0] == pytest.approx(values[1].R_total[0], rel=1e-5)
    assert np.allclose(values[0].R, values[1].R, rtol=1e-4)
    # and a smooth approach to a transparent layer as d → 0
    seq = []
    for d in np.geomspace(1e-6, 1.0, 25):
        stack = Stack((Layer.create([sa], [ssr], float(d), 1.4), Layer.create([0.05], [3.0], math.inf, 1.4)), 1.4, 1.0)
        seq.append(compute_profile(stack, [0.0]).R_total[0])
    bare = compute_profile(Stack((Layer.create([0.05], [3.0], math.inf, 1.4),), 1.4, 1.0), [0.0]).R_total[0]
    assert seq[0] == pytest.approx(bare, rel=1e-4)
    assert np.all(np.abs(np.diff(seq)) < 0.05)


def test_random_stacks_invariants():
    """Seeded sweep over extreme ranges (relative indices below 1 from the media around): finite, ≥ 0, R + T ≤ 1."""
    from multilayer_skin.addon.physics.models import stack_spectra

    rng = np.random.default_rng(20261213)
    worst = 0.0
    for trial in range(2500):
        n_layers = int(rng.integers(1, 4))
        layers = []
        for i in range(n_layers):
            sa = 10 ** rng.uniform(-6, 2, 3) * (rng.random(3) > 0.05)
            ssr = 10 ** rng.uniform(-3, 2.5, 3)
            last = i == n_layers - 1
            d = math.inf if last and rng.random() < 0.5 else float(10 ** rng.uniform(-4, 2))
            layers.append(Layer.create(sa, ssr, d, float(rng.uniform(1.0, 2.0))))
        stack = Stack(tuple(layers), float(rng.uniform(1.0, 1.6)), float(rng.uniform(1.0, 1.6)))
        s = stack_spectra(stack, np.array([0.0, 1.0, 30.0]))
        R, T = s.R_down, s.T_down + s.T_collimated[:, None]
        assert np.all(np.isfinite(R)) and np.all(np.isfinite(T)), trial
        assert np.all(R >= -1e-12) and np.all(T >= -1e-12), trial
        worst = max(worst, float((R[:, 0] + T[:, 0]).max()))
        if trial % 25 == 0:
            prof = compute_profile(stack)
            assert np.all(np.isfinite(prof.R)) and np.all(prof.R >= 0) and np.all(prof.T >= 0)
    assert worst <= 1 + 1e-9


def test_dipole_rejected_for_layered_or_finite():
    two = Stack((Layer.create([0.1], [4.5], 0.25, 1.4), Layer.create([0.05], [3.0], math.inf, 1.4)))
    with pytest.raises(InputError, match="dipole"):
        compute_profile(two, model="dipole")
    with pytest.raises(InputError, match="dipole"):
        compute_profile(one_layer(0.1, 1.0, 1.4, 2.0), model="dipole")
