"""Fit Cycles random-walk lobes to a target radial profile.

Per channel the target is the layered profile's radial CDF C_t(a) = ∫₀^a R 2πr dr
(per unit entering flux). A lobe (Base Color A, radius r) renders
C(a) = C_cal(a/r; A) (measured, :mod:`.cycles_model`). One lobe per channel
matches the total exactly (A from the inverted total curve) and chooses r to
minimise the largest CDF difference. N lobes mix through Mix Shader factors,
which are one number per lobe for all channels, so weights are shared across
channels while colour and radius are per channel; they are fitted jointly by
least squares with the total as a stiff constraint. The error reported is the
maximum |C − C_t| / R_t over radii (so 0.05 = 5 % of the channel's energy
misplaced at worst) and the relative error of the total.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import optimize

from .cycles_model import Response

#: Normalised target CDF range the fit looks at (ignores the first 1 % and the last 0.5 %).
CDF_RANGE = (0.01, 0.995)
N_POINTS = 28


@dataclass
class Lobe:
    weight: float
    albedo: np.ndarray  # (C,)
    radius_mm: np.ndarray  # (C,)


@dataclass
class FitResult:
    lobes: list[Lobe]
    cycles_total: np.ndarray  # (C,) expected rendered total of the mixture
    max_cdf_error: np.ndarray  # (C,)
    total_error: np.ndarray  # (C,)
    reachable: np.ndarray  # (C,) bool
    radii_mm: np.ndarray  # (C, N_POINTS) where the CDF was compared
    target_cdf: np.ndarray  # (C, N_POINTS)
    fitted_cdf: np.ndarray  # (C, N_POINTS)


def target_cdf(r_mm: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Cumulative ∫₀^r R 2πr′ dr′ (C, Nr) of profiles sampled on r_mm (first radius 0)."""
    integrand = R * 2 * np.pi * r_mm
    steps = 0.5 * (integrand[:, 1:] + integrand[:, :-1]) * np.diff(r_mm)
    return np.concatenate([np.zeros((R.shape[0], 1)), np.cumsum(steps, axis=1)], axis=1)


def profile_cdf(profile) -> np.ndarray:
    """CDF of a Profile on its own radii, with the (tolerance-small) tail beyond the grid folded in so
    that C(r_max) equals the exact total."""
    cdf = target_cdf(profile.r_mm, profile.R)
    return cdf * (profile.R_total / np.maximum(cdf[:, -1], 1e-300))[:, None]


def comparison_radii(r_mm: np.ndarray, cdf: np.ndarray, total: np.ndarray, r_min: float = 0.0) -> np.ndarray:
    """Per channel, N_POINTS log-spaced radii spanning CDF_RANGE of the normalised target, from ``r_min`` (mm) at
    least."""
    out = np.zeros((cdf.shape[0], N_POINTS))
    for c in range(cdf.shape[0]):
        u = cdf[c] / total[c]
        lo = max(float(np.interp(CDF_RANGE[0], u, r_mm)), r_min, 1e-5)
        hi = float(np.interp(CDF_RANGE[1], u, r_mm))
        out[c] = np.geomspace(lo, max(hi, 2 * lo), N_POINTS)
    return out


def _one_lobe(resp: Response, total: float, radii: np.ndarray, tc: np.ndarray):
    A, ok = resp.albedo_for_total(total)

    def errors(log_r: np.ndarray) -> np.ndarray:
        scan = resp.cdf_at(A, radii[None, :] / np.exp(log_r)[:, None])
        return np.max(np.abs(scan - tc[None, :]), axis=1) / total

    # the error is piecewise smooth in ln r: a scan of 241 radii over 10⁻³…10³ mm, then two finer scans around the
    # best (41 points over its two neighbours' span each: the last step is 1.4·10⁻⁴ in ln r, 0.014 % in radius)
    grid = np.linspace(np.log(1e-3), np.log(1e3), 241)
    for _ in range(3):
        vals = errors(grid)
        i = int(np.argmin(vals))
        best = float(grid[i])
        grid = np.linspace(grid[max(i - 1, 0)], grid[min(i + 1, grid.size - 1)], 41)
    return A, float(np.exp(best)), ok


def fit_lobes(resp: Response, totals: np.ndarray, radii: np.ndarray, tcdf: np.ndarray, n_lobes: int) -> FitResult:
    """Fit ``n_lobes`` lobes to per-channel target CDFs ``tcdf`` at ``radii`` (C, P) with totals (C,)."""
    C = totals.size
    singles = [_one_lobe(resp, float(totals[c]), radii[c], tcdf[c]) for c in range(C)]
    A1 = np.array([s[0] for s in singles])
    r1 = np.array([s[1] for s in singles])
    reachable = np.array([s[2] for s in singles])
    if n_lobes == 1:
        lobes = [Lobe(1.0, A1, r1)]
    else:
        lobes = _multi(resp, totals, radii, tcdf, n_lobes, A1, r1)
    fitted = mixture_cdf(resp, lobes, radii)
    tot = sum(lobe.weight * resp.total_at(lobe.albedo) for lobe in lobes)
    return FitResult(lobes, tot, np.max(np.abs(fitted - tcdf), axis=1) / totals, tot / totals - 1, reachable, radii,
                     tcdf, fitted)


