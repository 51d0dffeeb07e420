"""Colour → skin parameters: the parameters whose total reflectance matches a target colour.

A bounded least-squares fit (scipy ``least_squares``, trust-region reflective) of the CIELAB difference
between the model's colour and the target, over the parameters named free (the rest stay at the base
skin's values). Fractions that span decades (melanin, hemoglobin, carotene, bilirubin) are fitted in
log space. With more free parameters than the three colour coordinates fix, a weak pull towards the
base skin (:data:`PRIOR_WEIGHT` ΔE per unit of the fitted coordinate) keeps the answer unique.
The reported error is CIEDE2000. A target farther than ``max_delta_e`` from everything the parameter
ranges reach is "not skin" (InputError stating the distance and the nearest reachable colour).
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..errors import InputError
from ..physics.models import BEST_MODEL
from .anchors import Anchor, delta_e_lab, skin_lab
from .colour_pipeline import rgb_to_lab
from .parameters import PARAMETER_RANGES, SkinParameters
from .spectral_profile import ColourSettings, skin_total_rgb

#: Three colour coordinates, three parameters: the preset fits' choice (scripts/fit_skin_presets.py); melanin and
#: blood set lightness and redness, the epidermis thickness how much the melanin yellows what the blood reddens.
DEFAULT_FREE = ("melanin", "hemoglobin", "epidermis_mm")
#: Parameters fitted in log space, with the floor used for a zero lower bound.
LOG_FLOOR = {"melanin": 1e-4, "hemoglobin": 1e-4, "carotene_epidermis": 1e-3, "carotene_blood": 1e-3,
             "bilirubin_blood": 1e-2}
#: Not colour parameters: a fit cannot move them.
NOT_FREE = {"dermis_mm", "anisotropy"}
PRIOR_WEIGHT = 0.05
DEFAULT_MAX_DELTA_E = 2.0
#: Trust-region iterations at most (each costs 1 + len(free) model evaluations: the Jacobian is by finite
#: differences); a reachable colour converges in 3–8, an unreachable one stops here.
MAX_ITERATIONS = 12


@dataclass
class MatchResult:
    parameters: SkinParameters
    lab: np.ndarray
    target_lab: np.ndarray
    delta_e: float
    iterations: int
    free: tuple[str, ...]
    evaluations: int = 0

    def to_dict(self, rgb: np.ndarray | None = None) -> dict:
        out = {"parameters": self.parameters.to_dict(), "delta_e": self.delta_e, "iterations": self.iterations,
               "evaluations": self.evaluations,
               "free": list(self.free), "lab": [float(x) for x in self.lab],
               "target_lab": [float(x) for x in self.target_lab]}
        if rgb is not None:
            out["rgb"] = [float(x) for x in rgb]
        return out


def parse_free(text: str | None) -> tuple[str, ...]:
    """``melanin,hemoglobin,…`` → names, each a skin parameter a fit can move."""
    if not text:
        return DEFAULT_FREE
    names = tuple(dict.fromkeys(x.strip() for x in text.split(",") if x.strip()))
    for n in names:
        if n not in PARAMETER_RANGES or n in NOT_FREE:
            allowed = sorted(set(PARAMETER_RANGES) - NOT_FREE)
            raise InputError(f"{n!r} is not a colour parameter; choose from {', '.join(allowed)}", where="--free")
    if not names:
        raise InputError("name at least one parameter", where="--free")
    return names


def _to_x(key: str, value: float) -> float:
    return math.log(max(value, LOG_FLOOR[key])) if key in LOG_FLOOR else value


def _from_x(key: str, x: float) -> float:
    lo, hi = PARAMETER_RANGES[key][:2]
    if key in LOG_FLOOR:
        v = math.exp(x)
        return 0.0 if v <= LOG_FLOOR[key] * (1 + 1e-9) and lo == 0.0 else min(max(v, lo), hi)
    return min(max(x, lo), hi)


def _bounds(key: str) -> tuple[float, float]:
    lo, hi = PARAMETER_RANGES[key][:2]
    if key in LOG_FLOOR:
        return math.log(max(lo, LOG_FLOOR[key])), math.log(hi)
    return lo, hi


def fit_lab(target_lab, observe: Callable[[SkinParameters], np.ndarray], base: SkinParameters,
            free: tuple[str, ...] = DEFAULT_FREE, max_delta_e: float = DEFAULT_MAX_DELTA_E,
            cancel: threading.Event | None = None) -> MatchResult:
    """Skin parameters near ``base`` whose ``observe(params)`` CIELAB matches ``target_lab``
    (``cancel``, when set from another thread, stops the fit with an InputError)."""
    from scipy.optimize import least_squares

    target = np.asarray(target_lab, dtype=float)
    if target.shape != (3,) or not np.all(np.isfinite(target)):
        raise InputError(f"target must be three finite CIELAB values, got {target_lab!r}", where="target")
    bounds = np.array([_bounds(k) for k in free]).T
    x0 = np.clip([_to_x(k, getattr(base, k)) for k in free], bounds[0], bounds[1])
    scale = np.array([1.0 if k in LOG_FLOOR else max(PARAMETER_RANGES[k][1] - PARAMETER_RANGES[k][0], 1e-9)
                      for k in free])
    prior = PRIOR_WEIGHT if len(free) > 3 else 0.0
    seen: dict[tuple, np.ndarray] = {}

    def params_at(x) -> SkinParameters:
        return base.replace(**{k: _from_x(k, float(v)) for k, v in zip(free, x)})

    def lab_at(x) -> np.ndarray:
        key = tuple(np.round(x, 12))
        if key not in seen:
            if cancel is not None and cancel.is_set():
                raise InputError("cancelled", where="match")
            seen[key] = np.asarray(observe(params_at(x)), dtype=float)
        return seen[key]

    def residual(x):
        r = lab_at(x) - target
        return np.concatenate([r, prior * (x - x0) / scale]) if prior else r

    res = least_squares(residual, x0, bounds=bounds, x_scale=scale, diff_step=1e-4, xtol=1e-6, ftol=1e-6,
                        max_nfev=MAX_ITERATIONS)
    params = params_at(res.x)
    lab = lab_at(res.x)
    de = delta_e_lab(lab, target)
    if de > max_delta_e:
        raise InputError(
            f"not a skin colour the parameters reach: the nearest ({', '.join(f'{k}={getattr(params, k):.4g}' for k in free)}, "
            f"L*a*b* {lab[0]:.1f}, {lab[1]:.1f}, {lab[2]:.1f}) is ΔE2000 {de:.2f} away from the target "
            f"({target[0]:.1f}, {target[1]:.1f}, {target[2]:.1f}); free more parameters with --free or raise "
            f"--max-delta-e", where="match")
    return MatchResult(params, lab, target, de, int(res.nfev), tuple(free), len(seen))


def match_rgb(rgb, base: SkinParameters, settings: ColourSettings | None = None,
              free: tuple[str, ...] = DEFAULT_FREE, model: str = BEST_MODEL,
              max_delta_e: float = DEFAULT_MAX_DELTA_E,
              cancel: threading.Event | None = None, roughness: float = 0.0) -> tuple[MatchResult, np.ndarray]:
    """Parameters whose total reflectance (linear working-space RGB, per unit entering flux, under a surface of GGX
    ``roughness``) is ``rgb``."""
    settings = settings or ColourSettings()
    target_rgb = np.asarray(rgb, dtype=float)
    if target_rgb.shape != (3,) or not np.all(np.isfinite(target_rgb)) or np.any(target_rgb < 0) \
            or np.any(target_rgb > 1):
        raise InputError(f"must be three linear values in [0, 1], got {rgb!r}", where="--rgb")
    if not np.any(target_rgb > 0):
        raise InputError("black (0, 0, 0) is no skin colour", where="--rgb")

    def lab_of_rgb(x):
        return rgb_to_lab(x, settings.working_space, settings.illuminant)

    def rgb_of(p):
        return skin_total_rgb(p, settings, model=model, roughness=roughness)

    result = fit_lab(lab_of_rgb(target_rgb), lambda p: lab_of_rgb(rgb_of(p)), base, free, max_delta_e, cancel)
    return result, rgb_of(result.parameters)


def match_anchor(anchor: Anchor, base: SkinParameters, free: tuple[str, ...] = DEFAULT_FREE,
                 model: str = BEST_MODEL, max_delta_e: float = DEFAULT_MAX_DELTA_E,
                 roughness: float = 0.0) -> MatchResult:
    """Parameters whose colour, measured as ``anchor`` was (the skin under a surface of GGX ``roughness``), is the
    anchor's mean."""
    return fit_lab(anchor.lab, lambda p: skin_lab(p, anchor, model, roughness=roughness), base, free, max_delta_e)
