"""Combining layer spectra in the frequency domain (adding equations).

Profiles convolve in r, so they multiply in k. Summing the inter-reflections
between a partial stack S (above) and a layer L (below) gives, per k:

    R⁺ = R_S⁺ + T_S⁺ R_L⁺ T_S⁻ / (1 − R_S⁻ R_L⁺)      T⁺ = T_S⁺ T_L⁺ / (1 − R_S⁻ R_L⁺)
    R⁻ = R_L⁻ + T_L⁻ R_S⁻ T_L⁺ / (1 − R_L⁺ R_S⁻)      T⁻ = T_L⁻ T_S⁻ / (1 − R_L⁺ R_S⁻)

with ⁺ lit from above and ⁻ lit from below ("aware", physics.md §3.1). The
form printed by Donner & Jensen (2005, §4) reuses the top-lit R, T for light
travelling up ("symmetric"); it over-predicts skin reflectance by 17–26 %
against exact transport and is kept for comparison.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

COMBINE_MODES = ("aware", "symmetric")


@dataclass
class StackSpectra:
    """R̂, T̂ for both directions (C, N) plus the collimated (k → ∞) part of T̂ (C,), and of the top-lit R̂ where
    a model has one (the unscattered beam reflected by the bottom face: a δ at r = 0, not in ``R_down``)."""

    R_down: np.ndarray
    T_down: np.ndarray
    R_up: np.ndarray
    T_up: np.ndarray
    T_collimated: np.ndarray
    R_collimated: np.ndarray | None = None


def add_layer(top: StackSpectra, bottom: StackSpectra, combine: str = "aware") -> StackSpectra:
    """Spectra of ``top`` stacked over ``bottom``. T includes the collimated part."""
    if combine not in COMBINE_MODES:
        raise ValueError(f"combine must be one of {COMBINE_MODES}, got {combine!r}")
    ts_d = top.T_down + top.T_collimated[:, None]
    tl_d = bottom.T_down + bottom.T_collimated[:, None]
    if combine == "aware":
        rs_u, ts_u = top.R_up, top.T_up + top.T_collimated[:, None]
        rl_u, tl_u = bottom.R_up, bottom.T_up + bottom.T_collimated[:, None]
    else:
        rs_u, ts_u = top.R_down, ts_d
        rl_u, tl_u = bottom.R_down, tl_d
    denom = 1.0 - rs_u * bottom.R_down
    r_down = top.R_down + ts_d * bottom.R_down * ts_u / denom
    t_down = ts_d * tl_d / denom
    r_up = rl_u + tl_u * rs_u * tl_d / denom
    t_up = tl_u * ts_u / denom
    coll = top.T_collimated * bottom.T_collimated
    return StackSpectra(r_down, t_down - coll[:, None], r_up, t_up - coll[:, None], coll)


def combine_layers(spectra: list[StackSpectra], combine: str = "aware") -> StackSpectra:
    """Fold a list of per-layer spectra (top first) into the stack's spectra."""
    acc = spectra[0]
    for nxt in spectra[1:]:
        acc = add_layer(acc, nxt, combine)
    return acc