def mixture_cdf(resp: Response, lobes: list[Lobe], radii: np.ndarray) -> np.ndarray:
    """Σ_lobes w · C(r / radius; A) per channel (C, P): one vectorised lookup for all lobes and channels."""
    A = np.concatenate([np.asarray(lobe.albedo, dtype=float) for lobe in lobes])
    a_over_r = np.concatenate([radii / np.asarray(lobe.radius_mm, dtype=float)[:, None] for lobe in lobes])
    w = np.repeat([float(lobe.weight) for lobe in lobes], radii.shape[0])[:, None]
    return (w * resp.cdf_many(A, a_over_r)).reshape(len(lobes), *radii.shape).sum(axis=0)


def _multi(resp, totals, radii, tcdf, n, A1, r1) -> list[Lobe]:
    C = totals.size
    a_lo, a_hi = float(resp.albedo[0]), float(resp.albedo[-1])
    spread = np.geomspace(0.25, 4.0, n)

    def unpack(x):
        z = np.concatenate([[0.0], x[: n - 1]])
        w = np.exp(z) / np.exp(z).sum()
        A = x[n - 1: n - 1 + n * C].reshape(n, C)
        r = np.exp(x[n - 1 + n * C:]).reshape(n, C)
        return w, A, r

    P = radii.shape[1]

    def evaluate(x):
        """Residuals (the CDF misfit per channel and radius, then the stiff totals) and their Jacobian."""
        w, A, r = unpack(x)
        a_over_r = (radii[None, :, :] / r[:, :, None]).reshape(n * C, P)
        val, d_a, d_x = (v.reshape(n, C, P) for v in resp.cdf_with_slopes(A.ravel(), a_over_r))
        m = np.einsum("j,jcp->cp", w, val)
        tj = resp.total_at(A.ravel()).reshape(n, C)
        tot = w @ tj
        res = np.concatenate([((m - tcdf) / totals[:, None]).ravel(), 10.0 * (tot / totals - 1)])
        jac = np.zeros((C * P + C, x.size))
        scale_m, scale_t = 1.0 / totals[:, None], 10.0 / totals
        for i in range(1, n):  # ∂w_j/∂z_i = w_j (δ_ij − w_i)
            jac[:C * P, i - 1] = (w[i] * (val[i] - m) * scale_m).ravel()
            jac[C * P:, i - 1] = w[i] * (tj[i] - tot) * scale_t
        slope_t = resp.total_slope(A.ravel()).reshape(n, C)
        rows = np.arange(C)[:, None] * P + np.arange(P)[None, :]
        for j in range(n):
            for c in range(C):
                col_a, col_r = n - 1 + j * C + c, n - 1 + n * C + j * C + c
                jac[rows[c], col_a] = w[j] * d_a[j, c] * scale_m[c, 0]
                jac[rows[c], col_r] = -w[j] * d_x[j, c] * scale_m[c, 0]  # ln(a/r) falls as ln r grows
                jac[C * P + c, col_a] = w[j] * slope_t[j, c] * scale_t[c]
        return res, jac

    cache: dict = {}

    def residuals(x):
        cache["x"], (cache["res"], cache["jac"]) = x.copy(), evaluate(x)
        return cache["res"]

    def jacobian(x):
        return cache["jac"] if "x" in cache and np.array_equal(cache["x"], x) else evaluate(x)[1]

    x0 = np.concatenate([np.zeros(n - 1), np.tile(A1, n), np.log(np.outer(spread, r1)).ravel()])
    lb = np.concatenate([np.full(n - 1, -6.0), np.full(n * C, a_lo), np.full(n * C, np.log(1e-4))])
    ub = np.concatenate([np.full(n - 1, 6.0), np.full(n * C, a_hi), np.full(n * C, np.log(1e4))])
    res = optimize.least_squares(residuals, np.clip(x0, lb + 1e-9, ub - 1e-9), jac=jacobian, bounds=(lb, ub),
                                 max_nfev=400, x_scale="jac", ftol=1e-5, xtol=1e-5, gtol=1e-5)
    w, A, r = unpack(res.x)
    order = np.argsort(-w)
    return [Lobe(float(w[j]), A[j], r[j]) for j in order]
