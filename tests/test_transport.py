"""The transport model (discrete ordinates per spatial frequency): published values, second methods, the Monte Carlo."""

import math
import warnings
from dataclasses import replace

import numpy as np
import pytest
from multilayer_skin.addon.errors import InputError
from multilayer_skin.addon.physics import halfspace_table
from multilayer_skin.addon.physics import transport as tr
from multilayer_skin.addon.physics.adding_doubling import stack_totals
from multilayer_skin.addon.physics.beam_diffusion import single_scattering
from multilayer_skin.addon.physics.fresnel import rough_dielectric_reflectance, rough_internal_reflectances
from multilayer_skin.addon.physics.layers import Layer, Stack
from multilayer_skin.addon.physics.montecarlo import simulate_stack
from multilayer_skin.addon.physics.models import BEST_MODEL, usable_model
from multilayer_skin.addon.physics.profile import compute_profile, total_reflectance
from multilayer_skin.addon.skin.parameters import skin_stack
from multilayer_skin.addon.skin.presets import load_library
from multilayer_skin.addon.skin.spectral_profile import ColourSettings
from scipy import special
from test_profile import HARD  # the same hard cases the multipole is held to


def _one(albedo, g, d, eta, above=1.0, below=1.0):
    return Stack((Layer.create([1 - albedo], sigma_s=[albedo], g=[g], thickness_mm=d, eta=eta),), above, below)


def _totals(stack, tolerance=1e-4):
    prof = compute_profile(stack, [0.0], model="transport", tolerance=tolerance)
    return prof.R_total[0], prof.T_total[0]


@pytest.mark.parametrize("tol,rel", [(1e-4, 5e-4), (1e-6, 5e-4)])  # converged totals at every setting
def test_van_de_hulst_slab(tol, rel):
    """n = 1, albedo 0.9, τ = 2, g = 0.75: R 0.09739, T 0.66096 (van de Hulst 1980, physics.md)."""
    R, T = _totals(_one(0.9, 0.75, 2.0, 1.0), tol)
    assert R == pytest.approx(0.09739, rel=rel)
    assert T == pytest.approx(0.66096, rel=rel)


@pytest.mark.parametrize("tol,rel", [(1e-4, 1e-3), (1e-6, 1e-3)])
def test_giovanelli_half_space(tol, rel):
    """n = 1.5, albedo 0.9, g = 0: 0.2600 including the 0.04 specular part (per unit incident flux)."""
    R, _ = _totals(_one(0.9, 0.0, math.inf, 1.5), tol)
    assert 0.04 + 0.96 * R == pytest.approx(0.2600, rel=rel)


@pytest.mark.parametrize("albedo,expected", [(0.5, 0.0538), (0.9, 0.2579), (0.99, 0.6210)])
def test_half_space_table(albedo, expected):
    """physics.md §1.5, n = 1.4, g = 0 half-space totals."""
    assert _totals(_one(albedo, 0.0, math.inf, 1.4))[0] == pytest.approx(expected, rel=2e-3)  # table's 3–4 digits


@pytest.mark.parametrize("epi,derm,exact", [((0.1, 4.5, 0.25), (0.015, 2.4), 0.6133), ((0.45, 6.0, 0.25), (0.05, 3.0), 0.3783),
                                             ((3.0, 6.0, 0.25), (0.05, 3.0), 0.1054), ((0.45, 6.0, 1.0), (0.05, 3.0), 0.3160)])
def test_two_layer_exact_totals(epi, derm, exact):
    """physics.md §3.2 (adding-doubling / MC, epidermis over a half-space dermis, g = 0): within 0.2 % (the table's
    four digits; measured ≤ 0.09 %)."""
    st = Stack((Layer.create([epi[0]], [epi[1]], epi[2], 1.4), Layer.create([derm[0]], [derm[1]], math.inf, 1.4)))
    assert _totals(st)[0] == pytest.approx(exact, rel=2e-3)


@pytest.mark.parametrize("albedo,g,d,eta", [(0.99, 0.8, math.inf, 1.4), (0.8, 0.8, 0.5, 1.4), (0.95, 0.9, 3.0, 1.33),
                                           (0.6, 0.0, 1.0, 1.0), (0.999, 0.5, 10.0, 1.4)])
def test_totals_against_adding_doubling(albedo, g, d, eta):
    """Second method: iadpython's adding-doubling totals (32 quadrature points; air on both sides).

    Within 0.1 % (measured ≤ 0.03 %): the totals come from the azimuth-averaged solve. The default 4 × 6
    directions alone had been 3.5 % low on R of the thin (τ = 0.5) forward-scattering slab and 1.8 % high at
    g = 0.9.
    """
    st = _one(albedo, g, d, eta)
    R_ad, T_ad = stack_totals(st, 32)
    R, T = _totals(st)
    assert R == pytest.approx(R_ad[0], rel=1e-3)
    assert T == pytest.approx(T_ad[0], rel=1e-3, abs=1e-6)


@pytest.mark.parametrize("albedo,g,d,eta,above,below", [(0.8, 0.8, 0.5, 1.4, 1.0, 1.4), (0.8, 0.0, 0.5, 1.4, 1.0, 1.4),
                                                         (0.9, 0.0, 1.0, 1.33, 1.5, 1.5)])
def test_totals_against_monte_carlo_other_media(albedo, g, d, eta, above, below):
    """Media other than air outside (index-matched bottom; η < 1 at both faces), where adding-doubling's
    glass-slide model does not apply: the Monte Carlo totals within 1.5 % + 3 s.e."""
    st = _one(albedo, g, d, eta, above, below)
    mc = simulate_stack(st, 100_000, [0.0, 1.0], seed=3)
    R, T = _totals(st)
    assert abs(R / mc.R_total[0] - 1) < 0.015 + 3 * mc.R_total_se[0] / mc.R_total[0]
    assert abs(T / mc.T_total[0] - 1) < 0.015 + 3 * mc.T_total_se[0] / mc.T_total[0]


def test_beam_reflected_by_the_bottom_face():
    """A thin slab in air: the beam that the bottom face reflects comes back out of the top (MC: R 0.035, not 0.019)."""
    st = _one(0.8, 0.8, 0.5, 1.4)
    mc = simulate_stack(st, 100_000, [0.0, 1.0], seed=4)
    # converged totals: 1.8 % (1.5 s.e.) low; 4 × 6 directions alone were 5 % low
    assert _totals(st)[0] == pytest.approx(mc.R_total[0], rel=0.04)


def test_quadrature_converges():
    """The default setting against the finest one (tolerance 1e-10), a fitzpatrick_i stack at 550 nm."""
    stack = skin_stack(load_library().get("fitzpatrick_i").skin, (550.0,))
    r = np.geomspace(0.5, 2.0, 6)
    coarse = compute_profile(stack, r, model="transport")
    fine = compute_profile(stack, r, model="transport", tolerance=1e-10)
    assert np.max(np.abs(coarse.R[0] / fine.R[0] - 1)) < 0.03
    assert coarse.R_total[0] == pytest.approx(fine.R_total[0], rel=0.01)


