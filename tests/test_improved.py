"""The adding-doubling models (exact totals) against published exact values and the Monte Carlo."""

import math

import numpy as np
import pytest
from multilayer_skin.addon.errors import InputError
from multilayer_skin.addon.physics.adding_doubling import stack_totals
from multilayer_skin.addon.physics.layers import Layer, Stack
from multilayer_skin.addon.physics.montecarlo import simulate_stack
from multilayer_skin.addon.physics.profile import compute_profile
from multilayer_skin.addon.skin.parameters import skin_stack
from multilayer_skin.addon.skin.presets import load_library

EXACT_TWO_LAYER = [((0.1, 4.5, 0.25), (0.015, 2.4), 0.6133), ((0.45, 6.0, 0.25), (0.05, 3.0), 0.3783),
                   ((3.0, 6.0, 0.25), (0.05, 3.0), 0.1054), ((0.45, 6.0, 1.0), (0.05, 3.0), 0.3160)]


@pytest.mark.parametrize("epi,derm,exact", EXACT_TWO_LAYER)
def test_two_layer_exact_totals(epi, derm, exact):
    """physics.md §3.2 adding-doubling/MC values; diffusion is off by up to +24 % here."""
    st = Stack((Layer.create([epi[0]], [epi[1]], epi[2], 1.4), Layer.create([derm[0]], [derm[1]], math.inf, 1.4)), 1.0, 1.4)
    prof = compute_profile(st, [0.0, 0.5], model="multipole-ad")
    assert prof.R_total[0] == pytest.approx(exact, rel=2e-3)


def test_published_slab_values():
    """van de Hulst (n = 1, a = 0.9, τ = 2, g = 0.75): R 0.09739, T 0.66096."""
    st = Stack((Layer.create([1.0], sigma_s=[9.0], g=[0.75], thickness_mm=0.2, eta=1.0),), 1.0, 1.0)
    R, T = stack_totals(st)
    assert R[0] == pytest.approx(0.09739, abs=2e-5) and T[0] == pytest.approx(0.66096, abs=2e-5)


@pytest.mark.parametrize("name,lam", [("fitzpatrick_iii", 550.0), ("fitzpatrick_vi", 650.0), ("fitzpatrick_i", 450.0)])
def test_skin_totals_against_monte_carlo(name, lam):
    """Realistic anisotropy g = 0.8: multipole-ad within 3 % of the MC, where the multipole is not."""
    stack = skin_stack(load_library("/nonexistent").get(name).skin, [lam])
    mc = simulate_stack(stack, 60_000, [0.0], seed=21)
    ad = compute_profile(stack, [0.0], model="multipole-ad").R_total[0]
    assert abs(ad / mc.R_total[0] - 1) < 0.03 + 3 * mc.R_total_se[0] / mc.R_total[0]
    mp = compute_profile(stack, [0.0]).R_total[0]
    assert abs(mp / mc.R_total[0] - 1) > abs(ad / mc.R_total[0] - 1)


def test_profile_shape_and_energy():
    stack = skin_stack(load_library("/nonexistent").get("fitzpatrick_iii").skin, [450.0, 650.0])
    ad = compute_profile(stack, model="multipole-ad")
    mp = compute_profile(stack, ad.r_mm)
    scale = (ad.R_total / mp.R_total)[:, None]
    assert np.allclose(ad.R, mp.R * scale, rtol=1e-9, atol=1e-300)  # shape of the multipole, exact totals
    assert np.all(np.isfinite(ad.R)) and np.all(ad.R >= 0)


def test_mixed_indices_rejected():
    st = Stack((Layer.create([0.1], [4.5], 0.25, 1.4), Layer.create([0.05], [3.0], math.inf, 1.44)))
    with pytest.raises(InputError, match="one refractive index"):
        compute_profile(st, model="multipole-ad")


def test_accuracy_command_json():
    """`accuracy` rows and summary; radii where the MC is too noisy give null, never NaN."""
    import json
    import subprocess
    import sys

    res = subprocess.run([sys.executable, "-m", "multilayer_skin", "accuracy", "--photons", "3000", "--presets",
                          "fitzpatrick_vi", "--json"], capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-2000:]
    out = json.loads(res.stdout)
    assert len(out["rows"]) == 2 * 3 * 7  # g × wavelengths × (model, combine) pairs
    models = {s["model"] for s in out["summary"]}
    assert models == {"dipole", "multipole", "multipole-ad", "pbd", "pbd-ad", "transport"}
    best = min(out["summary"], key=lambda s: s["max_total_error"])
    assert best["model"] in ("multipole-ad", "pbd-ad", "transport")  # exact totals or exact transport


@pytest.mark.parametrize("albedo,exact", [(0.5, 0.1152), (0.9, 0.4149), (0.99, 0.7527)])
def test_index_matched_half_space(albedo, exact):
    """A half-space of index 1.4 under a medium of index 1.4 is index-matched: physics.md §1.5 n = 1.0 row."""
    st = Stack((Layer.create([1 - albedo], sigma_s=[albedo], g=[0.0], thickness_mm=math.inf, eta=1.4),), 1.4, 1.4)
    assert stack_totals(st)[0][0] == pytest.approx(exact, abs=6e-4)
    air = Stack((Layer.create([1 - albedo], sigma_s=[albedo], g=[0.0], thickness_mm=math.inf, eta=1.4),), 1.0, 1.0)
    n14 = {0.5: 0.0538, 0.9: 0.2579, 0.99: 0.6210}[albedo]  # physics.md §1.5, n = 1.4 row
    assert stack_totals(air)[0][0] == pytest.approx(n14, abs=6e-4)
