"""Local cubic Lagrange interpolation on uniform nodes: the tables' interpolant (no set-up cost, exact for cubics).

Four nodes around each point, −1, 0, 1, 2 in units of the spacing from the node below it; at a run's ends the
stencil stays inside the run (one-sided), so a kink between two runs is never smoothed over.
"""

from __future__ import annotations

import numpy as np


def cubic_weights(t: np.ndarray) -> np.ndarray:
    """Weights (..., 4) of nodes −1, 0, 1, 2 at the fractional position t (t ∈ [0, 1) between nodes 0 and 1;
    outside it, the same cubic extrapolated, for one-sided stencils)."""
    return np.stack([-t * (t - 1) * (t - 2) / 6, (t + 1) * (t - 1) * (t - 2) / 2,
                     -(t + 1) * t * (t - 2) / 2, (t + 1) * t * (t - 1) / 6], axis=-1)


def uniform_cubic(runs: list[tuple[float, float, np.ndarray]], x: np.ndarray) -> np.ndarray:
    """Piecewise cubic through runs of uniform nodes (x0, h, values ≥ 4 at x0 + i h; each run starting where the
    one before ends) at each x in [first x0, last run's end], every point from the cubic of its own run's four
    nearest nodes."""
    x = np.asarray(x, dtype=float)
    x0 = np.array([a for a, _, _ in runs])
    h = np.array([step for _, step, _ in runs])
    n = np.array([v.size for _, _, v in runs])
    offset = np.cumsum(np.concatenate([[0], n[:-1]]))
    values = np.concatenate([v for _, _, v in runs])
    j = np.minimum(np.searchsorted(x0 + h * (n - 1), x), len(runs) - 1)  # the run whose end is at or above x
    f = (x - x0[j]) / h[j]
    i = np.clip(np.floor(f).astype(np.intp), 1, n[j] - 3)
    return np.sum(cubic_weights(f - i) * values[(offset[j] + i)[..., None] + np.arange(-1, 3)], axis=-1)
