"""The ``pbd`` and ``pbd-ad`` models: layered beam diffusion, single scattering, exact totals.

``pbd``: the diffusion equation solved through all layers at once for a
photon beam (:func:`.beam_diffusion.layered_spectra_beam`), plus the exact
single scattering of the top layer (added in r-space).

``pbd-ad`` (the product default) makes the total exact with adding-doubling
(:mod:`.adding_doubling`, exact for g and the Fresnel boundaries). The energy
that diffusion gets wrong is low-order scattering close to the entry point
(its far field is right to a few per cent against the Monte Carlo), so the
difference ΔR goes into a near-field Gaussian ``ΔR e^{−r²/w²}/(πw²)``
(w = ℓ/2, ℓ = 1/σt′ of the top layer) instead of scaling the whole profile;
T of a finite stack is scaled.

Measured against the Monte Carlo over every skin preset (README "Model error").
"""

from __future__ import annotations

import warnings

import numpy as np

from . import beam_diffusion
from .beam_diffusion import layered_spectra_beam, single_scattering_fast_layers
from .layers import Stack
from .stacking import StackSpectra

BEAM_MODELS = ("pbd", "pbd-ad")
#: Width of the near-field Gaussian that carries pbd-ad's energy correction, in units of the top layer's ℓ.
#: Measured against the Monte Carlo (all skin presets): ℓ/2 keeps R(r ≥ ℓ) at the pbd value (median 14.5 %);
#: a width of ℓ raises that to 16 %; neither changes R(r ≥ 2ℓ_dermis).
NEAR_FIELD_ELL = 0.5
#: Width of the Gaussian that regularises the profile at r → 0, in units of the smallest ℓ.
SMOOTHING_ELL = 1.0 / 20.0


def smoothing_width(stack: Stack) -> float:
    """ε (mm): beam-diffusion spectra fall off only as 1/k, so R̂ is multiplied by e^{−(εk)²/2}.

    That is a Gaussian blur of width ε = ℓ_min/20, far below any pixel footprint
    and below the first radius the comparisons use (2ℓ); Gaussian, not
    exponential (a Poisson kernel), so the exponential tails keep their shape.
    """
    return SMOOTHING_ELL * min(float(layer.mean_free_path.min()) for layer in stack.layers)


def _top_single_scattering(stack: Stack, c: int) -> tuple[float, float, float, float, float]:
    top = stack.layers[0]
    et, _ = stack.boundary_etas(0)
    return (*top.scattering(c), et, float(top.thickness_mm))


def single_scattering_totals(stack: Stack) -> np.ndarray:
    """Total once-scattered reflectance of the top layer per channel (C,)."""
    return beam_diffusion.single_scattering_totals([_top_single_scattering(stack, c) for c in range(stack.n_channels)])


def single_scattering_profile(stack: Stack, r_mm: np.ndarray) -> np.ndarray:
    """R_ss(r) of the top layer (C, Nr), 1/mm²."""
    return single_scattering_fast_layers([(*_top_single_scattering(stack, c), None, 0.0)
                                          for c in range(stack.n_channels)], r_mm)


def beam_totals(stack: Stack, model: str = "pbd-ad") -> tuple[np.ndarray, np.ndarray]:
    """(R_total incl. single scattering, T_total incl. collimated) per channel, R + T ≤ 1."""
    spec = beam_stack_spectra(stack, np.array([0.0]), model)
    R = spec.R_down[:, 0] + single_scattering_totals(stack)
    T = spec.T_down[:, 0] + spec.T_collimated
    return guarded_totals(R, T, model)


