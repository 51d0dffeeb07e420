"""Measured skin colours (``data/skin_colour_anchors.toml``) and the model's colour seen the same way.

An anchor is the mean CIELAB of a measured group under a stated illuminant and observer. The model's
colour for it is its observed reflectance spectrum

    R_obs(λ) = (1 − F₀) R(λ) + F₀ [specular included]

(R per unit flux entering the skin, F₀ the surface's Fresnel reflectance at normal incidence: a d/8
instrument's 8° beam is refracted in and every exiting direction is collected) integrated against the
anchor's observer and illuminant, then CIEDE2000 against the measured mean.

ITA° (individual typology angle, Chardon et al. 1991) is atan((L* − 50)/b*) in degrees; the six classes are
those of Del Bino et al. (2006).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from ..errors import InputError, check_table, read_toml
from ..physics.fresnel import rough_dielectric_reflectance
from ..physics.models import BEST_MODEL
from ..physics.profile import total_reflectance
from .colour_pipeline import colour_module, sample_wavelengths, xyz_to_lab, xyz_weights
from .parameters import SkinParameters, skin_stack
from .spectral_profile import DEFAULT_STEP_NM

ANCHOR_FILE = Path(__file__).resolve().parent / "data" / "skin_colour_anchors.toml"
#: (name, lower ITA°, upper ITA°): Del Bino et al. (2006), from Chardon et al. (1991).
ITA_CLASSES = (("very light", 55.0, math.inf), ("light", 41.0, 55.0), ("intermediate", 28.0, 41.0),
               ("tan", 10.0, 28.0), ("brown", -30.0, 10.0), ("dark", -math.inf, -30.0))
_KEYS = {"id", "label", "L", "a", "b", "illuminant", "observer", "specular", "count", "source"}


def ita_degrees(L: float, b: float) -> float:
    """Individual typology angle atan((L* − 50)/b*) in degrees (atan2, so b* ≤ 0 stays defined)."""
    return math.degrees(math.atan2(L - 50.0, b))


def ita_class(ita: float) -> str:
    """The ITA class ("very light" … "dark") an angle falls in."""
    return next(name for name, lo, hi in ITA_CLASSES if lo < ita <= hi or (hi == math.inf and ita > lo))


@dataclass(frozen=True)
class Anchor:
    """A measured mean skin colour."""

    id: str
    label: str
    lab: tuple[float, float, float]
    illuminant: str
    observer: int
    specular_included: bool
    source: str
    count: int | None = None

    @property
    def ita(self) -> float:
        return ita_degrees(self.lab[0], self.lab[2])

    @property
    def ita_class(self) -> str:
        return ita_class(self.ita)

    def to_dict(self) -> dict:
        return {"id": self.id, "label": self.label, "lab": list(self.lab), "illuminant": self.illuminant,
                "observer": self.observer, "specular": "included" if self.specular_included else "excluded",
                "ita": self.ita, "ita_class": self.ita_class, "count": self.count, "source": self.source}


def _anchor(raw: dict, where: str) -> Anchor:
    check_table(raw, _KEYS, where, required=("id", "label", "L", "a", "b", "illuminant", "observer", "specular",
                                              "source"))
    lab = []
    for key in ("L", "a", "b"):
        v = raw[key]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise InputError(f"'{key}' must be a finite number, got {v!r}", where=where)
        lab.append(float(v))
    if raw["specular"] not in ("included", "excluded"):
        raise InputError(f"'specular' must be 'included' or 'excluded', got {raw['specular']!r}", where=where)
    if raw["observer"] not in (2, 10):
        raise InputError(f"'observer' must be 2 or 10, got {raw['observer']!r}", where=where)
    return Anchor(raw["id"], raw["label"], tuple(lab), raw["illuminant"], raw["observer"],
                  raw["specular"] == "included", raw["source"], raw.get("count"))


@lru_cache(maxsize=4)
def load_anchors(path: str | Path = ANCHOR_FILE) -> dict[str, Anchor]:
    """Every anchor of the file, by id."""
    data = read_toml(path)
    check_table(data, {"anchor"}, str(path), required=("anchor",))
    out: dict[str, Anchor] = {}
    for i, raw in enumerate(data["anchor"]):
        a = _anchor(raw, f"{path}: anchor {i + 1}")
        if a.id in out:
            raise InputError(f"duplicate anchor id {a.id!r}", where=str(path))
        out[a.id] = a
    return out


def get_anchor(anchor_id: str) -> Anchor:
    anchors = load_anchors()
    if anchor_id not in anchors:
        raise InputError(f"unknown anchor {anchor_id!r}; available: {', '.join(anchors)}", where="--anchor")
    return anchors[anchor_id]


def surface_fresnel(eta: float, outside_eta: float = 1.0) -> float:
    """Fresnel reflectance of the skin surface at normal incidence."""
    return ((eta - outside_eta) / (eta + outside_eta)) ** 2


def observed_spectrum(params: SkinParameters, wavelengths_nm: np.ndarray, specular_included: bool,
                      model: str = BEST_MODEL, roughness: float = 0.0) -> np.ndarray:
    """R_obs(λ) of a d/8 instrument (module docstring) at ``wavelengths_nm`` (nm), the skin under a surface of GGX
    ``roughness`` (its reflectance along the view, :func:`.fresnel.rough_dielectric_reflectance`; F(0) if smooth)."""
    r = total_reflectance(skin_stack(params, wavelengths_nm, roughness=roughness), model)
    f0 = surface_fresnel(params.eta) if roughness <= 0 else rough_dielectric_reflectance(params.eta, roughness)
    return (1.0 - f0) * r + (f0 if specular_included else 0.0)


def skin_lab(params: SkinParameters, anchor: Anchor, model: str = BEST_MODEL,
             step_nm: float = DEFAULT_STEP_NM, roughness: float = 0.0) -> np.ndarray:
    """CIELAB of the skin (surface of GGX ``roughness``) as the instrument of ``anchor`` measures it."""
    lam = sample_wavelengths(step_nm)
    spectrum = observed_spectrum(params, lam, anchor.specular_included, model, roughness)
    xyz = xyz_weights(lam, anchor.illuminant, anchor.observer) @ spectrum
    return xyz_to_lab(xyz, anchor.illuminant, anchor.observer)


def delta_e_lab(lab_a, lab_b) -> float:
    """CIEDE2000 between two CIELAB colours."""
    return float(colour_module().delta_E(np.asarray(lab_a, float), np.asarray(lab_b, float), method="CIE 2000"))


def delta_e_to_anchor(params: SkinParameters, anchor: Anchor, model: str = BEST_MODEL,
                      roughness: float = 0.0) -> float:
    """CIEDE2000 between the skin seen as ``anchor`` was measured and the measured mean."""
    return delta_e_lab(skin_lab(params, anchor, model, roughness=roughness), anchor.lab)
