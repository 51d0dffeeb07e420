"""Sum-of-Gaussians fit of a radial profile, for real-time engines (d'Eon & Luebke 2007 style).

R(r) ≈ Σ_i w_i G(v_i, r), G(v, r) = e^{−r²/2v} / (2πv) (each Gaussian integrates to 1 over the plane), with
variances v_i fixed on a geometric ladder spanning the profile and non-negative weights from NNLS on the
area-weighted profile (so energy, not peak values, drives the fit). The weights sum to the profile's total.

Reference: d'Eon & Luebke (2007), "Advanced Techniques for Realistic Real-Time Skin Rendering", GPU Gems 3
ch. 14 (six Gaussians; physics.md §5.1).
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import nnls


def gaussian(v: float, r: np.ndarray) -> np.ndarray:
    return np.exp(-(r**2) / (2 * v)) / (2 * np.pi * v)


def fit_gaussians(r_mm: np.ndarray, R: np.ndarray, n: int = 6, variances=None) -> dict:
    """Fit one channel; returns ``{"variance_mm2": [...], "weight": [...], "rms_rel_error": …}``."""
    r = np.asarray(r_mm, float)
    R = np.asarray(R, float)
    if variances is None:
        cdf = np.concatenate([[0], np.cumsum(0.5 * (R[1:] * r[1:] + R[:-1] * r[:-1]) * np.diff(r))])
        cdf /= max(cdf[-1], 1e-300)
        r_lo = np.interp(0.05, cdf, r)
        r_hi = np.interp(0.97, cdf, r)
        variances = np.geomspace(max(r_lo, 1e-4) ** 2 / 4, max(r_hi, 2 * r_lo) ** 2 / 2, n)
    v = np.asarray(variances, float)
    area = np.sqrt(np.gradient(r) * 2 * np.pi * np.maximum(r, 1e-12))
    A = np.stack([gaussian(vi, r) * area for vi in v], axis=1)
    w, _ = nnls(A, R * area)
    fit = np.stack([gaussian(vi, r) for vi in v], axis=1) @ w
    keep = R > 1e-4 * R.max()
    rms = float(np.sqrt(np.mean(((fit[keep] - R[keep]) / R[keep]) ** 2))) if keep.any() else 0.0
    return {"variance_mm2": v.tolist(), "weight": w.tolist(), "rms_rel_error": rms}
