"""What EEVEE does with a Principled BSDF's Subsurface Base Color and Radius, per Blender version (measured).

EEVEE (4.2+, "EEVEE Next") does not walk a medium: it renders the diffuse light of the subsurface closure, blurs it
in screen space with a Burley kernel per channel, and multiplies by Base Color. Two measured facts shape the table
(``scripts/calibrate_eevee.py``, the shadow-edge recipe of blender.md §8):

* the lit total is linear in Base Color: T(A) ≈ A × (1 − the specular layer's share);
* each channel's kernel is shaped by its Base Color *relative to the largest channel's*, ρ = A_c / max A (the
  convolution normalises the colour before its Burley setup), and scales with Radius.

So a channel's edge exitance across a straight shadow edge is E(x) = T(A_c) · S(x / r_c; ρ_c), with S the stored
normalised edge (0 deep in the shadow, ½ at the edge, 1 on the lit side). The bake fits EEVEE in this edge domain
(:mod:`.eevee_fit`), because a screen-space blur has no radial CDF that a 4-pixel camera could measure.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from ..errors import InputError
from .cycles_model import parse_version

DATA = Path(__file__).resolve().parent / "data" / "eevee_calibration.json"


@dataclass
class EeveeResponse:
    """Measured EEVEE response: totals T(A) and the normalised edge S(x/r; ρ) (bilinear in ρ and x/r)."""

    albedo: np.ndarray  # (nA,) Base Color
    total: np.ndarray  # (nA,) lit total, specular layer's share taken, per unit irradiance
    rho: np.ndarray  # (nρ,) Base Color / the largest channel's
    x_over_r: np.ndarray  # (nx,) signed distance from the edge / Radius (lit side > 0)
    shape: np.ndarray  # (nρ, nx) E / T
    meta: dict

    @property
    def resolved(self) -> float:
        """Nearest distance from the edge, in Radius, that the table resolves: 1.5 of its pixels (0.0375 Radius in
        5.0's table, measured at Radius 1 mm and 0.025 mm per pixel)."""
        return 1.5 * float(self.meta.get("pixel_mm", 0.025)) / float(self.meta.get("radius_mm", 1.0))

    def total_at(self, A) -> np.ndarray:
        """T(A), linear through 0 below the first measured Base Color."""
        return np.interp(A, np.concatenate([[0.0], self.albedo]), np.concatenate([[0.0], self.total]))

    def albedo_for_total(self, target: float) -> tuple[float, bool]:
        """Base Color whose rendered total is ``target``; (A, reachable)."""
        A = np.concatenate([[0.0], self.albedo])
        tot = np.maximum.accumulate(np.concatenate([[0.0], self.total]))
        if target >= tot[-1]:
            return float(A[-1]), target <= tot[-1] + 1e-3
        return float(np.interp(max(target, 0.0), tot, A)), target >= 0.0

    def shape_at(self, rho: float, x_over_r) -> np.ndarray:
        """S(x/r; ρ) for scalar ρ (clamped to the measured range) and an array of x/r (0 and 1 beyond the grid)."""
        rho = float(np.clip(rho, self.rho[0], self.rho[-1]))
        i = int(np.clip(np.searchsorted(self.rho, rho) - 1, 0, self.rho.size - 2))
        t = (rho - self.rho[i]) / (self.rho[i + 1] - self.rho[i])
        # the two measured rows blended first: interpolation is linear in the values, so this is the blend of the
        # two rows' interpolants (0 and 1 beyond the grid alike) for one pass over x instead of two
        row = (1 - t) * self.shape[i] + t * self.shape[i + 1]
        return np.interp(np.asarray(x_over_r, dtype=float), self.x_over_r, row, left=0.0, right=1.0)

    def edge(self, albedo, radius_mm, x_mm) -> np.ndarray:
        """E(x) (3, nx) of a Principled lobe with per-channel ``albedo`` and ``radius_mm`` (Scale 1) at ``x_mm``."""
        A = np.broadcast_to(np.asarray(albedo, dtype=float), 3)
        r = np.broadcast_to(np.asarray(radius_mm, dtype=float), 3)
        rho = A / max(float(A.max()), 1e-12)
        x = np.asarray(x_mm, dtype=float)
        return np.array([self.total_at(A[c]) * self.shape_at(rho[c], x / r[c]) for c in range(3)])


def measured_versions() -> dict[tuple[int, int], Path]:
    """Blender versions whose EEVEE response was measured: ``eevee_calibration.json`` (pip bpy 5.0) and
    ``eevee_calibration_<major>.<minor>.json``."""
    out = {(5, 0): DATA} if DATA.is_file() else {}
    for p in DATA.parent.glob("eevee_calibration_*.json"):
        out[parse_version(p.stem.rsplit("_", 1)[1])] = p
    return dict(sorted(out.items()))


def response_for(version) -> tuple[EeveeResponse, bool]:
    """The table a bake for Blender ``version`` fits EEVEE against: the one measured in the newest version not newer
    than it, else the oldest measured; ``exact`` is False unless ``version`` itself (major.minor) was measured."""
    v = parse_version(version)
    versions = measured_versions()
    if not versions:
        raise InputError("missing EEVEE calibration table; run scripts/calibrate_eevee.py", where=str(DATA))
    older = [k for k in versions if k <= v]
    key = max(older) if older else min(versions)
    return response(str(versions[key])), key == v


@lru_cache(maxsize=8)
def response(path: str = str(DATA)) -> EeveeResponse:
    """A shipped EEVEE table (see ``scripts/calibrate_eevee.py``)."""
    p = Path(path)
    if not p.is_file():
        raise InputError("missing EEVEE calibration table; run scripts/calibrate_eevee.py", where=str(p))
    d = json.loads(p.read_text())
    keys = ("albedo", "total", "rho", "x_over_r", "shape")
    return EeveeResponse(*(np.array(d[k], dtype=float) for k in keys), {k: v for k, v in d.items() if k not in keys})
