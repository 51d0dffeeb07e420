"""Monte Carlo reference against published values, exact adding-doubling totals and itself."""

import json
import math
import subprocess
import sys

import numpy as np
import pytest
from multilayer_skin.addon.physics.layers import Layer, Stack
from multilayer_skin.addon.physics.montecarlo import bin_edges, simulate_stack


def slab(a, tau, g, d_mm, n, outside=1.0, below=1.0, mut=10.0):
    """Layer with single-scattering albedo a and optical thickness τ (σt = mut, d = τ/σt unless given)."""
    d = tau / mut if d_mm is None else d_mm
    mut = tau / d
    return Stack((Layer.create([(1 - a) * mut], sigma_s=[a * mut], g=[g], thickness_mm=d, eta=n),), outside, below)


def within(value, ref, se, k=4.0, floor=0.0):
    return abs(value - ref) <= k * se + floor


def test_van_de_hulst_slab():
    """n = 1, albedo 0.9, τ = 2, g = 0.75: R 0.09739, T 0.66096 (van de Hulst 1980; physics.md §7.1)."""
    ref = simulate_stack(slab(0.9, 2.0, 0.75, 0.2, 1.0), 200_000, [0.0, 0.1], seed=3)
    assert within(ref.R_total[0], 0.09739, ref.R_total_se[0])
    assert within(ref.T_total[0], 0.66096, ref.T_total_se[0])
    assert ref.R_specular == 0.0


def test_giovanelli_half_space():
    """n = 1.5, albedo 0.9, g = 0, semi-infinite: 0.2600 including the 0.04 specular (Giovanelli 1955)."""
    st = Stack((Layer.create([1.0], sigma_s=[9.0], g=[0.0], thickness_mm=math.inf, eta=1.5),), 1.0, 1.0)
    ref = simulate_stack(st, 200_000, [0.0, 0.1], seed=4)
    assert ref.R_specular == pytest.approx(0.04)
    total = ref.R_specular + (1 - ref.R_specular) * ref.R_total[0]
    assert within(total, 0.2600, ref.R_total_se[0], floor=2e-4)


# physics.md §7.2: exact adding-doubling totals, n = 1, g = 0, collimated incidence
AD = [(0.5, 0.5, 0.07295, 0.67422), (0.9, 1.0, 0.26739, 0.59161), (0.99, 5.0, 0.67989, 0.22050),
      (0.9, 0.1, 0.04210, 0.94674)]


@pytest.mark.parametrize("a,tau,R,T", AD)
def test_adding_doubling_totals(a, tau, R, T):
    ref = simulate_stack(slab(a, tau, 0.0, None, 1.0), 100_000, [0.0], seed=5)
    assert within(ref.R_total[0], R, ref.R_total_se[0], floor=3e-4)
    assert within(ref.T_total[0], T, ref.T_total_se[0], floor=3e-4)


def test_mismatched_slab_against_adding_doubling():
    """Slab n = 1.5 in air, g = 0.75, d = 0.2 mm (MCML case): total R incl. specular 0.12682, T 0.49315."""
    ref = simulate_stack(slab(0.9, 2.0, 0.75, 0.2, 1.5), 200_000, [0.0], seed=6)
    total_r = ref.R_specular + (1 - ref.R_specular) * ref.R_total[0]
    assert within(total_r, 0.12682, ref.R_total_se[0], floor=2e-4)
    assert within((1 - ref.R_specular) * ref.T_total[0], 0.49315, ref.T_total_se[0], floor=3e-4)


@pytest.mark.parametrize("epi,exact", [((0.45, 6.0), 0.3783), ((3.0, 6.0), 0.1054)])
def test_two_layer_exact_totals(epi, exact):
    """physics.md §3.2: epidermis 0.25 mm over a 20 mm dermis, n = 1.4, isotropic (AD ≈ MC to 0.1 %)."""
    st = Stack((Layer.create([epi[0]], sigma_s=[epi[1]], g=[0.0], thickness_mm=0.25, eta=1.4),
                Layer.create([0.05], sigma_s=[3.0], g=[0.0], thickness_mm=20.0, eta=1.4)), 1.0, 1.4)
    ref = simulate_stack(st, 60_000, [0.0], seed=7)
    assert within(ref.R_total[0], exact, ref.R_total_se[0], floor=5e-4)


def test_radial_profile_against_published_mc():
    """physics.md §3.2 case 2 radial values of an independent MC: r = 0.41, 1.61 mm."""
    st = Stack((Layer.create([0.45], [6.0], 0.25, 1.4), Layer.create([0.05], [3.0], 20.0, 1.4)), 1.0, 1.4)
    ref = simulate_stack(st, 150_000, [0.41, 1.61], seed=8)
    assert ref.R[0] == pytest.approx([0.0967, 3.55e-3], rel=0.05)
    assert any("g = 0" in n for n in ref.notes)


def test_energy_balance_and_reproducibility():
    st = slab(0.95, 3.0, 0.8, 0.5, 1.4, outside=1.0, below=1.33)
    a = simulate_stack(st, 40_000, [0.0, 0.2, 1.0], seed=11)
    b = simulate_stack(st, 40_000, [0.0, 0.2, 1.0], seed=11)
    c = simulate_stack(st, 40_000, [0.0, 0.2, 1.0], seed=12)
    assert np.array_equal(a.R, b.R) and a.R_total[0] == b.R_total[0]
    assert not np.array_equal(a.R, c.R)
    assert 0 < a.R_total[0] + a.T_total[0] < 1
    assert np.all(a.R >= 0) and np.all(a.R_se >= 0)