def test_cutting_a_medium_into_layers_changes_nothing():
    """A half-space cut into 0.3 mm + 0.2 mm + half-space has the same spectrum (only the doubling steps differ)."""
    k = np.concatenate([[0.0], np.geomspace(1e-2, 1e2, 9)])
    make = lambda d: Layer.create([0.2], sigma_s=[8.0], g=[0.8], thickness_mm=d, eta=1.4)  # noqa: E731
    whole = Stack((make(math.inf),))
    cut = Stack((make(0.3), make(0.2), make(math.inf)))
    a, b = (tr.stack_spectra_channel(s, 0, k, 4, 6) for s in (whole, cut))
    assert np.max(np.abs(b[0] - a[0]) / a[0][0]) < 1e-3


def test_single_scattering_spectrum_against_exact_profile():
    """The solver's once-scattered spectrum (g = 0, no δ-M) against the Hankel transform of the exact R_ss(r)."""
    st = _one(0.3, 0.0, math.inf, 1.4)
    k = np.array([0.0, 0.5, 2.0, 8.0])
    _, _, _, ss_hat, _ = tr.stack_spectra_channel(st, 0, k, 8, 10)
    x, w = np.polynomial.legendre.leggauss(400)
    lo, hi = math.log(1e-6), math.log(60.0)
    r = np.exp(0.5 * (hi - lo) * x + 0.5 * (hi + lo))
    f = single_scattering(0.7, 0.3, 0.0, 1.4, math.inf, r, n=512)
    exact = [np.sum(f * special.j0(kk * r) * 2 * np.pi * r * r * w) * 0.5 * (hi - lo) for kk in k]
    assert np.allclose(ss_hat, exact, rtol=0.03)


def _mc_case(name, lam, g, photons, seed=11):
    lib = load_library()
    base = skin_stack(lib.get(name).skin, (lam,))
    stack = Stack(tuple(Layer.create(L.sigma_a, sigma_s=L.sigma_s_reduced / (1 - g), g=[g], thickness_mm=L.thickness_mm,
                                     eta=L.eta, name=L.name) for L in base.layers), base.outside_eta, base.below_eta)
    ell = float(stack.layers[-1].mean_free_path[0])
    r = np.geomspace(2 * ell, 8 * ell, 6)
    return stack, r, simulate_stack(stack, photons, r, seed=seed)


@pytest.mark.parametrize("name,lam,g", [("fitzpatrick_v", 650.0, 0.8), ("fitzpatrick_v", 650.0, 0.0),
                                        ("fitzpatrick_i", 550.0, 0.8)])
def test_radial_profile_against_monte_carlo(name, lam, g):
    """The cases pbd-ad misses by 20–30 % (thin absorbing epidermis): transport within 10 % + 3 s.e."""
    stack, r, mc = _mc_case(name, lam, g, 200_000)
    prof = compute_profile(stack, r, model="transport")
    tol = 0.10 + 3 * mc.R_se[0] / mc.R[0]
    assert np.all(np.abs(prof.R[0] / mc.R[0] - 1) < tol)
    assert abs(prof.R_total[0] / mc.R_total[0] - 1) < 0.015 + 3 * mc.R_total_se[0] / mc.R_total[0]


@pytest.mark.slow
@pytest.mark.parametrize("name,lam,g", [("fitzpatrick_ii", 650.0, 0.0), ("fitzpatrick_v", 550.0, 0.8)])
def test_near_field_against_monte_carlo(name, lam, g):
    """Issue #13's near field, against the project's MC with fine annuli (±5 % of r): within 10 % at 0.1 mm and 5 %
    from 0.2 mm (+ 3 s.e.). Measured at 10⁶ photons on fitzpatrick_ii/v, 450–650 nm, g 0.8 and 0: at most +7.4 %
    at 0.1 mm (this first case) and +2.9 % from 0.2 mm; the multipole +26…+147 % at 0.1 mm."""
    stack, _, _ = _mc_case(name, lam, g, 64)
    r = np.array([0.1, 0.2, 0.5])
    mc = simulate_stack(stack, 400_000, r, seed=21)
    err = np.abs(compute_profile(stack, r, model="transport").R[0] / mc.R[0] - 1)
    tol = np.array([0.10, 0.05, 0.05]) + 3 * mc.R_se[0] / mc.R[0]
    assert np.all(err < tol), (err, tol)


@pytest.mark.slow
@pytest.mark.parametrize("name,lam,g", [("fitzpatrick_ii", 650.0, 0.0), ("fitzpatrick_v", 550.0, 0.8)])
def test_near_field_against_monte_carlo_under_the_rough_face(name, lam, g):
    """The same bar under the skin's own surface (GGX roughness 0.4, which the Monte Carlo samples facet by facet
    and transport models per direction, :func:`.transport._rough_face_reflectance`): within 10 % at 0.1 mm and 5 %
    from 0.2 mm to 1 mm (+ 3 s.e.), totals within 1 %. Measured: +1.5/−1.3/−2.6/−1.4 % and +0.6/−1.2/+1.9/+1.1 %,
    totals −0.01 % and +0.24 %."""
    stack, _, _ = _mc_case(name, lam, g, 64)
    stack = replace(stack, roughness=0.4)
    r = np.array([0.1, 0.2, 0.5, 1.0])
    mc = simulate_stack(stack, 400_000, r, seed=21)
    prof = compute_profile(stack, r, model="transport")
    err = np.abs(prof.R[0] / mc.R[0] - 1)
    tol = np.array([0.10, 0.05, 0.05, 0.05]) + 3 * mc.R_se[0] / mc.R[0]
    assert np.all(err < tol), (err, tol)
    assert abs(prof.R_total[0] / mc.R_total[0] - 1) < 0.01 + 3 * mc.R_total_se[0] / mc.R_total[0]


def test_default_and_totals_consistent():
    assert BEST_MODEL == "transport"
    stack = skin_stack(load_library().get("fitzpatrick_iii").skin, (450.0, 550.0, 650.0))
    prof = compute_profile(stack, model="transport")
    assert np.allclose(prof.R_total, total_reflectance(stack, "transport"), rtol=1e-12)
    r = prof.r_mm
    energy = np.trapz(prof.R * 2 * np.pi * r, r, axis=-1)
    assert np.allclose(energy, prof.R_total, rtol=0.03)


def test_mixed_indices():
    st = Stack((Layer.create([0.1], [4.5], 0.25, 1.4), Layer.create([0.05], [3.0], math.inf, 1.44)))
    with pytest.raises(InputError, match="one refractive index"):
        compute_profile(st, model="transport")
    assert usable_model(st, "transport")[0] == "pbd"


def test_adding_doubling_refuses_other_media_below():
    """iadpython's model has the same medium above and below: a finite stack over index 1.4 is refused
    (it used to be answered as if air were below); the adding-doubling models fall back, transport does not."""
    st = _one(0.8, 0.8, 0.5, 1.4, 1.0, 1.4)
    with pytest.raises(InputError, match="same medium above and below"):
        stack_totals(st)
    assert usable_model(st, "pbd-ad")[0] == "pbd"
    assert usable_model(st, "transport")[0] == "transport"


@pytest.mark.parametrize("case", sorted(HARD))
def test_hard_cases(case):
    sa, ssr, d, eta = HARD[case]
    ell = 1 / (sa[0] + ssr[0])
    stack = Stack((Layer.create(sa, ssr, d, eta),), 1.0, 1.0)
    prof = compute_profile(stack, [0.0, ell, 10 * ell, 1e4 * ell], model="transport")
    for arr in (prof.R, prof.T, prof.R_total, prof.T_total):
        assert np.all(np.isfinite(arr)) and np.all(arr >= 0)
    assert prof.R_total[0] + prof.T_total[0] <= 1 + 1e-9


