"""Local cubic Lagrange interpolation on uniform nodes: the tables' interpolant (no set-up cost, exact for cubics).

Four nodes around each point, −1, 0, 1, 2 in units of the spacing from the node below it; at a run's ends the
stencil stays inside the run (one-sided), so a kink between two runs is never smoothed over.
"""

from __future__ import annotations

import math

import numpy as np


def cubic_weights(t: np.ndarray) -> np.ndarray:
    """Weights (..., 4) of nodes −1, 0, 1, 2 at the fractional position t (t ∈ [0, 1) between nodes 0 and 1;
    outside it, the same cubic extrapolated, for one-sided stencils)."""
    return np.stack([-t * (t - 1) * (t - 2) / 6, (t + 1) * (t - 1) * (t - 2) / 2,
                     -(t + 1) * t * (t - 2) / 2, (t + 1) * t * (t - 1) / 6], axis=-1)


def uniform_runs(ends: list[float], per_decade: list[float]) -> tuple[tuple[float, float, int], ...]:
    """Runs (x₀, h, nodes) uniform in x (a natural log) between consecutive ``ends``, the i-th with
    ⌈span · per_decade[i] / ln 10⌉ intervals, at least 3 (a cubic needs 4 nodes)."""
    runs = []
    for a, b, density in zip(ends[:-1], ends[1:], per_decade):
        n = max(3, int(math.ceil((b - a) / math.log(10.0) * density)))
        runs.append((a, (b - a) / n, n + 1))
    return tuple(runs)


def run_nodes(runs) -> np.ndarray:
    """Every node of ``runs`` in order (a run's last node and the next one's first both appear)."""
    return np.concatenate([a + h * np.arange(m) for a, h, m in runs])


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

    @classmethod
    def on(cls, runs, values: np.ndarray) -> "UniformRuns":
        """The table of ``values`` at :func:`run_nodes` of ``runs``."""
        starts = np.cumsum([0] + [m for _, _, m in runs])
        return cls([(a, h, values[i:i + m]) for (a, h, m), i in zip(runs, starts)])

    @property
    def start(self) -> float:
        return float(self.x0[0])

    @property
    def end(self) -> float:
        return float(self.ends[-1])

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """Values at each x in [start, end] (:func:`evaluate_runs` of this table alone)."""
        return evaluate_runs([self], x)[0]


def stencil(table: UniformRuns, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(nodes (..., 4), weights (..., 4)): the positions in ``table.values`` of the four nodes whose cubic gives the
    table at each x (clipped to [start, end]; :func:`evaluate_runs`' stencil), and their weights, so that
    table(x) = Σ weights · table.values[nodes] — the same for every table on the same runs."""
    xs = np.clip(np.asarray(x, dtype=float), table.start, table.end)
    j = np.minimum(np.searchsorted(table.ends, xs), table.ends.size - 1)
    f = (xs - table.x0[j]) / table.h[j]
    i = np.clip(np.floor(f).astype(np.intp), 1, table.n[j] - 3)
    return (table.offset[j] + i)[..., None] + np.arange(-1, 3), cubic_weights(f - i)


def evaluate_runs(tables: list[UniformRuns], x: np.ndarray) -> np.ndarray:
    """[t(x) for t in tables] (T, *x.shape), x clipped to each table's [start, end]: each point from the cubic of its
    own run's four nearest nodes (the run whose end is at or above it), the tables' runs joined so that the
    arithmetic runs once for all of them (a profile's channels: one pass instead of one per channel, whose ~15
    small array operations each had cost more than their arithmetic)."""
    x = np.asarray(x, dtype=float)
    first_run = np.cumsum([0] + [t.ends.size for t in tables[:-1]])
    first_value = np.cumsum([0] + [t.values.size for t in tables[:-1]])
    x0, h, n = (np.concatenate([getattr(t, name) for t in tables]) for name in ("x0", "h", "n"))
    offset = np.concatenate([t.offset + v for t, v in zip(tables, first_value)])
    values = np.concatenate([t.values for t in tables])
    xs = np.stack([np.clip(x, t.start, t.end) for t in tables])
    j = np.stack([np.minimum(np.searchsorted(t.ends, row), t.ends.size - 1) + b
                  for t, row, b in zip(tables, xs, first_run)])
    f = (xs - x0[j]) / h[j]
    i = np.clip(np.floor(f).astype(np.intp), 1, n[j] - 3)
    return np.sum(cubic_weights(f - i) * values[(offset[j] + i)[..., None] + np.arange(-1, 3)], axis=-1)
