"""Fit EEVEE's Principled subsurface (one lobe: Base Color and Radius per channel) to a layered target profile.

EEVEE renders one subsurface closure per pixel as a screen-space blur, so its lobe is fitted in the domain it can be
measured in: the exitance across a straight shadow edge (:mod:`addon.physics.edge_response`). Per channel the
target edge is E_t(x) = ∫ R_t(|p − q|) dq over the lit half-plane; the lobe renders T(A_c) · S(x / r_c; ρ_c)
(:mod:`.eevee_model`). The Base Colors follow from the totals (T(A_c) = the target's, which fixes ρ_c = A_c / max A);
each Radius then minimises the largest |E − E_t| / T_t over points on both sides of the edge, from where the target
has 0.5 % of its light left in the shadow in to ``x_in``. The table resolves the edge to a pixel (0.025 Radius in
5.0's): nearer than 1.5 pixels (:attr:`EeveeResponse.resolved`) it holds the pixel's average, not the kernel, so a
second pass moves ``x_in`` out to that distance at the first pass's Radius. The error reported is that maximum
(0.05 = 5 % of the channel's light misplaced at worst) and the relative error of the total.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..physics.edge_response import edge_exitance
from .eevee_model import EeveeResponse

#: Share of the target's light left in the shadow at the outermost compared point.
TAIL = 0.005
#: Compared points per side of the edge.
N_POINTS = 14


@dataclass
class EeveeFit:
    albedo: np.ndarray  # (3,) Base Color
    radius_mm: np.ndarray  # (3,)
    total: np.ndarray  # (3,) what EEVEE renders lit, in the table's units
    max_edge_error: np.ndarray  # (3,)
    total_error: np.ndarray  # (3,)
    reachable: np.ndarray  # (3,) bool
    x_mm: np.ndarray  # (3, 2 N_POINTS) where the edges were compared
    target_edge: np.ndarray  # (3, 2 N_POINTS)
    fitted_edge: np.ndarray  # (3, 2 N_POINTS)


#: Distances into the shadow :func:`tail_distance` chooses from, and the stride of its first, coarse pass.
TAIL_PROBES, TAIL_STRIDE = 400, 16


def tail_distance(r_mm: np.ndarray, R: np.ndarray, R_total: np.ndarray) -> np.ndarray:
    """Per channel, the farthest of :data:`TAIL_PROBES` log-spaced distances (mm) into the shadow at which the
    target's edge still holds ``TAIL`` of its light. The shadow side's E(−d) falls monotonically with d (R ≥ 0),
    so every :data:`TAIL_STRIDE`-th probe brackets the answer and only that bracket's probes are evaluated: the
    same distance as scanning them all, for a tenth of the edge integrals."""
    probe = -np.geomspace(1e-4, max(float(r_mm[-1]), 1e-3), TAIL_PROBES)[::-1]  # shadow side, far to near
    coarse = np.arange(0, probe.size, TAIL_STRIDE)
    E = edge_exitance(r_mm, R, R_total, probe[coarse]) / R_total[:, None]
    out = []
    for c, row in enumerate(E):
        if not np.any(row >= TAIL):
            out.append(float(-probe[-1]))
            continue
        j = int(np.argmax(row >= TAIL))
        lo = int(coarse[j - 1]) + 1 if j > 0 else 0  # the probes between the last coarse miss and the first hit
        fine = np.arange(lo, int(coarse[j]) + 1)
        e = edge_exitance(r_mm, R[c:c + 1], R_total[c:c + 1], probe[fine])[0] / R_total[c]
        out.append(float(-probe[fine[int(np.argmax(e >= TAIL))]]))
    return np.array(out)


def comparison_points(far_mm: float, x_min_mm: float = 0.0) -> np.ndarray:
    """±N_POINTS log-spaced distances from the edge (mm): out to ``far_mm`` (:func:`tail_distance`), in to 1/300
    of that or ``x_min_mm`` (half a pixel of the shot, or what the table resolves), whichever is larger."""
    near = max(far_mm / 300.0, x_min_mm, 1e-5)
    d = np.geomspace(near, max(far_mm, 2 * near), N_POINTS)
    return np.concatenate([-d[::-1], d])


def fit_eevee(resp: EeveeResponse, r_mm: np.ndarray, R: np.ndarray, R_total: np.ndarray,
              x_min_mm: float = 0.0) -> EeveeFit:
    """One EEVEE lobe for the target profile R (3, Nr) on ``r_mm`` with totals ``R_total`` (3,), all in the
    table's units (per unit irradiance, the specular layer's share taken)."""
    picks = [resp.albedo_for_total(float(t)) for t in R_total]
    A = np.array([p[0] for p in picks])
    reachable = np.array([p[1] for p in picks])
    rho = A / max(float(A.max()), 1e-12)
    T = resp.total_at(A)
    radius = np.zeros(3)
    far = tail_distance(r_mm, R, R_total)
    x = np.array([comparison_points(f, x_min_mm) for f in far])
    for resolved in (False, True):
        if resolved:  # compare only where the table resolves the kernel at the first pass's Radius
            x = np.array([comparison_points(far[c], max(x_min_mm, resp.resolved * radius[c])) for c in range(3)])
        target = np.array([edge_exitance(r_mm, R[c:c + 1], R_total[c:c + 1], x[c])[0] for c in range(3)])
        for c in range(3):
            radius[c] = _best_radius(resp, T[c], rho[c], x[c], target[c], radius[c] if resolved else None)
    fitted = np.array([T[c] * resp.shape_at(rho[c], x[c] / radius[c]) for c in range(3)])
    worst = np.max(np.abs(fitted - target), axis=1) / R_total
    return EeveeFit(A, radius, T, worst, T / R_total - 1, reachable, x, target, fitted)


def _best_radius(resp: EeveeResponse, T: float, rho: float, x: np.ndarray, target: np.ndarray,
                 near: float | None = None) -> float:
    """The Radius (mm) whose edge T · S(x / r; ρ) is nearest ``target`` in the largest difference: a scan of
    10⁻³–10³ mm (or of near/2–2·near, a second pass's), then two finer scans around the best (32 and 64 steps per
    step before: 1/1024 of the first scan's step in ln r, ~6e-5 at 241 points)."""
    def worst(log_r: np.ndarray) -> np.ndarray:
        edges = T * resp.shape_at(rho, (x[None, :] / np.exp(log_r)[:, None]).ravel()).reshape(log_r.size, x.size)
        return np.max(np.abs(edges - target[None, :]), axis=1)

    grid = (np.linspace(np.log(1e-3), np.log(1e3), 241) if near is None
            else np.linspace(np.log(0.5 * near), np.log(2.0 * near), 29))
    best, step = float(grid[int(np.argmin(worst(grid)))]), float(grid[1] - grid[0])
    for n in (32, 64):
        fine = np.clip(np.linspace(best - step, best + step, n + 1), grid[0], grid[-1])
        best, step = float(fine[int(np.argmin(worst(fine)))]), 2.0 * step / n
    return float(np.exp(best))
