"""Radial reflectance/transmittance profiles of a layer stack: the public entry point.

``compute_profile(stack, model=…)`` looks the model up (:mod:`.models`), evaluates its
spectrum on one shared k-grid, takes totals at k = 0 exactly, inverts once
(:mod:`.hankel`) and adds what the model gives in r (exact single scattering of
surface-source models). The k-grid and the default radial extent follow from a
tolerance (see :func:`plan_grid`).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from ..errors import InputError
from .beam_stack import energy_guard, smoothing_width
from .hankel import LogGrid, cumulative_energy, inverse_hankel, resample, value_at_origin
from .layers import Stack
from .models import DEFAULT_TOLERANCE, get_model
from .multipole import thin_layer_weights
from .stacking import COMBINE_MODES, StackSpectra

#: Number of radii of the default radial grid (r = 0 plus a geometric series).
DEFAULT_RADII = 128


@dataclass
class Profile:
    """Result of :func:`compute_profile`. Profiles are per unit flux entering the top face.

    For the beam models (``pbd``, ``pbd-ad``) R and T diverge like 1/r at r = 0
    (sources reach the surface); the value listed at r = 0 is the one at the
    smoothing width ε = ℓ_min/20 (:func:`.beam_stack.smoothing_width`).
    """

    channels: list[str]
    r_mm: np.ndarray  # (Nr,) mm
    R: np.ndarray  # (C, Nr) 1/mm²
    T: np.ndarray  # (C, Nr) 1/mm², diffuse part
    R_total: np.ndarray  # (C,)
    T_total: np.ndarray  # (C,) diffuse + collimated
    T_collimated: np.ndarray  # (C,) unscattered part (a δ at r = 0, not in T(r))
    model: str
    combine: str
    tolerance: float
    timing_ms: float
    grid: dict = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)

    def to_json(self) -> dict:
        return {
            "channels": list(self.channels),
            "r_mm": self.r_mm.tolist(),
            "R": self.R.tolist(),
            "T": self.T.tolist(),
            "R_total": self.R_total.tolist(),
            "T_total": self.T_total.tolist(),
            "T_collimated": self.T_collimated.tolist(),
            "model": self.model,
            "combine": self.combine,
            "tolerance": self.tolerance,
            "timing_ms": self.timing_ms,
            "grid": self.grid,
            "warnings": list(self.warnings),
        }


def total_reflectance(stack: Stack, model: str = "multipole", combine: str = "aware") -> np.ndarray:
    """Total diffuse reflectance per channel without any inverse transform (k = 0, or adding-doubling)."""
    return get_model(model).totals(stack, combine)[0]


def _length_scales(stack: Stack) -> tuple[float, float]:
    """(smallest source distance to a face, largest diffusion length) over layers and channels, mm."""
    z_min, l_max = math.inf, 0.0
    for layer in stack.layers:
        ell = layer.mean_free_path
        z_min = min(z_min, float(ell.min()))
        if not layer.is_semi_infinite:
            d_eff, _ = thin_layer_weights(layer.thickness_mm, ell)
            z_min = min(z_min, float((d_eff - ell).min()))
        s_tr = layer.sigma_tr
        # diffusion length 1/σtr; for σa = 0 the profile decays as a power law
        inv = np.where(s_tr > 0, 1.0 / np.maximum(s_tr, 1e-300), np.inf)
        l_max = max(l_max, float(np.min([inv.max(), 1e4 * ell.max()])))
        if not layer.is_semi_infinite:
            l_max = max(l_max, layer.thickness_mm)
    return z_min, l_max


def plan_grid(stack: Stack, tolerance: float, smoothing_mm: float | None = None) -> LogGrid:
    """Log k-grid for a tolerance.

    k_max: where the slowest exponential e^{−z k} (z the smallest source
    distance to a face) has fallen to tolerance·e^{−21};
    k_min: 1e-4·tolerance below the inverse of the longest diffusion length —
    FFTLog's wrap-around error is proportional to k_min·F(0), so the grid
    reaches far below the profile's scale (each decade costs ~58 points);
    spacing: 0.04 in ln k at tolerance 1e-4, ∝ tolerance^¼.
    Measured against the exact dipole (tests/test_profile.py): ≤ 5e-4
    relative wherever R(r) > 1e-6 R(0).
    """
    z_min, l_max = _length_scales(stack)
    k_max = (math.log(1.0 / tolerance) + 21.0) / z_min
    if smoothing_mm is not None:  # spectra × e^{−(εk)²/2}: the Gaussian decides where k ends
        k_max = math.sqrt(2.0 * (math.log(1.0 / tolerance) + 21.0)) / smoothing_mm
    k_min = 1e-4 * tolerance * min(1.0 / l_max, 1.0 / z_min)
    dln = float(np.clip(0.04 * (tolerance / 1e-4) ** 0.25, 0.01, 0.1))
    n = int(2 ** math.ceil(math.log2(math.log(k_max / k_min) / dln + 1)))
    return LogGrid.create(k_min, k_max, n)


def default_radii(energy: np.ndarray, grid: LogGrid, total: np.ndarray, tolerance: float, z_min: float) -> np.ndarray:
    """r = 0 plus a geometric series from z_min/20 to where the energy left outside is below tolerance."""
    with np.errstate(over="ignore", invalid="ignore"):  # the grid's far end holds FFTLog wrap-around
        left = (total[:, None] - energy) / np.maximum(total[:, None], 1e-300)
    r_end = z_min
    for c in range(energy.shape[0]):
        idx = np.nonzero(left[c] > tolerance)[0]
        if idx.size:
            r_end = max(r_end, float(grid.r[min(idx[-1] + 1, grid.r.size - 1)]))
    r_start = min(z_min / 20.0, r_end / 100.0)
    return np.concatenate([[0.0], np.geomspace(r_start, r_end, DEFAULT_RADII - 1)])


def _check_r(r_mm) -> np.ndarray:
    r = np.atleast_1d(np.asarray(r_mm, dtype=float))
    if r.ndim != 1 or not np.all(np.isfinite(r)) or np.any(r < 0):
        raise InputError(f"radii must be finite and >= 0 mm, got {r_mm!r}", where="--r-mm")
    return r


def compute_profile(
    stack: Stack,
    r_mm=None,
    *,
    model: str = "multipole",
    combine: str = "aware",
    tolerance: float = DEFAULT_TOLERANCE,
) -> Profile:
    """R(r), T(r) (1/mm²) and totals of a stack, per unit flux entering the top.

    Parameters
    ----------
    stack
        Layers top first.
    r_mm
        Radii (mm). Default: 128 radii from 0 to where the energy left outside
        falls below ``tolerance``.
    model
        ``"multipole"`` (any stack), ``"dipole"`` (one semi-infinite layer only), or
        ``"multipole-ad"``: multipole shapes rescaled to the exact adding-doubling totals
        (:mod:`.adding_doubling`; handles g and Fresnel boundaries exactly; one index for all layers);
        ``"pbd"``: photon beam diffusion solved through all layers at once plus single scattering
        (:mod:`.beam_stack`); ``"pbd-ad"``: ``pbd`` with the exact adding-doubling total, the
        difference placed in the near field; ``"transport"`` (default of the product): the radiative
        transfer equation solved per spatial frequency by discrete ordinates and doubling
        (:mod:`.transport`; one index for all layers), single scattering exact; its quadrature
        follows ``tolerance`` (:func:`.transport.settings_for`).
    combine
        ``"aware"`` (default) or ``"symmetric"`` (Donner & Jensen 2005 as printed); multipole models
        only (the beam models solve the layers together and need no adding equations).
    tolerance
        Target relative error of the totals; R(r) is within ~100× that where
        R(r) > 1e-6 R(0).
    """
    t0 = time.perf_counter()
    m = get_model(model)
    if combine not in COMBINE_MODES:
        raise InputError(f"unknown combine mode {combine!r}; choose from {', '.join(COMBINE_MODES)}", where="--combine")
    if not (isinstance(tolerance, (int, float)) and 1e-10 <= tolerance <= 0.1):
        raise InputError(f"tolerance must be in [1e-10, 0.1], got {tolerance!r}", where="--tolerance")
    m.check(stack)
    r_req = None if r_mm is None else _check_r(r_mm)
    beam = m.surface_sources
    eps = smoothing_width(stack) if beam else None
    grid = plan_grid(stack, tolerance, eps)
    if beam:
        both = m.spectra(stack, np.concatenate([[0.0], grid.k]), combine, tolerance)
        blur = np.exp(-0.5 * (eps * grid.k) ** 2)[None, :]
        totals = StackSpectra(*(x[:, :1] for x in (both.R_down, both.T_down, both.R_up, both.T_up)), both.T_collimated)
        spec = StackSpectra(*(x[:, 1:] * blur for x in (both.R_down, both.T_down, both.R_up, both.T_up)),
                            both.T_collimated)
    else:
        totals = m.spectra(stack, np.array([0.0]), combine, tolerance)
        spec = m.spectra(stack, grid.k, combine, tolerance)
    R_total = totals.R_down[:, 0]
    T_coll = totals.T_collimated
    T_total = totals.T_down[:, 0] + T_coll
    R_grid = inverse_hankel(spec.R_down, grid)
    T_grid = inverse_hankel(spec.T_down, grid)
    R0 = value_at_origin(spec.R_down, grid)
    T0 = value_at_origin(spec.T_down, grid)
    if beam:  # exact single scattering of the top layer, in r
        ss = m.single_scattering(stack, grid.r, tolerance)
        R_grid = R_grid + ss
        # sources reach the surface and R_ss ∝ 1/r: R(0) is reported as R(ε), the smoothing width
        R0 = np.array([np.interp(math.log(eps), np.log(grid.r), row) for row in R_grid])
        T0 = np.array([np.interp(math.log(eps), np.log(grid.r), row) for row in T_grid])
        ss_total = m.single_scattering_totals(stack, tolerance)
        R_total = R_total + ss_total
        f = energy_guard(R_total, T_total)
        R_grid, R0, R_total = R_grid * f[:, None], R0 * f, R_total * f
    exact = m.exact_totals(stack)
    if exact is not None:  # shapes kept, totals made exact (multipole-ad)
        R_ad, T_ad = exact
        s_r = np.divide(R_ad, R_total, out=np.zeros_like(R_ad), where=R_total > 0)
        t_diff = T_total - T_coll
        s_t = np.divide(np.maximum(T_ad - T_coll, 0.0), t_diff, out=np.zeros_like(T_ad), where=t_diff > 0)
        R_grid, R0, R_total = R_grid * s_r[:, None], R0 * s_r, R_ad
        T_grid, T0 = T_grid * s_t[:, None], T0 * s_t
        T_total = T_coll + t_diff * s_t
    if r_req is None:
        z_min, _ = _length_scales(stack)
        if beam:  # sources reach the surface: resolve the near field down to the smoothing width
            z_min = min(z_min, 20.0 * eps)
        energy = cumulative_energy(R_grid, grid, R0) + cumulative_energy(T_grid, grid, T0)
        if beam:  # add the single scattering inside the first grid radius (R_ss ∝ 1/r there)
            energy = energy + (ss_total * f - cumulative_energy(ss, grid, ss[:, 0])[:, -1] * f)[:, None]
        r_req = default_radii(energy, grid, R_total + T_total - T_coll, tolerance, z_min)
    R = m.direct_profile(stack, r_req)
    if R is not None:
        T = np.zeros_like(R)
    else:
        R = resample(R_grid, R0, grid, r_req)
        T = resample(T_grid, T0, grid, r_req)
    warnings = []
    for i, layer in enumerate(stack.layers):
        if not layer.is_semi_infinite and m.stacks_layers:
            thin = layer.thickness_mm * layer.sigma_t_reduced < 1.25
            if thin.any():
                labels = [stack.channels[c] for c in np.nonzero(thin)[0]]
                warnings.append(
                    f"layer {i + 1} ('{layer.name}') is thinner than 1.25 transport mean free paths in "
                    f"{len(labels)} channel(s) ({', '.join(labels[:5])}{'…' if len(labels) > 5 else ''}): "
                    "blended towards a transparent layer (see README, thin layers)"
                )
    return Profile(
        channels=list(stack.channels),
        r_mm=r_req,
        R=R,
        T=T,
        R_total=R_total,
        T_total=T_total,
        T_collimated=T_coll,
        model=model,
        combine=combine,
        tolerance=float(tolerance),
        timing_ms=(time.perf_counter() - t0) * 1e3,
        grid={"k_min": float(grid.k[0]), "k_max": float(grid.k[-1]), "n_k": int(grid.k.size)},
        warnings=warnings,
    )
