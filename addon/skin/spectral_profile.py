"""Skin parameters or presets → spectral profiles → RGB profiles in a working space.

The RGB channel profiles are the spectral profiles weighted by the colour
pipeline at every radius. The colour weights W (3 × N) have negative lobes
(e.g. blue's response to red light), so ``W · R_λ(r)`` goes negative in the
tails where long wavelengths dominate. We therefore weight the *shapes* with
the non-negative part W⁺ and scale each channel to its exact total:

    R_c(r) = (W R_tot)_c · Σ_λ W⁺_cλ R_λ(r) / Σ_λ W⁺_cλ R_tot,λ

which is ≥ 0, integrates exactly to the RGB total, and keeps each channel's
spread a positive mixture of the spectral spreads it sees. README "Colour"
compares it with weighting the totals only.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..physics.layers import Stack
from ..physics.models import BEST_MODEL, DEFAULT_TOLERANCE, usable_model
from ..physics.profile import Profile, compute_profile, total_reflectance
from .colour_pipeline import (
    DEFAULT_ILLUMINANT,
    DEFAULT_WORKING_SPACE,
    RGB_SHORTCUT_NM,
    rgb_weights,
    sample_wavelengths,
    working_space_name,
)
from .parameters import SkinParameters, skin_stack

#: Default spectral step (nm): the cheapest step with ΔE2000 < 0.5 against 1 nm over all
#: skin presets (measured by ``multilayer-skin spectral-error``; README table).
DEFAULT_STEP_NM = 20.0


@dataclass
class ColourSettings:
    step_nm: float = DEFAULT_STEP_NM
    illuminant: str = DEFAULT_ILLUMINANT
    working_space: str = DEFAULT_WORKING_SPACE
    rgb_shortcut: bool = False

    def wavelengths(self) -> np.ndarray:
        return np.array(RGB_SHORTCUT_NM) if self.rgb_shortcut else sample_wavelengths(self.step_nm)


def weights_for(wavelengths_nm: np.ndarray, settings: ColourSettings) -> np.ndarray:
    """RGB weights; the RGB shortcut uses its three samples directly as R, G, B."""
    if settings.rgb_shortcut:
        return np.eye(3)
    return rgb_weights(wavelengths_nm, settings.illuminant, settings.working_space)


def skin_total_rgb(params: SkinParameters, settings: ColourSettings | None = None, combine: str = "aware",
                   model: str = BEST_MODEL, roughness: float = 0.0) -> np.ndarray:
    """Total diffuse reflectance (per unit flux entering, the skin under a surface of GGX ``roughness``) as linear
    RGB (3,), without any inverse transform."""
    settings = settings or ColourSettings()
    lam = settings.wavelengths()
    r_total = total_reflectance(skin_stack(params, lam, roughness=roughness), model, combine)
    return weights_for(lam, settings) @ r_total


def stack_total_rgb(stack: Stack, settings: ColourSettings | None = None, combine: str = "aware",
                    model: str = BEST_MODEL) -> np.ndarray:
    """RGB total reflectance of a stack: spectral stacks through the pipeline, RGB stacks as they are."""
    model, _ = usable_model(stack, model)  # adding-doubling needs one index; bake reports the fallback
    r_total = total_reflectance(stack, model, combine)
    if stack.wavelengths_nm is not None:
        settings = settings or ColourSettings()
        return rgb_weights(np.array(stack.wavelengths_nm), settings.illuminant, settings.working_space) @ r_total
    return r_total


def _weighted(w: np.ndarray, values: np.ndarray, totals: np.ndarray) -> np.ndarray:
    """Non-negative shape mixture scaled to the exact RGB total (see module docstring)."""
    wp = np.maximum(w, 0.0)
    norm = wp @ totals
    scale = np.divide(w @ totals, norm, out=np.zeros_like(norm), where=norm > 0)
    return np.maximum(scale, 0.0)[:, None] * (wp @ values)


def to_rgb_profile(spectral: Profile, w: np.ndarray) -> Profile:
    """Apply the (3, N) colour weights to a spectral profile at every radius."""
    t_diffuse = spectral.T_total - spectral.T_collimated
    return Profile(
        channels=["R", "G", "B"],
        r_mm=spectral.r_mm,
        R=_weighted(w, spectral.R, spectral.R_total),
        T=_weighted(w, spectral.T, t_diffuse),
        R_total=w @ spectral.R_total,
        T_total=w @ spectral.T_total,
        T_collimated=w @ spectral.T_collimated,
        model=spectral.model,
        combine=spectral.combine,
        tolerance=spectral.tolerance,
        timing_ms=spectral.timing_ms,
        grid=spectral.grid,
        warnings=spectral.warnings,
    )


def skin_profile(
    params: SkinParameters,
    r_mm=None,
    *,
    settings: ColourSettings | None = None,
    model: str = "multipole",
    combine: str = "aware",
    tolerance: float = DEFAULT_TOLERANCE,
    n_radii: int = 0,
    roughness: float = 0.0,
) -> tuple[Profile, Profile]:
    """(RGB profile, spectral profile) of a skin under a surface of GGX ``roughness`` (0: smooth). RGB is linear in
    ``settings.working_space``; ``n_radii`` as in :func:`.compute_profile`."""
    settings = settings or ColourSettings()
    working_space_name(settings.working_space)
    lam = settings.wavelengths()
    spectral = compute_profile(skin_stack(params, lam, roughness=roughness), r_mm, model=model, combine=combine,
                               tolerance=tolerance, n_radii=n_radii)
    return to_rgb_profile(spectral, weights_for(lam, settings)), spectral
