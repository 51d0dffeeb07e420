"""The half-plane (shadow-edge) exitance of a radial profile against closed forms (issue #14)."""

import numpy as np
import pytest
from scipy import special, stats
from multilayer_skin.addon.physics.edge_response import edge_bins, edge_difference, edge_exitance

R_GRID = np.concatenate([[0.0], np.geomspace(1e-4, 60.0, 900)])


def test_gaussian_profile_gives_the_normal_cdf():
    """R = e^{−r²/2s²}/(2πs²) (unit total): its line spread is the 1-D normal, so E(x) = Φ(x/s)."""
    s = 0.7
    R = np.exp(-R_GRID**2 / (2 * s * s)) / (2 * np.pi * s * s)
    x = np.linspace(-3, 3, 25)
    assert edge_exitance(R_GRID, R[None], np.array([1.0]), x)[0] == pytest.approx(stats.norm.cdf(x / s), abs=2e-4)


def test_exponential_profile_against_the_integral_of_k0():
    """R = e^{−r/d}/(2πdr) (unit total): the line spread is K₀(|x|/d)/(πd), so E(x) = ½ + ∫₀^{x/d} K₀/π for x > 0
    (scipy.special.iti0k0)."""
    d = 0.3
    R = np.divide(np.exp(-R_GRID / d), 2 * np.pi * d * R_GRID, out=np.zeros_like(R_GRID), where=R_GRID > 0)
    x = np.array([0.01, 0.05, 0.1, 0.3, 1.0, 3.0])
    want = 0.5 + special.iti0k0(x / d)[1] / np.pi
    got = edge_exitance(R_GRID, R[None], np.array([1.0]), x)[0]
    assert got == pytest.approx(want, abs=2e-3)
    got_dark = edge_exitance(R_GRID, R[None], np.array([1.0]), -x)[0]
    assert got_dark == pytest.approx(1.0 - want, abs=2e-3)


def test_unresolved_energy_is_a_step_at_the_edge():
    """A profile that carries only part of its total (a collimated δ, light inside the first radius) puts the rest
    in a step: E(0) = total/2 exactly, E(±∞) = total and 0."""
    R = np.zeros((2, R_GRID.size))
    tot = np.array([0.4, 0.0])
    E = edge_exitance(R_GRID, R, tot, np.array([-1.0, 0.0, 1.0]))
    assert E[0] == pytest.approx([0.0, 0.2, 0.4]) and np.all(E[1] == 0)


def test_bins_average_noise_out_and_report_the_floor():
    x = np.linspace(-10.5, 10.5, 421)
    bins = edge_bins(x)
    assert len(bins) == 26 and all(b.size >= 1 for b in bins)
    assert all(np.all(np.abs(x[b]) >= 0.08) for b in bins)
    ref = np.tile(np.tanh(x), (3, 1))
    rng = np.random.default_rng(0)
    noise = np.full_like(ref, 0.01)
    model = ref + rng.normal(0, 0.01, ref.shape)
    worst, floor = edge_difference(x, model, ref, np.ones(3), noise=noise)
    assert np.all(worst < 4 * floor) and np.all(floor <= 0.01)
    shifted = np.tile(np.tanh(x - 0.2), (3, 1))
    assert np.all(edge_difference(x, shifted, ref, np.ones(3)) > 0.1)