def chandrasekhar_albedo(omega: float, n: int = 200) -> float:
    """Plane albedo at normal incidence of an isotropically scattering half-space without a boundary,
    A(1) = 1 − H(1) √(1 − ω), with Chandrasekhar's H from 1/H(μ) = √(1 − ω) + (ω/2) ∫₀¹ μ′ H(μ′) / (μ + μ′) dμ′."""
    x, w = np.polynomial.legendre.leggauss(n)
    mu, w = 0.5 * (x + 1.0), 0.5 * w
    h = np.ones(n)
    for _ in range(5000):
        new = 1.0 / (math.sqrt(1 - omega) + 0.5 * omega * (w * mu * h / (mu[:, None] + mu[None, :])).sum(axis=1))
        if np.max(np.abs(new - h)) < 1e-13:
            break
        h = new
    return 1.0 - math.sqrt(1 - omega) / (math.sqrt(1 - omega) + 0.5 * omega * float((w * mu * h / (1 + mu)).sum()))


@pytest.mark.parametrize("omega", [0.5, 0.9, 0.999, 0.99999, 1.0])
def test_near_conservative_half_space_against_chandrasekhar(omega):
    """Issue #13 defect 5: the doubling's thin start slab lost O(Δ²) per unit depth, a spurious absorption that
    took a σa = 0 half-space to R = 0.993 (η = 1) and albedo 0.99999 to −0.22 %. The half-space now comes from the
    eigenmodes of the discrete-ordinates equations, with no thin slab: transport meets Chandrasekhar's H-function
    albedo within 3e-5 at every albedo, 1 included (measured ≤ 1.6e-5)."""
    R = total_reflectance(_one(omega, 0.0, math.inf, 1.0), "transport")[0]
    assert R == pytest.approx(chandrasekhar_albedo(omega), abs=3e-5)


def test_thick_conservative_slab_keeps_its_energy():
    """σa = 0, τ = 1000, g = 0, η = 1: R + T = 1 within 1e-5 (it lost 0.6 %) and R, T are adding-doubling's."""
    stack = _one(1.0, 0.0, 1000.0, 1.0)
    R, T = tr.transport_spectra(stack, np.array([0.0]))[:2]
    R_total = float(R[0, 0] + tr.single_scattering_totals(stack)[0])
    T_total = float(T[0, 0] + tr.transport_spectra(stack, np.array([0.0]))[2][0])
    assert R_total + T_total == pytest.approx(1.0, abs=1e-5)
    r_ad, t_ad = stack_totals(stack)
    assert R_total == pytest.approx(float(r_ad[0]), abs=2e-5) and T_total == pytest.approx(float(t_ad[0]), abs=2e-5)


def test_real_basis_is_unitary_and_makes_operators_real():
    V = tr.real_basis(3, 5)
    assert np.allclose(V.conj().T @ V, np.eye(15))
    q = tr.quadrature(3, 5)
    a = 2.0 + 1j * 3.0 * q.sx / q.mu  # the extinction of one frequency: mirror pairs are conjugate
    assert np.abs((V.conj().T @ np.diag(np.exp(-a)) @ V).imag).max() < 1e-14


def test_solvers_run_with_one_blas_thread():
    """The solvers' small matrices run on one BLAS thread (a multi-threaded BLAS spinning against other busy
    cores made a skin profile 15× slower), and the caller's own setting is back afterwards."""
    threadpoolctl = pytest.importorskip("threadpoolctl")
    from multilayer_skin.addon.physics import adding_doubling, beam_diffusion, transport
    from multilayer_skin.addon.physics.blas import one_blas_thread

    ctl = threadpoolctl.ThreadpoolController()
    if not ctl.select(user_api="blas").lib_controllers:
        pytest.skip("no BLAS library loaded")
    seen = []

    @one_blas_thread
    def probe():
        seen.append([lib.num_threads for lib in threadpoolctl.ThreadpoolController().select(user_api="blas")
                     .lib_controllers])

    with ctl.limit(limits=2, user_api="blas"):
        before = [lib.num_threads for lib in threadpoolctl.ThreadpoolController().select(user_api="blas").lib_controllers]
        probe()
        after = [lib.num_threads for lib in threadpoolctl.ThreadpoolController().select(user_api="blas").lib_controllers]
    assert seen == [[1] * len(before)] and after == before
    for fn in (transport.transport_spectra, beam_diffusion.layered_spectra_beam, adding_doubling.stack_totals):
        assert getattr(fn, "__wrapped__", None) is not None, fn  # decorated


def test_total_internal_reflection_at_the_bottom_face_is_resolved():
    """Issue #13 defect 1: an index-matched top (no TIR there) over air below (TIR at the bottom face). The
    direction grid is split at every face's critical angle now, not only the top's: at the default tolerance T was
    0.232 against the project's Monte Carlo 0.272 (−15 %); now within 1.5 % in R and T, and the finest setting
    converges onto the Monte Carlo."""
    from multilayer_skin.addon.physics.profile import compute_profile

    stack = Stack((Layer(np.array([0.1]), np.array([0.9]), 2.0, 1.4, "slab", np.array([0.0])),), 1.4, 1.0)
    mc = simulate_stack(stack, 200_000, np.array([0.5, 1.0]), seed=3)
    R_mc, T_mc = float(mc.R_total[0]), float(mc.T_total[0])
    for tol, rel in ((1e-4, 0.015), (1e-8, 0.006)):
        p = compute_profile(stack, None, model="transport", tolerance=tol)
        assert float(p.R_total[0]) == pytest.approx(R_mc, rel=rel), tol
        assert float(p.T_total[0]) == pytest.approx(T_mc, rel=rel), tol


def test_a_forward_peak_no_setting_resolves_is_named():
    """Issue #13 defect 4 (part): for g ≥ 0.93 no angular setting keeps the δ-M peak below MAX_PEAK and the finest
    was used silently; the profile now says so (and says nothing at g = 0.9, which 8 × 10 resolves)."""
    from multilayer_skin.addon.physics.profile import compute_profile

    for g, named in ((0.95, True), (0.9, False), (0.8, False)):
        prof = compute_profile(_one(0.99, g, math.inf, 1.4), None, model="transport")
        assert any("forward peak" in w for w in prof.warnings) == named, (g, prof.warnings)
    assert tr.setting_warning(_one(0.99, 0.95, math.inf, 1.4), 1e-4).startswith("anisotropy g = 0.95")


@pytest.mark.parametrize("g", [0.8, 0.9])
def test_phase_matrices_conserve_energy_and_stay_reciprocal(g):
    """Issue #13 defect 3: after the split at the critical angle each μ sub-rule has N_μ/2 nodes, so the δ-M series
    is integrated only approximately (columns summed to 0.992–1.012 at 4 × 6); dividing each column by its sum made
    P(i←j) ≠ P(j←i). Reciprocity (the HG phase function depends on the angle between the directions only) and unit
    scattering probability must both hold exactly."""
    q = tr.quadrature(4, 6, (tr.critical_cosine(1.4),))
    same, opp, _, _ = tr.phase_matrices(q, tr.delta_m(g, tr.legendre_order(4, 6))[1])
    assert np.allclose((same + opp).T @ q.w, 1.0, atol=1e-12)
    assert np.abs(same - same.T).max() < 1e-14 and np.abs(opp - opp.T).max() < 1e-14


