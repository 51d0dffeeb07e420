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
from scipy import optimize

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


def tail_distance(r_mm: np.ndarray, R: np.ndarray, R_total: np.ndarray) -> np.ndarray:
    """Per channel, the distance (mm) into the shadow where the target's edge still holds ``TAIL`` of its light."""
    probe = -np.geomspace(1e-4, max(float(r_mm[-1]), 1e-3), 400)[::-1]  # shadow side, far to near
    E = edge_exitance(r_mm, R, R_total, probe) / R_total[:, None]
    return np.array([float(-probe[np.argmax(row >= TAIL)]) if np.any(row >= TAIL) else float(-probe[-1])
                     for row in E])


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
    10⁻³–10³ mm (or of near/2–2·near, a second pass's), then a bounded refinement around its best."""
    def err(log_r):
        return float(np.max(np.abs(T * resp.shape_at(rho, x / np.exp(log_r)) - target)))

    grid = (np.linspace(np.log(1e-3), np.log(1e3), 241) if near is None
            else np.linspace(np.log(0.5 * near), np.log(2.0 * near), 29))
    scan = T * resp.shape_at(rho, (x[None, :] / np.exp(grid)[:, None]).ravel()).reshape(grid.size, x.size)
    i = int(np.argmin(np.max(np.abs(scan - target[None, :]), axis=1)))
    res = optimize.minimize_scalar(err, bounds=(grid[max(i - 1, 0)], grid[min(i + 1, grid.size - 1)]),
                                   method="bounded", options={"xatol": 1e-4})
    return float(np.exp(res.x))
