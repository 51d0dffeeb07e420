"""Inverse radial (Hankel) transform of analytic spectra, by FFTLog.

``f(r) = (1/2π) ∫₀^∞ F(k) J0(kr) k dk``. The spectrum is sampled on one
log-spaced k-grid shared by all channels and layers, transformed with
:func:`scipy.fft.ifht` (Hamilton's FFTLog, low-ringing offset from
:func:`scipy.fft.fhtoffset`), and resampled to the requested radii by a
cubic spline in ln r. scipy's convention ``a(r) = ∫ A(k) J_μ(kr) r dk`` is
used with ``A(k) = k F(k)``, so ``f = a / (2πr)`` (physics.md §3.5).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import fft
from scipy.integrate import trapezoid
from scipy.interpolate import CubicSpline


@dataclass(frozen=True)
class LogGrid:
    """A log-spaced k-grid and its reciprocal r-grid (FFTLog pair)."""

    k: np.ndarray
    r: np.ndarray
    dln: float
    offset: float

    @staticmethod
    def create(k_min: float, k_max: float, n: int) -> "LogGrid":
        n = int(n)
        dln = float(np.log(k_max / k_min) / (n - 1))
        offset = float(fft.fhtoffset(dln, 0.0, initial=0.0))
        jc = (n - 1) / 2.0
        kc = float(np.sqrt(k_min * k_max))
        steps = np.exp((np.arange(n) - jc) * dln)
        return LogGrid(kc * steps, np.exp(offset) / kc * steps, dln, offset)


def inverse_hankel(spectrum: np.ndarray, grid: LogGrid) -> np.ndarray:
    """f(r) on ``grid.r`` (C, N) for spectra F(k) on ``grid.k`` (C, N)."""
    a = fft.ifht(grid.k * spectrum, grid.dln, 0.0, offset=grid.offset)
    return a / (2.0 * np.pi * grid.r)


def value_at_origin(spectrum: np.ndarray, grid: LogGrid) -> np.ndarray:
    """f(0) = (1/2π)∫F(k) k dk = (1/2π)∫F k² d(ln k), trapezoid on the log grid (C,)."""
    return trapezoid(spectrum * grid.k**2, dx=grid.dln, axis=-1) / (2.0 * np.pi)


def resample(f_grid: np.ndarray, f0: np.ndarray, grid: LogGrid, r_out: np.ndarray, clamp: bool = True) -> np.ndarray:
    """Values at radii ``r_out`` (mm) from f on the log grid and f(0).

    Cubic spline in ln r inside the grid; linear between r = 0 and the first
    grid radius; 0 beyond the last grid radius (the grid ends decades past
    where the profile carries energy). Ringing below zero is clamped to 0 unless ``clamp`` is False.
    """
    r_out = np.asarray(r_out, dtype=float)
    out = np.zeros((f_grid.shape[0], r_out.size))
    if not f_grid.any() and not np.any(f0):  # nothing there (a half-space's T): no spline through zeros
        return out
    inside = (r_out >= grid.r[0]) & (r_out <= grid.r[-1])
    if inside.any():
        spline = CubicSpline(np.log(grid.r), f_grid, axis=-1)
        out[:, inside] = spline(np.log(r_out[inside]))
    near = r_out < grid.r[0]
    if near.any():
        t = (r_out[near] / grid.r[0])[None, :]
        out[:, near] = (1.0 - t) * f0[:, None] + t * f_grid[:, :1]
    return np.maximum(out, 0.0) if clamp else out


def cumulative_energy(f_grid: np.ndarray, grid: LogGrid, f0: np.ndarray) -> np.ndarray:
    """E(r) = ∫₀^r f 2πr′ dr′ on ``grid.r`` (C, N), trapezoid in ln r plus the inner disk (negative f counts)."""
    integrand = f_grid * 2.0 * np.pi * grid.r**2
    inner = (np.pi * grid.r[0] ** 2 * 0.5 * (f0 + f_grid[:, 0]))[:, None]
    steps = 0.5 * (integrand[:, 1:] + integrand[:, :-1]) * grid.dln
    return inner + np.concatenate([np.zeros((f_grid.shape[0], 1)), np.cumsum(steps, axis=-1)], axis=-1)