def test_slab_reflection_is_reciprocal():
    """Helmholtz reciprocity of the solved slab: the BRDF R_ij / (μ_j w_j) of a finite forward-scattering slab (k = 0,
    back in the direction basis) is symmetric, and its eigenmode operators agree with adding the slab's two halves."""
    n_mu, n_phi, g = 4, 6, 0.8
    mu_c = (tr.critical_cosine(1.4),)
    q = tr.quadrature(n_mu, n_phi, mu_c)
    phases = tr._phases(n_mu, n_phi, mu_c, g)
    V = tr.real_basis(n_mu, n_phi)
    k = np.array([0.0, 3.0])
    whole = tr.slab(k, 1.0, 0.9, phases, q, 1.0)
    R = (V @ whole.R[0] @ V.conj().T).real
    brdf = R / (q.mu * q.w)[None, :]
    assert np.abs(brdf - brdf.T).max() < 1e-10 * np.abs(brdf).max()
    half = tr.Interior.of(tr.slab(k, 1.0, 0.9, phases, q, 0.5))
    both = tr._add(half, half)
    for mine, added in ((whole.R, both.Rt), (whole.T, both.Tt), (whole.u, both.ut), (whole.d, both.dt)):
        assert np.allclose(mine, added, atol=1e-10)


def test_batched_matrix_exponential_against_closed_forms_and_scipy():
    """The transport's own e^A (a degree-18 Taylor polynomial with scaling and squaring, per matrix): a rotation
    generator's exponential is the rotation (closed form, angles up to 10³ rad), a nilpotent one's its finite Taylor
    series, the zero matrix's the identity; and 300 random real and complex matrices, ‖A‖ from 10⁻⁶ to 10⁴, as
    scipy.linalg.expm (Padé 13) gives them: within 2e-12 of the largest entry (measured ≤ 1.2e-12, at ‖A‖ ≈ 4600,
    where the Taylor step's 13 squarings against scipy's 11 double the rounding; a wrong coefficient is ~1e-4 off)."""
    import scipy.linalg
    from multilayer_skin.addon.physics.expm import expm

    angle = np.array([0.0, 1e-6, 0.5, 3.0, 1e3])
    rot = np.zeros((5, 2, 2))
    rot[:, 0, 1], rot[:, 1, 0] = -angle, angle
    want = np.stack([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]]).transpose(2, 0, 1)
    assert np.allclose(expm(rot), want, rtol=0, atol=1e-12)
    nil = np.array([[0.0, 2.0, 3.0], [0.0, 0.0, 5.0], [0.0, 0.0, 0.0]])
    assert np.allclose(expm(nil), np.eye(3) + nil + nil @ nil / 2, rtol=0, atol=1e-14)
    assert np.allclose(expm(np.zeros((2, 4, 4))), np.eye(4)[None], rtol=0, atol=1e-15)
    rng = np.random.default_rng(11)
    scale = 10.0 ** rng.uniform(-6, 4, 300)[:, None, None]
    decay = np.eye(6) * rng.uniform(1.0, 10.0, (300, 1, 6)) + 0.1 * rng.standard_normal((300, 6, 6))
    real = -decay * scale  # decaying (diagonally dominant), like −A d of a slab
    cplx = (rng.standard_normal((300, 6, 6)) + 1j * rng.standard_normal((300, 6, 6))) * np.minimum(scale, 30.0)
    for A in (real, cplx):
        mine, ref = expm(A), scipy.linalg.expm(A)
        size = np.abs(ref).reshape(300, -1).max(axis=1)
        assert np.all(np.abs(mine - ref).reshape(300, -1).max(axis=1) <= 2e-12 * size)


def test_the_taylor_step_is_the_degree_18_taylor_polynomial():
    """The five-product evaluation of the matrix exponential's Taylor step (Bader, Blanes & Casas 2019: A₃, B₁ … B₄
    in I, x, x², x³, x⁶, then B₁ + (B₂ + C) C with C = A₃B₄ + B₃), multiplied out as scalar polynomials, has the
    coefficients 1/k! of e^x for k = 0 … 18 and nothing beyond (closed form: a mistyped digit in the table shows)."""
    from numpy.polynomial import polynomial as P
    from multilayer_skin.addon.physics.expm import TAYLOR18

    def poly(row):
        out = np.zeros(7)
        out[[0, 1, 2, 3, 6]] = row
        return out

    a3, b1, b2, b3, b4 = (poly(row) for row in TAYLOR18)
    C = P.polyadd(P.polymul(a3, b4), b3)
    taylor = P.polyadd(b1, P.polymul(P.polyadd(b2, C), C))
    assert taylor.size == 19
    assert np.allclose(taylor, [1.0 / math.factorial(j) for j in range(19)], rtol=1e-14, atol=0)


@pytest.mark.parametrize("g", [0.0, 0.8, 0.95])
def test_slab_from_its_half_space_equals_the_eigenmode_slab(g):
    """Two ways to a finite slab's operators: the eigenmodes of the discrete-ordinates equations
    (``slab_operators``) and the half-space's reflection R∞ carried down by e^{−(α − βR∞)z}
    (``slab_from_halfspace``, with the beam response u∞), over the hard cases: optical thickness 10⁻⁴ to 10³, albedo 0.01 to 1 − 10⁻⁹,
    k from 0 to 10³ σt. Equal within 1e-8 of each operator's largest entry (1e-6 at τ = 10⁻⁴, where the operators
    are O(τ) and the eigenmode route and adding the slab's two halves differ from each other as much)."""
    from multilayer_skin.addon.physics.discrete_ordinates import slab_from_halfspace, slab_operators
    mu_c = (tr.critical_cosine(1.4),)
    q = tr.quadrature(4, 6, mu_c)
    S, B, b_down, b_up = tr._scattering_operators(tr._phases(4, 6, mu_c, g), q)
    inv_mu, transverse = tr._streaming_of(q)
    omega = np.repeat([0.01, 0.5, 0.95, 0.999, 1.0 - 1e-9], 5)
    kappa = np.tile([0.0, 1e-3, 0.3, 10.0, 1e3], 5)
    st = np.full(omega.size, 20.0)
    ss = omega * st
    col = lambda x: x[:, None, None]  # noqa: E731
    alpha = col(st) * inv_mu[None] - col(ss) * S[None] + col(kappa * st) * transverse[None]
    beta, m_down, m_up = col(ss) * B[None], ss[:, None] * b_down[None], ss[:, None] * b_up[None]
    R_inf, _, u_inf, _ = slab_operators(alpha, beta, m_down, m_up, st, math.inf)
    for tau in (1e-4, 0.05, 2.0, 50.0, 1e3):
        d = tau / 20.0
        eig = slab_operators(alpha, beta, m_down, m_up, st, d)
        prop = slab_from_halfspace(alpha, beta, m_down, st, R_inf, u_inf, d)
        tol = 1e-6 if tau < 1e-3 else 1e-8
        for a, b in zip(eig, prop):
            scale = np.abs(a).reshape(a.shape[0], -1).max(axis=1)
            assert np.all(np.abs(a - b).reshape(a.shape[0], -1).max(axis=1) <= tol * scale), tau


