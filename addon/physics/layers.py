"""Optical layers and stacks: inputs, validation and derived diffusion quantities.

All lengths are in mm and all coefficients in 1/mm. Every per-channel
quantity is a 1-D float64 array of shape (channels,).

References
----------
- Jensen, Marschner, Levoy & Hanrahan (2001), "A Practical Model for
  Subsurface Light Transport", §2.4 (σt′, α′, D, σtr, z_b).
- physics.md §1.1 (table of derived quantities).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..errors import InputError
from .fresnel import boundary_factor


#: Physical ranges of every layer and stack value (stack files, presets, the API); README "Stack files".
#: Outside them a model's numerics are not tested, so the value is refused with its name and range.
LIMITS: dict[str, tuple[float, float]] = {
    "sigma_a": (0.0, 1e4),  # 1/mm
    "sigma_s": (0.0, 1e5),  # 1/mm
    "sigma_s_reduced": (0.0, 1e5),  # 1/mm
    "g": (0.0, 0.95),  # Henyey–Greenstein anisotropy (the skin flag's range)
    "thickness_mm": (1e-9, 1e5),  # mm, or inf for the last layer
    "eta": (1.0, 2.0),  # absolute refractive index (the skin flag's range); also outside_eta, below_eta
}


def check_range(value: float, name: str, where: str | None, limits: str | None = None) -> float:
    """``value`` as a float inside LIMITS[limits or name] (InputError naming the field, the value and the range)."""
    lo, hi = LIMITS[limits or name]
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise InputError(f"'{name}' must be a number, got {value!r}", where=where)
    v = float(value)
    if not (lo <= v <= hi):
        raise InputError(f"'{name}' must be in [{lo:g}, {hi:g}], got {value!r}", where=where)
    return v


def _as_channels(values, name: str, where: str, channels: int | None) -> np.ndarray:
    if isinstance(values, bool) or (isinstance(values, (list, tuple)) and any(isinstance(x, bool) for x in values)):
        raise InputError(f"'{name}' must be numbers, not booleans (got {values!r})", where=where)
    try:
        arr = np.atleast_1d(np.asarray(values, dtype=float))
    except (TypeError, ValueError):
        raise InputError(f"'{name}' must be a number or a list of numbers, got {values!r}", where=where) from None
    if arr.ndim != 1 or arr.size == 0:
        raise InputError(f"'{name}' must be a non-empty list of numbers", where=where)
    if channels is not None and arr.size != channels:
        raise InputError(f"'{name}' has {arr.size} values but the stack has {channels} channels", where=where)
    if not np.all(np.isfinite(arr)):
        raise InputError(f"'{name}' must be finite (got {values!r})", where=where)
    if np.any(arr < 0):
        raise InputError(f"'{name}' must be >= 0 (got {values!r})", where=where)
    lo, hi = LIMITS.get(name, (-np.inf, np.inf))
    if np.any(arr < lo) or np.any(arr > hi):
        raise InputError(f"'{name}' must be in [{lo:g}, {hi:g}] (got {values!r})", where=where)
    return arr


@dataclass(frozen=True)
class Layer:
    """One homogeneous turbid layer.

    Parameters
    ----------
    sigma_a
        Absorption coefficient per channel, 1/mm, ≥ 0.
    sigma_s_reduced
        Reduced scattering coefficient σs′ = (1 − g)σs per channel, 1/mm, ≥ 0.
    thickness_mm
        Thickness in mm, > 0; ``math.inf`` for a semi-infinite last layer.
    eta
        Refractive index of the layer (absolute), > 0.
    name
        Label used in messages.
    g
        Henyey–Greenstein anisotropy per channel, if the input gave σs and g
        (kept for the Monte Carlo reference; diffusion uses σs′ only).
    """

    sigma_a: np.ndarray
    sigma_s_reduced: np.ndarray
    thickness_mm: float
    eta: float = 1.4
    name: str = "layer"
    g: np.ndarray | None = field(default=None)

    @staticmethod
    def create(
        sigma_a,
        sigma_s_reduced=None,
        thickness_mm: float = math.inf,
        eta: float = 1.4,
        name: str = "layer",
        *,
        sigma_s=None,
        g=None,
        channels: int | None = None,
        where: str | None = None,
    ) -> "Layer":
        """Validate inputs and build a layer (σs′ directly, or σs with g)."""
        where = where or f"layer '{name}'"
        sa = _as_channels(sigma_a, "sigma_a", where, channels)
        gg = None
        if sigma_s_reduced is not None and (sigma_s is not None or g is not None):
            raise InputError("give either 'sigma_s_reduced' or 'sigma_s' with 'g', not both", where=where)
        if sigma_s_reduced is not None:
            ssr = _as_channels(sigma_s_reduced, "sigma_s_reduced", where, sa.size)
        elif sigma_s is not None and g is not None:
            ss = _as_channels(sigma_s, "sigma_s", where, sa.size)
            gg = _as_channels(g, "g", where, None)
            if gg.size == 1:
                gg = np.full(sa.size, float(gg[0]))
            if gg.size != sa.size:
                raise InputError(f"'g' must have one value per channel, got {g!r}", where=where)
            ssr = ss * (1.0 - gg)
        else:
            raise InputError("needs 'sigma_s_reduced', or 'sigma_s' together with 'g'", where=where)
        if np.any(sa + ssr <= 0):
            raise InputError("sigma_a + sigma_s_reduced must be > 0 in every channel", where=where)
        try:
            d = float(thickness_mm)
        except (TypeError, ValueError):
            raise InputError(f"'thickness_mm' must be a number or inf, got {thickness_mm!r}", where=where) from None
        if isinstance(thickness_mm, bool) or math.isnan(d) or d <= 0:
            raise InputError(f"'thickness_mm' must be > 0 (got {thickness_mm!r})", where=where)
        if not math.isinf(d):
            check_range(d, "thickness_mm", where)
        try:
            n = float(eta)
        except (TypeError, ValueError):
            raise InputError(f"'eta' must be a number, got {eta!r}", where=where) from None
        if not math.isfinite(n) or n <= 0:
            raise InputError(f"'eta' must be finite and > 0 (got {eta!r})", where=where)
        check_range(eta, "eta", where)
        return Layer(sa, ssr, d, n, name, gg)

    @property
    def channels(self) -> int:
        return int(self.sigma_a.size)

    def scattering(self, c: int) -> tuple[float, float, float]:
        """(σa, σs, g) of channel c (1/mm, 1/mm, –); layers given with σs′ only have g = 0, σs = σs′."""
        g = 0.0 if self.g is None else float(self.g[c])
        return float(self.sigma_a[c]), float(self.sigma_s_reduced[c]) / (1.0 - g), g

    @property
    def is_semi_infinite(self) -> bool:
        return math.isinf(self.thickness_mm)

    @property
    def sigma_t_reduced(self) -> np.ndarray:
        """σt′ = σa + σs′ (1/mm)."""
        return self.sigma_a + self.sigma_s_reduced

    @property
    def albedo_reduced(self) -> np.ndarray:
        """Reduced albedo α′ = σs′/σt′ (dimensionless, [0, 1])."""
        return self.sigma_s_reduced / self.sigma_t_reduced

    @property
    def mean_free_path(self) -> np.ndarray:
        """Transport mean free path ℓ = 1/σt′ (mm)."""
        return 1.0 / self.sigma_t_reduced

    @property
    def diffusion_coefficient(self) -> np.ndarray:
        """Classical D = 1/(3σt′) (mm)."""
        return 1.0 / (3.0 * self.sigma_t_reduced)

    @property
    def sigma_tr(self) -> np.ndarray:
        """Effective transport coefficient σtr = √(3σaσt′) (1/mm)."""
        return np.sqrt(3.0 * self.sigma_a * self.sigma_t_reduced)


@dataclass(frozen=True)
class Stack:
    """Layers top first, with the indices of the media above and below (absolute)."""

    layers: tuple[Layer, ...]
    outside_eta: float = 1.0
    below_eta: float = 1.0
    channels: tuple[str, ...] = ()
    wavelengths_nm: tuple[float, ...] | None = None
    #: GGX roughness of the top face (Blender's Roughness, α = roughness²): 0 a smooth face. Light leaving the
    #: layers meets it from inside (:func:`.fresnel.rough_internal_reflectance`); the beam enters along the normal.
    roughness: float = 0.0

    def __post_init__(self) -> None:
        if not self.layers:
            raise InputError("a stack needs at least one layer")
        r = self.roughness
        if isinstance(r, bool) or not (isinstance(r, (int, float)) and math.isfinite(r) and 0.0 <= r <= 1.0):
            raise InputError(f"must be a number in 0–1, got {r!r}", where="roughness")
        object.__setattr__(self, "roughness", float(r))
        c = self.layers[0].channels
        for i, layer in enumerate(self.layers):
            if layer.channels != c:
                raise InputError(
                    f"has {layer.channels} channels but layer 1 has {c}", where=f"layer {i + 1} ('{layer.name}')"
                )
            if layer.is_semi_infinite and i != len(self.layers) - 1:
                raise InputError(
                    "thickness 'inf' is only allowed on the last layer", where=f"layer {i + 1} ('{layer.name}')"
                )
        for key in ("outside_eta", "below_eta"):
            v = getattr(self, key)
            if isinstance(v, bool) or not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise InputError(f"'{key}' must be finite and > 0 (got {v!r})")
            check_range(v, key, None, "eta")
        if not self.channels:
            if self.wavelengths_nm is not None:
                labels = tuple(f"{w:g}nm" for w in self.wavelengths_nm)
            else:
                labels = tuple("RGB"[i] if c == 3 else f"ch{i}" for i in range(c))
            object.__setattr__(self, "channels", labels)
        if len(self.channels) != c:
            raise InputError(f"{len(self.channels)} channel labels for {c} channels")

    @property
    def n_channels(self) -> int:
        return self.layers[0].channels

    def boundary_etas(self, i: int) -> tuple[float, float]:
        """Relative indices (η_top, η_bottom) = n_layer/n_neighbour seen from inside layer i."""
        n = self.layers[i].eta
        above = self.outside_eta if i == 0 else self.layers[i - 1].eta
        below = self.below_eta if i == len(self.layers) - 1 else self.layers[i + 1].eta
        return n / above, n / below

    def boundary_factors(self, i: int) -> tuple[float, float]:
        """Boundary factors (A_top, A_bottom) of layer i."""
        et, eb = self.boundary_etas(i)
        return boundary_factor(et), boundary_factor(eb)


def homogeneous_equivalent(stack: Stack, depth_mm: float = 1.0) -> Stack:
    """One semi-infinite layer with σa, σs′ averaged over the top ``depth_mm`` (thickness-weighted)."""
    z, sa, ss, wsum = 0.0, 0.0, 0.0, 0.0
    for layer in stack.layers:
        w = max(0.0, min(layer.thickness_mm, depth_mm - z))
        sa, ss, wsum, z = sa + w * layer.sigma_a, ss + w * layer.sigma_s_reduced, wsum + w, z + layer.thickness_mm
        if z >= depth_mm:
            break
    top = stack.layers[0]
    return Stack((Layer.create(sa / wsum, ss / wsum, math.inf, top.eta, "equivalent"),), stack.outside_eta,
                 stack.outside_eta, stack.channels)
