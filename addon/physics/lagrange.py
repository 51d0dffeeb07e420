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


def uniform_cubic(x0: float, h: float, values: np.ndarray, x: np.ndarray) -> np.ndarray:
    """The cubic through the four nearest of ``values`` (≥ 4, at x0 + i h) at each x in [x0, x0 + (n − 1) h]."""
    f = (np.asarray(x, dtype=float) - x0) / h
    i = np.clip(np.floor(f).astype(np.intp), 1, values.size - 3)
    w = cubic_weights(f - i)
    return np.sum(w * values[i[..., None] + np.arange(-1, 3)], axis=-1)