@pytest.mark.parametrize("g", [0.0, 0.8])
def test_a_slab_on_a_half_space_under_a_face_without_its_own_operators(g):
    """Two ways to the light leaving a slab that lies on a half-space, under a face: adding the slab's R and T
    (``slab_from_propagator``) onto the half-space and closing the rough face's loop (the adding route), and one
    2N × 2N boundary-value solve in the slab's half-space form (``upward_under_face``). Over optical thickness
    10⁻³ to 50, albedo 0.3 to 1 − 10⁻⁶, k from 0 to 10³ σt, a dermis of another medium below: equal within 1e-9 of
    the largest entry."""
    from multilayer_skin.addon.physics.discrete_ordinates import (halfspace_propagator, slab_from_propagator,
                                                                  slab_operators, upward_under_face)
    mu_c = (tr.critical_cosine(1.4),)
    q = tr.quadrature(4, 6, mu_c)
    S, B, b_down, b_up = tr._scattering_operators(tr._phases(4, 6, mu_c, g), q)
    inv_mu, transverse = tr._streaming_of(q)
    f = np.diag(tr._face(4, 6, mu_c, 1.4, 0.4)[0])

    def medium(omega, kappa, st):
        ss = omega * st
        col = lambda x: x[:, None, None]  # noqa: E731
        alpha = col(st) * inv_mu[None] - col(ss) * S[None] + col(kappa * st) * transverse[None]
        return alpha, col(ss) * B[None], ss[:, None] * b_down[None], ss[:, None] * b_up[None]

    omega = np.repeat([0.3, 0.9, 0.99, 1.0 - 1e-6], 5)
    kappa = np.tile([0.0, 1e-3, 0.3, 10.0, 1e3], 4)
    st = np.full(omega.size, 20.0)
    alpha, beta, m_down, m_up = medium(omega, kappa, st)
    R_inf, _, u_inf, _ = slab_operators(alpha, beta, m_down, m_up, st, math.inf)
    st_b = np.full(omega.size, 12.0)  # the body: k is shared, so its κ = k / σt_b
    R_b, _, u_b, _ = slab_operators(*medium(np.full(omega.size, 0.95), kappa * 20.0 / 12.0, st_b), st_b, math.inf)
    for tau in (1e-3, 0.5, 2.0, 50.0):
        d = tau / 20.0
        G, down = halfspace_propagator(alpha, beta, m_down, st, R_inf, u_inf, d)
        e = np.exp(-st * d)
        slab = tr.Slab(*slab_from_propagator(R_inf, u_inf, G, down, st, d), e)
        R_in, u_in = tr._cover(tr.Interior.of(slab), R_b, u_b)
        adding = np.linalg.solve(np.eye(f.size)[None] - R_in * f[None, None, :], u_in[..., None])[..., 0]
        direct = upward_under_face(R_inf, u_inf, G, down, e, R_b, u_b, f)
        scale = np.abs(adding).max(axis=1)
        assert np.all(np.abs(direct - adding).max(axis=1) <= 1e-9 * scale), tau


@pytest.mark.parametrize("preset", ["fitzpatrick_iii", "fitzpatrick_vi"])
def test_the_epidermis_in_half_space_form_gives_the_same_spectra(monkeypatch, preset):
    """The default skin's epidermis above its low frequencies enters the stack in its half-space form
    (``propagated_layer``, ``upward_under_face``); with that path switched off every element goes through the slab's
    own operators and the adding. The stack's spectra agree within 1e-9 (21 wavelengths, 30 frequencies each, rough
    face), and the half-space form did take about half of the elements (the point: 314 of 630)."""
    stack = skin_stack(load_library().get(preset).skin, ColourSettings().wavelengths(), roughness=0.4)
    k = np.concatenate([[0.0], np.geomspace(0.01, 1000.0, 29)])
    chans, ks = np.repeat(np.arange(stack.n_channels), k.size), np.tile(k, stack.n_channels)
    tr.clear_layer_cache()
    taken = []
    real = tr.propagated_layer
    monkeypatch.setattr(tr, "propagated_layer", lambda *a: taken.append(real(*a)[0].size) or real(*a))
    on = tr.stack_spectra_batch(stack, chans, ks, 4, 6)[0]
    monkeypatch.setattr(tr, "propagated_layer", lambda *a: (np.zeros(0, dtype=np.intp), None))
    tr.clear_layer_cache()
    off = tr.stack_spectra_batch(stack, chans, ks, 4, 6)[0]
    tr.clear_layer_cache()
    assert taken[0] > 0.4 * ks.size
    assert np.allclose(on, off, rtol=1e-9, atol=1e-12 * np.abs(off).max())
    q = tr.quadrature(4, 6, (tr.critical_cosine(1.4),))  # a batch left empty by that form: empty operators
    empty = tr.layer_slabs(np.zeros(0), np.zeros(0), np.zeros(0), np.zeros(0), q, (tr.critical_cosine(1.4),), 0.1)
    assert empty.R.shape == (0, 24, 24) and empty.u.shape == (0, 24)


def test_the_profile_says_where_its_near_field_is_resolved():
    """Issue #13 defect 6: the default directions under-resolve the multiply scattered near field. The profile's
    grid names the radius from which R(r) is within 5 % of the finest setting, and it is true there — while inside
    it the default is more than 5 % off somewhere (so the radius is not a formality)."""
    stack = skin_stack(load_library().get("fitzpatrick_iii").skin, (450.0, 550.0, 650.0))
    r = np.geomspace(1e-3, 0.3, 40)
    default = compute_profile(stack, r, model="transport")
    finest = compute_profile(stack, r, model="transport", tolerance=1e-10)
    r0 = default.grid["near_field_resolved_from_mm"]
    assert 0.005 < r0 < 0.05  # one mean free path of the epidermis
    err = np.abs(default.R / finest.R - 1).max(axis=0)
    assert err[r >= r0].max() < 0.05
    assert err[r < r0].max() > 0.05
    assert finest.grid["near_field_resolved_from_mm"] == 0.0


@pytest.mark.parametrize("albedo,g,d", [(0.99, 0.8, 1.0), (0.99, 0.9, 2.0), (0.9, 0.8, 1.0)])
def test_totals_at_the_default_setting_are_converged(albedo, g, d):
    """Issue #13 defect 4: the default tolerance picks 4 × 6 directions, which were 5 % off adding-doubling on a
    slab of one mean free path at g = 0.8. The totals now come from the azimuth-averaged solve (24 directions per
    hemisphere): within 0.2 % of iadpython at 64 quadrature points (measured ≤ 0.12 %; iadpython's own 16-point
    default is 0.4 % off its 64 at g = 0.9), and the error estimate the profile CLI reports is as small."""
    stack = _one(albedo, g, d, 1.4)
    r_ad = float(stack_totals(stack, 64)[0][0])
    actual = abs(_totals(stack)[0] / r_ad - 1)
    estimate = tr.angular_error_estimate(stack, 1e-4)
    assert actual < 0.002 and 0 < estimate < 0.002
    coarse = tr._k0(stack, 0, 4, 6)  # what 4 × 6 directions alone give
    own = coarse[0] + tr._single_scattering_total(stack, 0, tr.legendre_order(4, 6)) + coarse[3]
    assert abs(own / r_ad - 1) > 5 * actual  # the point: the setting's own total is far worse


