"""Local cubic interpolation on uniform runs, and its batched evaluation over several tables."""

import math

import numpy as np
from multilayer_skin.addon.physics import beam_diffusion as bd
from multilayer_skin.addon.physics.lagrange import UniformRuns, evaluate_runs


def _cubic(x):
    return 0.3 * x**3 - 1.2 * x**2 + 0.5 * x - 2.0


def _runs(x0, steps, counts, f):
    """Consecutive runs starting at x0, each of the given spacing and node count, sampled from f."""
    runs, a = [], x0
    for h, m in zip(steps, counts):
        runs.append((a, h, f(a + h * np.arange(m))))
        a += h * (m - 1)
    return UniformRuns(runs)


def test_runs_reproduce_a_cubic_exactly():
    """Four-node Lagrange stencils are exact for cubics, one-sided ones at the runs' ends included (closed form)."""
    t = _runs(-1.0, [0.1, 0.37, 0.05], [7, 5, 9], _cubic)
    x = np.linspace(t.start, t.end, 501)
    assert np.allclose(t(x), _cubic(x), rtol=0, atol=1e-12)


def test_batched_evaluation_equals_each_table():
    """evaluate_runs against each table's own call (the second method), tables of different runs and ranges; x
    outside a table's range is clipped to its ends."""
    tables = [_runs(-1.0, [0.1, 0.37], [7, 5], np.sin), _runs(0.5, [0.02, 0.2, 0.1], [4, 6, 8], np.exp),
              _runs(-3.0, [1.0], [12], np.cos)]
    x = np.linspace(-4.0, 5.0, 333)
    got = evaluate_runs(tables, x)
    for row, t in zip(got, tables):
        assert np.array_equal(row, t(np.clip(x, t.start, t.end)))


def test_single_scattering_of_several_layers_equals_one_at_a_time():
    """single_scattering_fast_layers of several layers against each layer alone (the joined tables' offsets must
    keep every channel on its own runs): rough and smooth faces, a film whose once-scattered light a smooth face
    traps beyond its critical distance (no table: evaluated exactly) and a non-scattering layer, at r = 0, inside
    the tables' first node, across them and beyond 60 mean free paths. Against the exact integral:
    tests/test_beam_diffusion.py."""
    layers = [(0.5, 40.0, 0.8, 1.4, 0.1, 0.5 + 40.0 * (1 - 0.8**8), 0.4), (0.05, 20.0, 0.0, 1.4, math.inf, None, 0.0),
              (0.1, 0.9, 0.0, 1.4, 2.0, None, 0.0), (1.0, 0.0, 0.0, 1.4, 0.3, None, 0.4),
              (0.01, 100.0, 0.95, 1.33, 0.001, None, 0.8)]
    r = np.concatenate([[0.0], np.geomspace(1e-9, 50.0, 400)])
    together = bd.single_scattering_fast_layers(layers, r)
    for row, layer in zip(together, layers):
        alone = bd.single_scattering_fast_layers([layer], r)[0]
        assert np.array_equal(row, alone)
        assert np.all(row >= 0.0) and row[0] == 0.0
    assert np.all(together[3] == 0.0)  # no scattering, no once-scattered light


def test_a_stencil_serves_every_table_on_the_same_runs():
    """``stencil`` (the nodes and weights of each point's cubic) applied to the values of several tables on the same
    runs gives each table's own evaluation, points outside the runs clipped like it (second method:
    ``evaluate_runs``); on a cubic the weights reproduce it exactly (closed form)."""
    from multilayer_skin.addon.physics.lagrange import stencil

    steps, counts = [0.1, 0.37, 0.05], [7, 5, 9]
    funcs = [_cubic, np.sin, lambda x: np.exp(0.5 * x)]
    tables = [_runs(-1.0, steps, counts, f) for f in funcs]
    x = np.concatenate([np.linspace(-1.5, 2.2, 400), [-1.0 + 0.6, -1.0 + 0.6 + 1.48]])  # run boundaries included
    nodes, weights = stencil(tables[0], x)
    want = evaluate_runs(tables, x)
    for t, w in zip(tables, want):
        assert np.allclose((weights * t.values[nodes]).sum(axis=-1), w, rtol=1e-13, atol=1e-13)
    inside = (x >= tables[0].start) & (x <= tables[0].end)
    assert np.allclose((weights * tables[0].values[nodes]).sum(axis=-1)[inside], _cubic(x[inside]), atol=1e-12)