def beam_stack_spectra(stack: Stack, k: np.ndarray, model: str = "pbd-ad") -> StackSpectra:
    """Top-lit spectra of the diffusion part; single scattering excluded (see :func:`single_scattering_profile`).

    ``k`` must start at 0. For ``pbd-ad``, R̂(0) + single scattering equals
    the exact adding-doubling total (and T̂(0) + collimated the exact T).
    Only the top-lit fields are meaningful (``R_up``/``T_up`` are zeros).
    """
    if model not in BEAM_MODELS:
        raise ValueError(f"model must be one of {BEAM_MODELS}, got {model!r}")
    if k[0] != 0.0:
        raise ValueError("k[0] must be 0 (the totals)")
    R, T, coll = layered_spectra_beam(stack, k)
    if model == "pbd-ad":
        from .adding_doubling import stack_totals

        r_ad, t_ad = stack_totals(stack)
        ell = stack.layers[0].mean_free_path
        delta = r_ad - R[:, 0] - single_scattering_totals(stack)
        R = R + delta[:, None] * np.exp(-0.25 * (NEAR_FIELD_ELL * ell[:, None] * k[None, :]) ** 2)
        if not stack.layers[-1].is_semi_infinite:
            coll = np.minimum(coll, t_ad)
            want = t_ad - coll
            t0 = T[:, 0]
            T = T * np.divide(want, t0, out=np.zeros_like(t0), where=t0 > 1e-300)[:, None]
    # δ-Eddington's beam (σt* = σa + σs(1 − g²)) carries the forward peak with the unscattered light; T_collimated
    # means the truly unscattered e^{−Σσt d} in every model, and the peak joins T as a spot of the smoothing width
    true = unscattered(stack)
    peak = np.maximum(coll - true, 0.0)
    T = T + peak[:, None] * np.exp(-0.5 * (smoothing_width(stack) * k[None, :]) ** 2)
    zeros = np.zeros_like(R)
    return StackSpectra(R, T, zeros, zeros, np.minimum(coll, true))


def unscattered(stack: Stack) -> np.ndarray:
    """e^{−Σ σt d} (1 − F) (C,): the share of a normal beam (per unit flux entering) that crosses a finite stack
    without scattering and leaves its bottom face (F the normal-incidence Fresnel reflectance there), as
    ``transport`` counts it; 0 through a half-space. σt = σa + σs with σs = σs′ / (1 − g)."""
    if stack.layers[-1].is_semi_infinite:
        return np.zeros(stack.n_channels)
    depth = np.zeros(stack.n_channels)
    for layer in stack.layers:
        for c in range(stack.n_channels):
            sa, ss, _ = layer.scattering(c)
            depth[c] += (sa + ss) * float(layer.thickness_mm)
    eta = stack.boundary_etas(len(stack.layers) - 1)[1]
    return np.exp(-depth) * (1.0 - ((eta - 1.0) / (eta + 1.0)) ** 2)



class EnergyGuardWarning(UserWarning):
    """A model's R + T exceeded 1 and R was scaled down (:func:`guarded_totals`)."""


def energy_guard(R_total: np.ndarray, T_total: np.ndarray) -> np.ndarray:
    """Factor (C,) for R so that R + T ≤ 1: plain ``pbd`` can double-count near the entry point."""
    over = R_total + T_total > 1.0
    return np.where(over, np.maximum(1.0 - T_total, 0.0) / np.maximum(R_total, 1e-300), 1.0)


def guarded_totals(R_total: np.ndarray, T_total: np.ndarray, model: str) -> tuple[np.ndarray, np.ndarray]:
    """(R, T) with R scaled so that R + T ≤ 1, for the totals-only paths, which have no ``warnings`` list: each
    rescaling is an :class:`EnergyGuardWarning` naming the model, the channels and how much (a profile reports the
    same in its ``warnings``)."""
    f = energy_guard(R_total, T_total)
    if np.any(f < 1.0):
        warnings.warn(EnergyGuardWarning(
            f"the {model} R + T exceeded 1 in {int(np.sum(f < 1.0))} channel(s): R scaled down to 1 - T (by up to "
            f"{100 * (1 - float(f.min())):.3g} %)"), stacklevel=3)
    return R_total * f, T_total