def test_worker_threads_change_nothing(monkeypatch):
    """The solves split over worker threads give the serial result to round-off, in order (the threads solve other
    batches of channels and frequencies, and a batch's products may round differently in the last bit)."""
    stack = skin_stack(load_library().get("fitzpatrick_v").skin, (450.0, 550.0, 650.0, 750.0))
    k = np.concatenate([[0.0], np.geomspace(0.01, 100.0, 20)])
    tr._channel_cached.cache_clear()
    threaded = tr.transport_spectra(stack, k)
    tr._channel_cached.cache_clear()
    monkeypatch.setattr(tr, "MAX_WORKERS", 1)
    serial = tr.transport_spectra(stack, k)
    for a, b in zip(threaded, serial):
        assert np.allclose(a, b, rtol=1e-12, atol=1e-15)  # measured 1.7e-13


def test_solves_in_this_thread_keep_the_work_in_the_calling_thread(monkeypatch):
    """Inside ``solves_in_this_thread`` every piece of :func:`in_parallel` runs in the caller (a lookup sample on
    its own thread, the pool already one thread per core); outside it the pieces are shared with worker threads
    when there are several cores (the caller takes one); and the switch is this thread's only and undone on
    leaving."""
    import threading

    monkeypatch.setattr(tr.os, "cpu_count", lambda: 2)
    me = threading.current_thread()

    def where(_):
        return threading.current_thread()

    with tr.solves_in_this_thread():
        assert set(tr.in_parallel(where, range(4))) == {me}
        other = []
        t = threading.Thread(target=lambda: other.extend(tr.in_parallel(where, range(4))))
        t.start()
        t.join(10)
        assert set(other) - {t}  # another thread is not switched: some of its pieces went to workers
    assert set(tr.in_parallel(where, range(4))) - {me}


def test_a_lookup_sample_re_solves_only_the_layer_it_changes(monkeypatch):
    """Doubling the melanin changes the epidermis only: the dermis's operators are reused at the frequencies both
    stacks share (a fixed frequency lattice), and the result is the cold solve's."""
    params = load_library().get("fitzpatrick_iii").skin
    lam = (450.0, 550.0, 650.0)
    a, b = skin_stack(params, lam), skin_stack(params.replace(melanin=2 * params.melanin), lam)
    k = np.concatenate([[0.0], np.geomspace(0.01, 300.0, 30)])
    calls = []  # the thickness of every layer solved (directly, or from its tabulated half-space)
    for name in ("_slab_elements", "_slab_from_table"):
        real = getattr(tr, name)
        monkeypatch.setattr(tr, name, lambda *args, real=real: calls.append(args[-1]) or real(*args))
    real_half = tr._halfspace_from_table
    monkeypatch.setattr(tr, "_halfspace_from_table", lambda *args: calls.append(math.inf) or real_half(*args))
    tr._channel_cached.cache_clear(), tr.clear_layer_cache()
    tr.transport_spectra(a, k)
    calls.clear()
    warm = tr.transport_spectra(b, k)
    assert sorted(set(calls)) == [b.layers[0].thickness_mm]  # the epidermis only
    tr._channel_cached.cache_clear(), tr.clear_layer_cache()
    cold = tr.transport_spectra(b, k)
    for x, y in zip(warm, cold):
        assert np.allclose(x, y, rtol=1e-12, atol=0)


def test_default_frequency_lattice_against_a_dense_full_one(monkeypatch):
    """The default lattice (:data:`SETTINGS`' 8 per decade, every 4th node outside [0.1/L, 2σt], a degree-7 spline
    in ln k) against every node of 32 per decade (the second method): R(r) within 0.5 % from 0.01 mm out wherever R
    is above 1e-3 of R(0.05 mm) and within 1.5 % down to 1e-5 of it (measured 0.37 % at both; a cubic spline on the
    same nodes was 41 % off in the far tail), with a third of the solves; totals identical. Every layer solved
    directly (the half-space table's own error, ~1e-5 of the near field, is tested against the same direct solves
    in tests/test_halfspace_table.py; at 32 per decade the lattice resolves its ripple)."""
    monkeypatch.setattr(halfspace_table, "ENABLED", False)
    stack = skin_stack(load_library().get("fitzpatrick_vi").skin, (420.0, 440.0, 560.0, 700.0))
    r = np.concatenate([[0.0], np.geomspace(0.005, 20.0, 120)])
    default = compute_profile(stack, r, model="transport")
    per_decade = tr.settings_for(1e-4, tr.max_anisotropy(stack))[2]
    solves = [len(tr.coarse_frequencies(stack, c, 3000.0, per_decade)) for c in range(4)]
    full = [len(tr.coarse_frequencies(stack, c, 3000.0, 32, sparse=False)) for c in range(4)]
    assert all(s < 0.4 * f for s, f in zip(solves, full))  # the point: far fewer solves
    tr._channel_cached.cache_clear(), tr.clear_layer_cache()
    monkeypatch.setattr(tr, "SETTINGS", ((1e-5, 4, 6, 32),) + tr.SETTINGS[1:])
    monkeypatch.setattr(tr, "SPARSE_EVERY", 1)
    dense = compute_profile(stack, r, model="transport")
    ref = dense.R[:, np.searchsorted(r, 0.05)][:, None]
    for level, bound in ((1e-3, 0.005), (1e-5, 0.015)):
        keep = (r[None, :] >= 0.01) & (dense.R > level * ref)
        assert np.max(np.abs(default.R[keep] / dense.R[keep] - 1)) < bound
    assert np.array_equal(default.R_total, dense.R_total)


def test_totals_sweep_against_adding_doubling():
    """Single slabs in air (albedo 0.5–0.999, g 0–0.9, τ 0.1–∞, η 1.4) against iadpython at 32 points: the totals of
    the default setting within 0.2 % (0.4 % where R < 0.01; measured ≤ 0.2 % and 0.34 %). The 4 × 6 directions
    alone were up to 5.6 % off."""
    worst = 0.0
    for albedo in (0.5, 0.9, 0.99, 0.999):
        for g in (0.0, 0.5, 0.8, 0.9):
            for d in (0.1, 1.0, 10.0, math.inf):
                st = _one(albedo, g, d, 1.4)
                r_ad = float(stack_totals(st, 32)[0][0])
                err = abs(_totals(st)[0] / r_ad - 1)
                assert err < (2e-3 if r_ad >= 0.01 else 4e-3), (albedo, g, d, err)
                worst = max(worst, err)
    assert worst > 1e-5  # a real comparison, not the same numbers twice