def test_bins_are_narrow_annuli():
    inner, outer = bin_edges([0.0, 0.1, 1.0, 1.02])
    assert inner[0] == 0.0 and outer[0] == pytest.approx(0.005)
    assert outer[1] - inner[1] == pytest.approx(0.01)
    assert outer[2] <= inner[3]


def test_cli_reference_contract(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text('[[layers]]\nname="slab"\nthickness_mm=1.0\neta=1.4\nsigma_a=[0.1]\nsigma_s_reduced=[2.0]\n')
    res = subprocess.run([sys.executable, "-m", "multilayer_skin", "reference", "--stack", str(f), "--photons", "20000",
                          "--r-mm", "0,0.5,1", "--json"], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    for key in ("channels", "r_mm", "R", "T", "R_total", "T_total", "model", "combine", "timing_ms", "R_se", "T_se",
                "R_specular", "photons"):
        assert key in out
    assert out["photons"] == 20000 and len(out["R_se"][0]) == 3
    assert any("g = 0" in n for n in out["notes"])
    bad = subprocess.run([sys.executable, "-m", "multilayer_skin", "reference", "--stack", str(f), "--photons", "-5"],
                         capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and "Traceback" not in bad.stderr


def test_photons_per_channel():
    """One photon count per channel: each channel's walks are its own (the same seed and count give the same
    result whatever the other channels get), and a count list of the wrong length or below the batch count is
    refused."""
    from multilayer_skin.addon.errors import InputError

    two = Stack((Layer.create([0.1, 0.5], [2.0, 2.0], math.inf, 1.4),), 1.0, 1.4)
    r = [0.5, 1.0]
    both = simulate_stack(two, [3200, 6400], r, seed=4)
    assert both.photons == [3200, 6400]
    again = simulate_stack(two, [3200, 1600], r, seed=4)
    assert again.R_total[0] == both.R_total[0] and again.R_total[1] != both.R_total[1]
    for bad in ([3200], [3200, 8], [3200, True]):
        with pytest.raises(InputError, match="photons"):
            simulate_stack(two, bad, r)


def _plane_albedo(omega: float, mu0: float, n: int = 200) -> float:
    """Chandrasekhar's plane albedo of an isotropically scattering half-space without a boundary, lit at cos θ =
    μ0: A(μ0) = 1 − H(μ0) √(1 − ω), with 1/H(μ) = √(1 − ω) + (ω/2) ∫₀¹ μ′ H(μ′) / (μ + μ′) dμ′ (iterated)."""
    x, w = np.polynomial.legendre.leggauss(n)
    mu, w = 0.5 * (x + 1.0), 0.5 * w
    s = math.sqrt(1.0 - omega)
    h = np.ones(n)
    for _ in range(5000):
        new = 1.0 / (s + 0.5 * omega * (w * mu * h / (mu[:, None] + mu[None, :])).sum(axis=1))
        if np.max(np.abs(new - h)) < 1e-13:
            break
        h = new
    return 1.0 - s / (s + 0.5 * omega * float((w * mu * h / (mu0 + mu)).sum()))


@pytest.mark.parametrize("theta", [0.0, 60.0, 80.0])
def test_oblique_beam_against_chandrasekhar(theta):
    """An oblique beam (``incidence_deg``) on an index-matched isotropic half-space, albedo 0.9: the total
    reflectance is Chandrasekhar's plane albedo at that incidence (0.415 at normal incidence, 0.508 at 60°, 0.601
    at 80°: grazing light scatters out sooner), within 3 standard errors + 2e-3."""
    half = Stack((Layer.create([0.1], sigma_s=[0.9], g=[0.0], thickness_mm=math.inf, eta=1.0),), 1.0, 1.0)
    ref = simulate_stack(half, 160_000, [1.0], seed=8, incidence_deg=theta)
    want = _plane_albedo(0.9, math.cos(math.radians(theta)))
    assert ref.R_total[0] == pytest.approx(want, abs=3 * ref.R_total_se[0] + 2e-3)
    assert ref.R_specular == pytest.approx(0.0, abs=1e-12)  # index-matched: no surface


def test_oblique_beam_through_a_rough_face():
    """Through a rough face (GGX 0.4, η 1.4) the beam's specular share is the rough surface's albedo at that angle,
    and grazing light that enters is reflected back out more than normal light (a dense, weakly absorbing half-space);
    an angle outside [0, 90) is refused."""
    from multilayer_skin.addon.errors import InputError
    from multilayer_skin.addon.physics.fresnel import rough_dielectric_reflectance

    half = Stack((Layer.create([0.05], sigma_s=[2.0], g=[0.0], thickness_mm=math.inf, eta=1.4),), 1.0, 1.4,
                 roughness=0.4)
    normal = simulate_stack(half, 40_000, [1.0], seed=2)
    grazing = simulate_stack(half, 40_000, [1.0], seed=2, incidence_deg=75.0)
    assert grazing.R_specular == pytest.approx(rough_dielectric_reflectance(1.4, 0.4, math.cos(math.radians(75))))
    assert grazing.R_total[0] > normal.R_total[0] + 3 * (grazing.R_total_se[0] + normal.R_total_se[0])
    for bad in (90.0, -1.0, True):
        with pytest.raises(InputError, match="incidence"):
            simulate_stack(half, 1600, [1.0], incidence_deg=bad)
