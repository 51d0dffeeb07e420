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


class UniformRuns:
    """A piecewise cubic through runs of uniform nodes (x0, h, values ≥ 4 at x0 + i h; each run starting where the
    one before ends), every point from the cubic of its own run's four nearest nodes; evaluated in one vectorised
    call (the runs' arrays prepared once)."""

    def __init__(self, runs: list[tuple[float, float, np.ndarray]]):
        self.x0 = np.array([a for a, _, _ in runs])
        self.h = np.array([step for _, step, _ in runs])
        self.n = np.array([v.size for _, _, v in runs])
        self.offset = np.cumsum(np.concatenate([[0], self.n[:-1]]))
        self.values = np.concatenate([v for _, _, v in runs])
        self.ends = self.x0 + self.h * (self.n - 1)

    @property
    def start(self) -> float:
        return float(self.x0[0])

    @property
    def end(self) -> float:
        return float(self.ends[-1])

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """Values at each x in [start, end]."""
        x = np.asarray(x, dtype=float)
        j = np.minimum(np.searchsorted(self.ends, x), self.ends.size - 1)  # the run whose end is at or above x
        f = (x - self.x0[j]) / self.h[j]
        i = np.clip(np.floor(f).astype(np.intp), 1, self.n[j] - 3)
        return np.sum(cubic_weights(f - i) * self.values[(self.offset[j] + i)[..., None] + np.arange(-1, 3)], axis=-1)