def test_a_rough_surface_lets_more_light_out():
    """A rough top face (``Stack.roughness``): smooth at roughness 0, energy kept by a conservative half-space under
    a rough face (within 1e-3), and fitzpatrick_iii's three reference bands 2–5 % brighter at roughness 0.4
    (+2.4/+3.4/+4.0 %; Cycles' flat-slab renders, rough Glass against smooth Glass: +1.1/+2.0/+4.0 %, README)."""
    stack = skin_stack(load_library().get("fitzpatrick_iii").skin, (615.0, 566.0, 449.0))
    smooth, _ = tr.rough_surface_totals(stack, 0.0)
    assert np.allclose(smooth, compute_profile(stack, [0.0], model="transport").R_total, rtol=1e-12)
    rough, _ = tr.rough_surface_totals(stack, 0.4)
    assert np.all((rough / smooth > 1.01) & (rough / smooth < 1.06))
    assert np.allclose(rough, compute_profile(replace(stack, roughness=0.4), [0.0], model="transport").R_total,
                       rtol=1e-12)  # the profile's totals are the rough face's
    conservative = _one(1.0, 0.8, math.inf, 1.4)
    assert tr.rough_surface_totals(conservative, 0.4)[0][0] == pytest.approx(1.0, abs=1e-3)
    with pytest.raises(InputError, match="roughness"):
        tr.rough_surface_totals(stack, 1.5)


@pytest.mark.parametrize("roughness", [float("nan"), -0.1, 1.5, True, "0.4"])
def test_a_stack_refuses_a_roughness_outside_0_1(roughness):
    with pytest.raises(InputError, match="roughness"):
        replace(_one(0.9, 0.8, math.inf, 1.4), roughness=roughness)


def test_the_rough_face_against_the_monte_carlo():
    """Transport under a rough face (GGX 0.4, η 1.4: each direction reflected back into its mirror direction with
    the rough internal reflectance) against the project's Monte Carlo, whose photons meet sampled microfacets
    (visible normals, the reflected light spread over directions): the total and what the rough face adds to the
    smooth one's, and R(r) where the Monte Carlo resolves it. Measured: totals 0.4984 vs 0.4978 ± 0.0005, the
    increase +0.0116 vs +0.0110; R(r) within 3 % from 0.1 to 2 mm."""
    half = Stack((Layer.create([0.05], sigma_s=[2.0], g=[0.0], thickness_mm=math.inf, eta=1.4),), 1.0, 1.4)
    r = np.geomspace(0.05, 5.0, 24)
    mc, tp = {}, {}
    for rough in (0.0, 0.4):
        st = replace(half, roughness=rough)
        mc[rough] = simulate_stack(st, 400_000, r, seed=5)
        tp[rough] = compute_profile(st, r, model="transport")
    ref, prof = mc[0.4], tp[0.4]
    assert ref.R_specular == pytest.approx(rough_dielectric_reflectance(1.4, 0.4), rel=1e-12)
    assert prof.R_total[0] == pytest.approx(ref.R_total[0], abs=3 * ref.R_total_se[0] + 1e-3)
    gain_mc = ref.R_total[0] - mc[0.0].R_total[0]
    gain_tp = prof.R_total[0] - tp[0.0].R_total[0]
    assert 0.005 < gain_tp < 0.02 and gain_tp == pytest.approx(gain_mc, abs=2e-3)
    sel = (r >= 0.1) & (r <= 2.0)
    rel = np.abs(prof.R[0, sel] / ref.R[0, sel] - 1)
    assert np.all(rel < 0.05 + 3 * ref.R_se[0, sel] / ref.R[0, sel]), rel


def test_rough_single_scattering_against_direct_quadrature():
    """The exact once-scattered R(r) under a rough face, which lets light out above the smooth face's critical
    depth too: against scipy's adaptive quadrature over depth of the same integrand (measured 2e-5)."""
    from scipy.integrate import quad

    sa, ss, g, eta, d = 0.5, 20.0, 0.8, 1.4, 0.1
    for r in (0.001, 0.01, 0.05, 0.2):
        def f(t, r=r):
            dist = math.hypot(r, t)
            c = t / dist
            den = 1 + g * g + 2 * g * c
            trans = 1 - rough_internal_reflectances(eta, 0.4, np.array([max(c, 1e-6)]))[0]
            return ss * math.exp(-(sa + ss) * (t + dist)) * (1 - g * g) / (4 * math.pi * den**1.5) * trans * c / dist**2
        t_c = r * math.sqrt(eta * eta - 1)
        with warnings.catch_warnings():  # quad's round-off notice at its 1.5e-8 default: far below the test's 1e-3
            warnings.simplefilter("ignore")
            want, _ = quad(f, 0, d, limit=400, points=[t_c] if t_c < d else None)
        got = single_scattering(sa, ss, g, eta, d, np.array([r]), roughness=0.4)[0]
        assert got == pytest.approx(want, rel=1e-3), r
    smooth = single_scattering(sa, ss, g, eta, d, np.array([0.2]))[0]
    assert smooth == 0.0  # beyond the critical depth of a 0.1 mm layer: nothing leaves a smooth face


def test_models_without_a_rough_face_say_so():
    st = replace(_one(0.9, 0.8, math.inf, 1.4), roughness=0.4)
    prof = compute_profile(st, [0.1, 1.0], model="multipole")
    assert any("roughness 0.4 ignored" in w for w in prof.warnings)
    assert not any("ignored" in w for w in compute_profile(st, [0.1, 1.0], model="transport").warnings)


def test_operators_at_minus_k_are_the_mirror_images():
    """The symmetry the low-frequency interpolation rests on: solved directly (eigenmodes) at −k, every operator is
    S A(k) S with S the real basis's mirror signs, for a thin and a thick slab and a half-space."""
    mu_c = (tr.critical_cosine(1.4),)
    q = tr.quadrature(4, 6, mu_c)
    ops, streaming = tr._scattering_operators(tr._phases(4, 6, mu_c, 0.8), q), tr._streaming_of(q)
    s = tr._mirror_signs(4, 6)
    assert set(s.tolist()) == {-1.0, 1.0}
    k = np.array([0.3, 4.0, 60.0])
    for d in (0.02, 0.5, math.inf):
        plus = tr._slab_elements(k, np.full(3, 30.0), np.full(3, 27.0), ops, streaming, q, d)
        minus = tr._slab_elements(-k, np.full(3, 30.0), np.full(3, 27.0), ops, streaming, q, d)
        for name in ("R", "T", "u", "d"):
            a, b = getattr(plus, name), getattr(minus, name)
            flipped = s[:, None] * a * s[None, :] if a.ndim == 3 else s * a
            assert np.allclose(b, flipped, rtol=0, atol=1e-12 * max(np.abs(a).max(), 1e-300)), (d, name)


@pytest.mark.parametrize("g", [0.8, 0.0])  # with the half-space table (the default skin's g) and without
def test_low_frequencies_interpolated_equal_direct_solves(g):
    """A finite layer's operators below LOW_K come from LOW_NODES Chebyshev solves (:func:`layer_slabs`); against
    the eigenmode solve at each frequency (the second method) over albedo 0.3 to 1 (σa = 0 included), optical
    thickness 0.05 to 100 and thickness 0.02 to 3 mm: within 1e-4 of each operator's largest entry (measured ≤ 3e-5
    on skin media), and the exact value at k = 0."""
    mu_c = (tr.critical_cosine(1.4),)
    q = tr.quadrature(4, 6, mu_c)
    ops, streaming = tr._scattering_of(4, 6, mu_c, g), tr._streaming(4, 6, mu_c)
    for omega in (0.3, 0.9, 0.99, 0.9999, 1.0):
        for st, d in ((20.0, 0.1), (60.0, 0.02), (2.5, 0.02), (30.0, 3.0)):
            top = tr.low_frequency_nodes(st, d)[-1]
            k = np.concatenate([[0.0], np.geomspace(1e-3 * top, top, 9)])
            tr.clear_layer_cache()
            got = tr.layer_slabs(k, np.full(k.size, st), np.full(k.size, omega * st), np.full(k.size, g), q, mu_c, d)
            ref = tr._slab_elements(k, np.full(k.size, st), np.full(k.size, omega * st), ops, streaming, q, d)
            for name in ("R", "T", "u", "d"):
                a, b = getattr(ref, name), getattr(got, name)
                scale = np.abs(a).reshape(k.size, -1).max(axis=1)
                err = np.abs(a - b).reshape(k.size, -1).max(axis=1)
                assert np.all(err <= 1e-4 * scale), (omega, st, d, name, float(np.max(err / scale)))
                assert err[0] <= 1e-8 * scale[0]  # k = 0 is a node: solved
    tr.clear_layer_cache()


