"""Exitance of a flat slab lit by a half-plane: the straight shadow edge as an exact anchor (issue #14).

A collimated beam of unit irradiance lights the half-plane x′ > 0 of a flat, laterally infinite slab. The light that
leaves at signed distance x from the edge (x > 0 lit) is, for a radially symmetric profile R(r) (1/mm²),

    E(x) = ∫ R(|p − q|) dq over the lit half-plane = ∫₀^∞ R(r) 2πr P(r cos φ < x) dr,

with P(r cos φ < x) = 1 − arccos(clip(x/r, −1, 1))/π the share of a circle of radius r that lies left of x. So
E(−∞) = 0, E(0) = R_total/2 and E(+∞) = R_total; E(x) − E(−x) = R_total − 2E(−x) by symmetry. Any energy the
profile does not resolve (inside its first radius, or a collimated δ) is a step at x = 0.
"""

from __future__ import annotations

import numpy as np


def edge_weights(r_mm: np.ndarray, x_mm: np.ndarray) -> np.ndarray:
    """The linear map (Nx, Nr) from profile samples on ``r_mm`` to the resolved part of E at ``x_mm``: trapezoid
    weights of ∫ f 2πr dr times the share of each circle left of x."""
    r = np.asarray(r_mm, dtype=float)
    x = np.asarray(x_mm, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):  # r = 0: all of the circle lies on x's side
        ratio = np.where(r[None, :] > 0, x[:, None] / r[None, :], 2.0 * np.sign(x)[:, None])
    share = 1.0 - np.arccos(np.clip(ratio, -1.0, 1.0)) / np.pi  # (Nx, Nr)
    w = np.zeros_like(r)
    if r.size > 1:
        d = np.diff(r)
        w[:-1] += 0.5 * d
        w[1:] += 0.5 * d
    return share * (2.0 * np.pi * r * w)[None, :]


def edge_exitance(r_mm: np.ndarray, R: np.ndarray, R_total: np.ndarray, x_mm: np.ndarray) -> np.ndarray:
    """E(x) (C, Nx) from a sampled radial profile R (C, Nr) on radii ``r_mm`` (mm, increasing, first ≥ 0) whose
    total is ``R_total`` (C,): trapezoid in r, the unresolved rest ``R_total − ∫R 2πr dr`` placed at r = 0.
    Per unit irradiance on the lit side, in the profile's normalisation (per entering or per incident flux)."""
    R = np.atleast_2d(np.asarray(R, dtype=float))
    total = np.atleast_1d(np.asarray(R_total, dtype=float))
    x = np.asarray(x_mm, dtype=float)
    M = edge_weights(r_mm, x)
    rest = total - R @ edge_weights(r_mm, np.array([np.inf]))[0]
    step = np.where(x > 0, 1.0, np.where(x < 0, 0.0, 0.5))
    return R @ M.T + rest[:, None] * step[None, :]


def edge_bins(x_mm: np.ndarray, lo_mm: float = 0.1, hi_mm: float = 10.0, per_side: int = 13,
              ratio: float = 1.5) -> list[np.ndarray]:
    """Index sets of samples ``x_mm`` in log-spaced bins on both sides of the edge: |x| ∈ [c/√ratio, c·√ratio] for
    centres c from ``lo_mm`` to ``hi_mm`` (a bin keeps at least its nearest sample). Averaging model and reference
    over the same samples loses resolution, not accuracy, and lets the noise of a rendered edge average out."""
    x = np.asarray(x_mm, dtype=float)
    out = []
    for sign in (-1.0, 1.0):
        for c in np.geomspace(lo_mm, hi_mm, per_side):
            idx = np.flatnonzero((sign * x >= c / np.sqrt(ratio)) & (sign * x <= c * np.sqrt(ratio)))
            out.append(idx if idx.size else np.array([int(np.argmin(np.abs(x - sign * c)))]))
    return out


def edge_difference(x_mm: np.ndarray, model: np.ndarray, reference: np.ndarray, reference_total: np.ndarray,
                    lo_mm: float = 0.1, hi_mm: float = 10.0, noise: np.ndarray | None = None):
    """Per channel, the max over the bins of :func:`edge_bins` of |mean E_model − mean E_reference|, as a fraction of
    the reference's lit level ``reference_total``. With ``noise`` (C, Nx; independent per sample) also returns the
    largest bin noise as a fraction, the floor below which a difference is not resolved."""
    bins = edge_bins(x_mm, lo_mm, hi_mm)
    model, reference = np.asarray(model, dtype=float), np.asarray(reference, dtype=float)
    total = np.asarray(reference_total, dtype=float)
    diff = np.array([np.abs(model[:, b].mean(axis=1) - reference[:, b].mean(axis=1)) for b in bins])
    worst = diff.max(axis=0) / total
    if noise is None:
        return worst
    floor = np.array([np.sqrt((np.asarray(noise)[:, b] ** 2).sum(axis=1)) / b.size for b in bins]).max(axis=0)
    return worst, floor / total
