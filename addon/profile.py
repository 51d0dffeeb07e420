"""Radial reflectance/transmittance profiles of a layer stack: the public entry point.

``compute_profile(stack)`` evaluates every layer's closed-form spectrum on one
shared k-grid (:mod:`.multipole`), folds the layers (:mod:`.stacking`), takes
totals at k = 0 exactly, and inverts once (:mod:`.hankel`). The k-grid and the
default radial extent follow from a tolerance (see :func:`plan_grid`).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from .beam_stack import (BEAM_MODELS, beam_stack_spectra, beam_totals, energy_guard, single_scattering_profile,
                         single_scattering_totals, smoothing_width)
from .errors import InputError
from .hankel import LogGrid, cumulative_energy, inverse_hankel, resample, value_at_origin
from .layers import Stack
from .multipole import slab_profile_images, slab_spectra, thin_layer_weights
from .stacking import COMBINE_MODES, StackSpectra, combine_layers
from .transport import single_scattering_profile as transport_ss_profile
from .transport import single_scattering_totals as transport_ss_totals
from .transport import transport_spectra

MODELS = ("multipole", "dipole", "multipole-ad", "pbd", "pbd-ad", "transport")
#: The model the product (bake, render) uses by default: it measures best against the
#: Monte Carlo reference (README "Model error").
BEST_MODEL = "transport"
#: Models that need one refractive index for all layers (adding-doubling totals, the transport
#: quadrature), and what to use instead when a stack has several.
ONE_INDEX_FALLBACK = {"multipole-ad": "multipole", "pbd-ad": "pbd", "transport": "pbd"}
#: Models whose totals come from adding-doubling (iadpython: the same medium above and below).
ADDING_DOUBLING_MODELS = ("multipole-ad", "pbd-ad")
#: Models whose sources reach the surface: single scattering is added exactly in r and the spectra
#: are smoothed by a Gaussian of width ε (:func:`.beam_stack.smoothing_width`).
SURFACE_SOURCE_MODELS = BEAM_MODELS + ("transport",)

DEFAULT_TOLERANCE = 1e-4
#: Number of radii of the default radial grid (r = 0 plus a geometric series).
DEFAULT_RADII = 128


def usable_model(stack: Stack, model: str) -> tuple[str, str | None]:
    """(model, note): a model falls back when the layers' indices differ (or, for the adding-doubling
    models, when a finite stack has different media above and below)."""
    if model not in ONE_INDEX_FALLBACK:
        return model, None
    plain = ONE_INDEX_FALLBACK[model]
    if len({layer.eta for layer in stack.layers}) > 1:
        return plain, f"{model} needs one refractive index for all layers; used {plain}"
    if model in ADDING_DOUBLING_MODELS and not stack.layers[-1].is_semi_infinite \
            and stack.below_eta != stack.outside_eta:
        return plain, f"{model} needs the same medium above and below a finite stack; used {plain}"
    return model, None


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


def layer_spectra(stack: Stack, k: np.ndarray) -> list[StackSpectra]:
    """Per-layer spectra for light from above and from below, on a shared k-grid."""
    out = []
    for i, layer in enumerate(stack.layers):
        a_top, a_bot = stack.boundary_factors(i)
        args = (layer.sigma_a, layer.sigma_s_reduced, layer.thickness_mm)
        r_d, t_d, coll = slab_spectra(*args, a_top, a_bot, k)
        r_u, t_u, _ = slab_spectra(*args, a_bot, a_top, k)
        out.append(StackSpectra(r_d, t_d, r_u, t_u, coll))
    return out


def stack_spectra(stack: Stack, k: np.ndarray, combine: str = "aware") -> StackSpectra:
    """Spectra R̂(k), T̂(k) of the whole stack (top-lit and bottom-lit)."""
    return combine_layers(layer_spectra(stack, k), combine)


def total_reflectance(stack: Stack, model: str = "multipole", combine: str = "aware") -> np.ndarray:
    """Total diffuse reflectance per channel without any inverse transform (k = 0, or adding-doubling)."""
    if model not in MODELS:
        raise InputError(f"unknown model {model!r}; choose from {', '.join(MODELS)}", where="--model")
    if model == "transport":
        return transport_totals(stack)[0]
    if model in ADDING_DOUBLING_MODELS:
        from .adding_doubling import stack_totals

        return stack_totals(stack)[0]
    if model in BEAM_MODELS:
        return beam_totals(stack, model)[0]
    return stack_spectra(stack, np.array([0.0]), combine).R_down[:, 0]


def transport_totals(stack: Stack, tolerance: float = DEFAULT_TOLERANCE) -> tuple[np.ndarray, np.ndarray]:
    """(R_total incl. exact single scattering, T_total incl. collimated) of the transport model, R + T ≤ 1."""
    ms, tt, coll = transport_spectra(stack, np.array([0.0]), tolerance)
    R = ms[:, 0] + transport_ss_totals(stack, tolerance)
    T = tt[:, 0] + coll
    return R * energy_guard(R, T), T


def _surface_source_parts(stack: Stack, k0: np.ndarray, model: str, tolerance: float):
    """(spectra on k0 without single scattering, r ↦ R_ss(r), () ↦ ∫R_ss) of a beam or transport model."""
    if model == "transport":
        R, T, coll = transport_spectra(stack, k0, tolerance)
        return (StackSpectra(R, T, np.zeros_like(R), np.zeros_like(T), coll),
                lambda r: transport_ss_profile(stack, r, tolerance), lambda: transport_ss_totals(stack, tolerance))
    return (beam_stack_spectra(stack, k0, model), lambda r: single_scattering_profile(stack, r),
            lambda: single_scattering_totals(stack))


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
    if model not in MODELS:
        raise InputError(f"unknown model {model!r}; choose from {', '.join(MODELS)}", where="--model")
    if combine not in COMBINE_MODES:
        raise InputError(f"unknown combine mode {combine!r}; choose from {', '.join(COMBINE_MODES)}", where="--combine")
    if not (isinstance(tolerance, (int, float)) and 1e-10 <= tolerance <= 0.1):
        raise InputError(f"tolerance must be in [1e-10, 0.1], got {tolerance!r}", where="--tolerance")
    if model == "dipole" and (len(stack.layers) != 1 or not stack.layers[0].is_semi_infinite):
        raise InputError(
            "the dipole describes one semi-infinite layer only; this stack has "
            f"{len(stack.layers)} layer(s), last thickness {stack.layers[-1].thickness_mm} mm: use --model multipole",
            where="--model dipole",
        )
    r_req = None if r_mm is None else _check_r(r_mm)
    beam = model in SURFACE_SOURCE_MODELS
    eps = smoothing_width(stack) if beam else None
    grid = plan_grid(stack, tolerance, eps)
    if beam:
        both, ss_profile, ss_totals = _surface_source_parts(stack, np.concatenate([[0.0], grid.k]), model, tolerance)
        blur = np.exp(-0.5 * (eps * grid.k) ** 2)[None, :]
        totals = StackSpectra(*(x[:, :1] for x in (both.R_down, both.T_down, both.R_up, both.T_up)), both.T_collimated)
        spec = StackSpectra(*(x[:, 1:] * blur for x in (both.R_down, both.T_down, both.R_up, both.T_up)),
                            both.T_collimated)
    else:
        totals = stack_spectra(stack, np.array([0.0]), combine)
        spec = stack_spectra(stack, grid.k, combine)
    R_total = totals.R_down[:, 0]
    T_coll = totals.T_collimated
    T_total = totals.T_down[:, 0] + T_coll
    R_grid = inverse_hankel(spec.R_down, grid)
    T_grid = inverse_hankel(spec.T_down, grid)
    R0 = value_at_origin(spec.R_down, grid)
    T0 = value_at_origin(spec.T_down, grid)
    if beam:  # exact single scattering of the top layer, in r
        ss = ss_profile(grid.r)
        R_grid = R_grid + ss
        # beam sources reach the surface and R_ss ∝ 1/r: R(0) is reported as R(ε), the smoothing width
        R0 = np.array([np.interp(math.log(eps), np.log(grid.r), row) for row in R_grid])
        T0 = np.array([np.interp(math.log(eps), np.log(grid.r), row) for row in T_grid])
        ss_total = ss_totals()
        R_total = R_total + ss_total
        f = energy_guard(R_total, T_total)
        R_grid, R0, R_total = R_grid * f[:, None], R0 * f, R_total * f
    if model == "multipole-ad":
        from .adding_doubling import stack_totals

        R_ad, T_ad = stack_totals(stack)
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
    if model == "dipole":
        layer = stack.layers[0]
        a_top, _ = stack.boundary_factors(0)
        R = np.array(
            [
                slab_profile_images(layer.sigma_a[c], layer.sigma_s_reduced[c], math.inf, a_top, 1.0, r_req, 0)[0]
                for c in range(layer.channels)
            ]
        )
        T = np.zeros_like(R)
    else:
        R = resample(R_grid, R0, grid, r_req)
        T = resample(T_grid, T0, grid, r_req)
    warnings = []
    for i, layer in enumerate(stack.layers):
        if not layer.is_semi_infinite and not beam:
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