def test_the_finest_setting_solves_every_low_frequency(monkeypatch):
    """The converged reference (8 × 10) interpolates nothing: every element is solved."""
    mu_c = (tr.critical_cosine(1.4),)
    q = tr.quadrature(8, 10, mu_c)
    solved = []
    real = tr._slab_elements
    monkeypatch.setattr(tr, "_slab_elements", lambda kk, *args: solved.append(kk.size) or real(kk, *args))
    k = np.array([0.0, 0.1, 0.5, 1.0])
    tr.clear_layer_cache()
    tr.layer_slabs(k, np.full(4, 20.0), np.full(4, 18.0), np.full(4, 0.5), q, mu_c, 0.1)
    assert sum(solved) == 4
    tr.clear_layer_cache()


def test_low_frequency_interpolation_keeps_the_skin_profile():
    """fitzpatrick_iii at 21 wavelengths under the default rough face, the interpolation switched off (every
    frequency solved) against on: R(r) within 1e-4 from 0.05 mm out wherever R is above 1e-3 of R(0.05 mm)
    (measured 1e-5) and within 2e-3 down to 1e-5 of it (measured 9e-4); totals identical."""
    from multilayer_skin.addon.skin.presets import DEFAULT_ROUGHNESS
    from multilayer_skin.addon.skin.spectral_profile import ColourSettings

    stack = skin_stack(load_library().get("fitzpatrick_iii").skin, ColourSettings().wavelengths(),
                       roughness=DEFAULT_ROUGHNESS)
    r = np.concatenate([[0.0], np.geomspace(0.005, 20.0, 120)])
    out = {}
    for kappa in (tr.LOW_KAPPA, 0.0):
        tr._channel_cached.cache_clear(), tr.clear_layer_cache()
        old, tr.LOW_KAPPA = tr.LOW_KAPPA, kappa
        try:
            out[kappa] = compute_profile(stack, r, model="transport")
        finally:
            tr.LOW_KAPPA = old
    tr._channel_cached.cache_clear(), tr.clear_layer_cache()
    on, off = out[tr.LOW_KAPPA], out[0.0]
    ref = off.R[:, np.searchsorted(r, 0.05)][:, None]
    for level, bound in ((1e-3, 1e-4), (1e-5, 2e-3)):
        keep = (r[None, :] >= 0.05) & (off.R > level * ref)
        assert np.max(np.abs(on.R[keep] / off.R[keep] - 1)) < bound
    assert np.array_equal(on.R_total, off.R_total)


@pytest.mark.parametrize("n_mu", [4, 6, 8])
@pytest.mark.parametrize("roughness", [0.2, 0.4, 0.7])
def test_rough_face_reproduces_the_escape_moments(n_mu, roughness):
    """A rough face's discrete escape 1 − F_i lets out, on each interval of the polar rule, the exact flux of
    radiance linear in μ: Σ w_i μ_i^p (1 − F_i) = ∫ μ^p (1 − F(μ)) dμ for p = 1 (and p = 2 where no node is held at
    a bound), the integral by 400 Gauss nodes of the rough internal reflectance itself (to 1e-3; the pointwise
    values gave 0.0240 for the 0.0320 of [0, μ_c] at 4 nodes, roughness 0.4); every F_i in [0, 1]; a smooth face
    keeps Fresnel's value at each node."""
    mu_c = (tr.critical_cosine(1.4),)
    F, F0 = tr._rough_face_reflectance(n_mu, mu_c, 1.4, roughness)
    assert np.all((F >= 0.0) & (F <= 1.0))
    assert F0 == pytest.approx(float(rough_internal_reflectances(1.4, roughness, np.array([1.0]))[0]), rel=1e-12)
    x, w = np.polynomial.legendre.leggauss(400)
    at = 0
    for lo, hi, mu, wmu in tr.mu_intervals(n_mu, mu_c):
        e = 1.0 - F[at:at + mu.size]
        at += mu.size
        xs, ws = lo + 0.5 * (hi - lo) * (x + 1.0), 0.5 * (hi - lo) * w
        escape = 1.0 - rough_internal_reflectances(1.4, roughness, xs)
        held = (e <= 0.0) | (e >= 1.0)
        for p in (1, 2):
            if p == 2 and (held.any() or mu.size < 2):
                continue
            # to 1e-3: the rough reflectance is itself a 96-node integral over facets, its moments converge to ~1e-4
            assert np.sum(wmu * mu**p * e) == pytest.approx(np.sum(ws * xs**p * escape), rel=1e-3, abs=1e-9)
    q = tr.quadrature(n_mu, 6, mu_c)
    smooth = tr._face(n_mu, 6, mu_c, 1.4, 0.0)[3]
    assert np.allclose(smooth, (1.0 - tr.fresnel_unpolarised(q.mu, 1.4)) * q.mu * q.w, rtol=1e-12, atol=0)


@pytest.mark.parametrize("name,lam", [("fitzpatrick_iii", (700.0, 740.0, 780.0)), ("fitzpatrick_i", (420.0, 460.0))])
def test_rough_face_profile_against_the_finest_setting(name, lam):
    """Issue #13's accuracy bar under the product's own surface (GGX roughness 0.4): the default setting's R(r)
    within 2 % of the finest setting's (8 × 10 directions, 24 frequencies per decade) from 2ℓ of the dermis out to
    where R falls to 10⁻⁴ of R(0.05 mm), totals within 0.5 %. With each node's rough reflectance taken as it is
    (before the escape moments were matched) these were 3.3 % off in the red of fitzpatrick_iii and in the blue of
    fitzpatrick_i; measured now 0.8 % and 1.0 %."""
    from multilayer_skin.addon.skin.presets import DEFAULT_ROUGHNESS

    stack = skin_stack(load_library().get(name).skin, lam, roughness=DEFAULT_ROUGHNESS)
    r = np.concatenate([[0.0], np.geomspace(0.01, 20.0, 150)])
    default = compute_profile(stack, r, model="transport")
    finest = compute_profile(stack, r, model="transport", tolerance=1e-10)
    ell = np.array([float(x) for x in stack.layers[-1].mean_free_path])
    near = finest.R[:, np.searchsorted(r, 0.05)][:, None]
    keep = (r[None, :] >= 2 * ell[:, None]) & (finest.R > 1e-4 * near)
    assert keep.sum() > 20 * len(lam)  # the comparison covers the tail
    assert np.max(np.abs(default.R[keep] / finest.R[keep] - 1)) < 0.02
    assert np.allclose(default.R_total, finest.R_total, rtol=5e-3)
