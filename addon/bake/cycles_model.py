"""What Cycles does with Subsurface Base Color and Radius, per Blender version.

Cycles 4.0–5.1 (``RANDOM_WALK``; ``RANDOM_WALK_LEGACY`` in 5.2+) walks a
homogeneous medium with σt = 4π / (r (1 − g)) and a single-scattering albedo
from an atan fit of Base Color that saturates near A ≈ 0.92; ``RANDOM_WALK_SKIN``
reads r as the dipole diffusion length 1/σtr and Color as the dipole total
reflectance at the Subsurface IOR. Blender 5.2 LTS's new ``RANDOM_WALK`` drops
the 1/(4π) (σt = 1/r) and inverts Base Color with van de Hulst's formula
(blender.md §1.5, physics.md §6.4; Cycles ``bssrdf.h``,
``subsurface_random_walk.h``).

Rather than re-implementing the walk, the response of 4.2–5.1 is *measured*:
``data/cycles_calibration.json`` holds, per method and Base Color A, the
rendered total and radial CDF C(a)/r-scaled, made by
``scripts/calibrate_cycles.py`` with the radial-CDF recipe. The profile is
scale-free in the radius, so C(a; A, r) = C(a/r; A, 1). The 5.2 semantics are
derived from the same table: the walk is the same for the same (σt, α), so a
legacy lobe (A, r) becomes (A′, r/4π) with A′ the van de Hulst albedo of the
legacy fit's α.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from functools import cached_property, lru_cache
from pathlib import Path

import numpy as np

from ..errors import InputError

DATA = Path(__file__).resolve().parent / "data" / "cycles_calibration.json"
VIEW_DATA = Path(__file__).resolve().parent / "data" / "cycles_view_response.json"
METHODS = ("RANDOM_WALK", "RANDOM_WALK_SKIN")
#: Oldest Blender the extension supports (blender_manifest.toml).
MIN_VERSION = (4, 2)
#: Newest Blender whose Cycles SSS semantics are known (5.2 LTS: the new Random Walk); 5.x point releases after
#: it are taken to keep them, a major release is refused until measured.
MAX_VERSION = (5, 99)


@dataclass(frozen=True)
class Semantics:
    """How one Blender version reads the SSS inputs."""

    version: tuple[int, int]
    name: str  # "legacy-4pi" (4.2–5.1) or "mfp-vdh" (5.2+)
    notes: tuple[str, ...]

    def enum_for(self, method: str) -> str:
        """Enum value to write for our method (5.2+ keeps the names; its legacy mode is RANDOM_WALK_LEGACY)."""
        return method


def parse_version(text) -> tuple[int, int]:
    if isinstance(text, (tuple, list)):
        return int(text[0]), int(text[1])
    parts = str(text).strip().split(".")
    try:
        return int(parts[0]), int(parts[1] if len(parts) > 1 else 0)
    except ValueError:
        raise InputError(f"expected a version like 4.2 or 5.0, got {text!r}", where="--blender-version") from None


def semantics(version) -> Semantics:
    """Semantics of ``version`` (e.g. ``"5.0"`` or ``bpy.app.version``)."""
    v = parse_version(version)
    if v < MIN_VERSION:
        raise InputError(f"Blender {v[0]}.{v[1]} is older than the supported 4.2", where="--blender-version")
    if v > MAX_VERSION:
        raise InputError(f"Blender {v[0]}.{v[1]}: SSS semantics are known for 4.2–{MAX_VERSION[0]}.x only", where="--blender-version")
    notes = []
    if v < (4, 4):
        notes.append("Blender 4.2/4.3 turn SSS into diffuse for radii under a quarter pixel (small or distant objects)")
    if v < (5, 0):
        notes.append("before 5.0 every BSSRDF reached after a diffuse bounce becomes diffuse (indirect light is darker)")
    if v >= (5, 2):
        return Semantics(v, "mfp-vdh", tuple(notes + ["5.2+: the Random Walk's radius is the mean free path and its "
                                                      "Base Color uses the van de Hulst inversion"]))
    return Semantics(v, "legacy-4pi", tuple(notes))


# ----------------------------------------------------------------------------- Cycles' albedo maps
def _poly(coeffs, g):
    return sum(c * g**i for i, c in enumerate(coeffs))


def atan_fit_albedo(A: np.ndarray, g: float = 0.0) -> np.ndarray:
    """Single-scattering albedo Cycles 3.0–5.1 derive from Base Color A (``subsurface_random_walk_remap``)."""
    a = _poly([1.8260523782, -1.28451056436, -1.79904629312, 9.19393289202, -22.8215585862, 32.0234874259,
               -23.6264803333, 7.21067002658], g)
    b = 4.98511194385 + 0.127355959438 * math.exp(_poly([0, 31.1491581433, -201.847017512, 841.576016723,
                                                           -2018.09288505, 2731.71560286, -1935.41424244,
                                                           559.009054474], g))
    c = _poly([1.09686102424, -0.394704063468, 1.05258115941, -8.83963712726, 28.8643230661, -46.8802913581,
               38.5402837518, -12.7181042538], g)
    d = _poly([0.496310210422, 0.360146581622, -2.15139309747, 17.8896899217, -55.2984010333, 82.065982243,
               -58.5106008578, 15.8478295021], g)
    e = 4.23190299701 + 0.00310603949088 * math.exp(_poly([0, 76.7316253952, -594.356773233, 2448.8834203,
                                                             -5576.68528998, 7116.60171912, -4763.54467887,
                                                             1303.5318055], g))
    f = _poly([2.40602999408, -2.51814844609, 9.18494908356, -79.2191708682, 259.082868209, -403.613804597,
               302.85712436, -87.4370473567], g)
    A = np.clip(np.asarray(A, dtype=float), 0.0, 1.0)
    blend = A**0.25
    alpha = (1 - blend) * a * np.arctan(b * A) ** c + blend * d * np.arctan(e * A) ** f
    return np.clip(alpha, 0.0, 0.999999)


def van_de_hulst_color(alpha: np.ndarray, g: float = 0.0) -> np.ndarray:
    """Base Color that Blender 5.2's van de Hulst inversion maps to single-scattering albedo α."""
    s = np.sqrt((1 - np.asarray(alpha, dtype=float)) / (1 - g * np.asarray(alpha, dtype=float)))
    return (1 - s) * (1 - 0.139 * s) / (1 + 1.17 * s)


# ----------------------------------------------------------------------------- measured response
@dataclass
class Response:
    """Measured response of one method: totals T(A) and CDF C(a/r; A) on a grid (bilinear in A, ln a/r)."""

    method: str
    albedo: np.ndarray  # (nA,)
    a_over_r: np.ndarray  # (nr,)
    cdf: np.ndarray  # (nA, nr) energy within a/r, per unit entering flux
    total: np.ndarray  # (nA,)
    meta: dict

    def total_at(self, A) -> np.ndarray:
        return np.interp(A, self.albedo, self.total)

    @cached_property
    def _extended(self) -> tuple[np.ndarray, np.ndarray]:
        """The grid in ln a/r and the CDF rows, extended by 0 eight units below and the total one unit above."""
        xs = np.log(self.a_over_r)
        gx = np.concatenate([[xs[0] - 8.0], xs, [xs[-1] + 1.0]])
        return gx, np.concatenate([np.zeros((self.albedo.size, 1)), self.cdf, self.total[:, None]], axis=1)

    def cdf_at(self, A, a_over_r) -> np.ndarray:
        """C(a/r; A) for scalar A and an array of a/r of any shape (0 below the grid, the total above):
        :meth:`cdf_many`'s interpolant, the two albedo rows blended first (it is linear in them) and then one
        interpolation in ln a/r, which a radius scan at one Base Color needs."""
        gx, gy = self._extended
        i, t = self._bracket(float(A))
        i, t = int(i), float(t)
        row = (1 - t) * gy[i] + t * gy[i + 1]  # its last node is the blended total, what lies above the grid
        x = np.log(np.maximum(np.asarray(a_over_r, dtype=float), 1e-300))
        return np.interp(x, gx, row, left=0.0, right=float(row[-1]))

    def _bracket(self, A) -> tuple[np.ndarray, np.ndarray]:
        """(i, t): the measured Base Color at or below each A (clamped to the measured range; i ≤ n − 2) and the
        fraction t of the way to the next, the weights of the bilinear interpolant's two albedo rows."""
        A = np.clip(np.asarray(A, dtype=float), self.albedo[0], self.albedo[-1])
        i = np.clip(np.searchsorted(self.albedo, A) - 1, 0, self.albedo.size - 2)
        return i, (A - self.albedo[i]) / (self.albedo[i + 1] - self.albedo[i])

    def cdf_many(self, A: np.ndarray, a_over_r: np.ndarray) -> np.ndarray:
        """C(a/r; A) (M, P) for albedos A (M,) and a/r (M, P): bilinear in A and ln a/r, from 0 one unit of
        ln a/r below the grid (8 units) to the total one unit above it, 0 below and the total beyond."""
        return self._interpolate(A, a_over_r, slopes=False)[0]

    def cdf_with_slopes(self, A: np.ndarray, a_over_r: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(C, ∂C/∂A, ∂C/∂ln(a/r)), each (M, P), of :meth:`cdf_many`'s interpolant (one-sided at its nodes)."""
        return self._interpolate(A, a_over_r, slopes=True)

    def _interpolate(self, A: np.ndarray, a_over_r: np.ndarray, slopes: bool) -> tuple:
        """The bilinear interpolant of :meth:`cdf_many`, with its slopes only where asked (the fit's scans and
        final mixture need none)."""
        i, t = self._bracket(A)
        dA = (self.albedo[i + 1] - self.albedo[i])[:, None]
        t = t[:, None]
        gx, gy = self._extended
        x = np.log(np.maximum(np.asarray(a_over_r, dtype=float), 1e-300))
        j = np.clip(np.searchsorted(gx, x, side="right") - 1, 0, gx.size - 2)
        dx = gx[j + 1] - gx[j]
        u = (x - gx[j]) / dx
        below, above = x < gx[0], x > gx[-1]

        def row(ii: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
            y0, y1 = gy[ii[:, None], j], gy[ii[:, None], j + 1]
            value = np.where(below, 0.0, np.where(above, self.total[ii][:, None], y0 + u * (y1 - y0)))
            return value, (np.where(below | above, 0.0, (y1 - y0) / dx) if slopes else None)

        (v0, s0), (v1, s1) = row(i), row(i + 1)
        value = (1 - t) * v0 + t * v1
        if not slopes:
            return (value,)
        return value, (v1 - v0) / dA, (1 - t) * s0 + t * s1

    def total_slope(self, A) -> np.ndarray:
        """∂T/∂A of :meth:`total_at` (piecewise linear; the right segment at a node)."""
        A = np.clip(np.asarray(A, dtype=float), self.albedo[0], self.albedo[-1])
        i = np.clip(np.searchsorted(self.albedo, A, side="right") - 1, 0, self.albedo.size - 2)
        return (self.total[i + 1] - self.total[i]) / (self.albedo[i + 1] - self.albedo[i])

    def albedo_for_total(self, target: float) -> tuple[float, bool]:
        """Base Color whose rendered total is ``target``; (A, reachable)."""
        tot = np.maximum.accumulate(self.total)
        if target >= tot[-1]:
            return float(self.albedo[np.argmax(tot >= tot[-1] - 1e-12)]), target <= tot[-1] + 1e-3
        if target <= tot[0]:
            return float(self.albedo[0]), target >= tot[0] - 1e-3
        return float(np.interp(target, tot, self.albedo)), True


def measured_versions() -> dict[tuple[int, int], Path]:
    """The Blender versions whose Cycles response was measured (``scripts/version_matrix.py --calibrate``):
    ``data/cycles_calibration.json`` (pip bpy 5.0) and ``data/cycles_calibration_<major>.<minor>.json``."""
    out = {(5, 0): DATA}
    for p in DATA.parent.glob("cycles_calibration_*.json"):
        out[parse_version(p.stem.rsplit("_", 1)[1])] = p
    return dict(sorted(out.items()))


def calibration_for(sem: "Semantics") -> tuple[dict[str, Response], bool]:
    """The response table a bake for ``sem`` fits against: the one measured in the newest Blender not newer than
    ``sem.version`` that reads SSS values the same way (4.2–4.5: 4.2's; 5.0–5.1: 5.0's; 5.2+: 5.2's). ``native``:
    measured with ``sem``'s semantics, so the fitted values are written as they are; otherwise (no such table)
    the 4.2–5.1 table is used and :func:`to_version` converts."""
    same = [v for v in measured_versions() if v <= sem.version and semantics(v).name == sem.name]
    if same:
        return calibration(str(measured_versions()[max(same)])), True
    legacy = [v for v in measured_versions() if semantics(v).name == "legacy-4pi"]
    return calibration(str(measured_versions()[max(legacy)])), False


@lru_cache(maxsize=8)
def calibration(path: str = str(DATA)) -> dict[str, Response]:
    """A shipped calibration table (see ``scripts/calibrate_cycles.py``); default the 5.0 one."""
    p = Path(path)
    if not p.is_file():
        raise InputError("missing Cycles calibration table; run scripts/calibrate_cycles.py", where=str(p))
    data = json.loads(p.read_text())
    out = {}
    for method, d in data["methods"].items():
        out[method] = Response(method, np.array(d["albedo"]), np.array(d["a_over_r"]), np.array(d["cdf"]),
                               np.array(d["total"]), {k: v for k, v in data.items() if k != "methods"})
    return out


@dataclass(frozen=True)
class ViewResponse:
    """How much brighter Cycles' random walk renders seen ``angles_deg`` from the normal than along it, per method and
    normal-view total (``scripts/calibrate_view_angle.py``; a Lambertian surface renders the same at every angle)."""

    angles_deg: np.ndarray  # (nθ,)
    total_normal: dict[str, np.ndarray]  # method → (nA,) rendered total along the normal
    ratio: dict[str, np.ndarray]  # method → (nA, nθ)

    def ratio_at(self, method: str, total: float, angle_deg) -> np.ndarray:
        """Ratio for a normal-view ``total`` (clamped to the measured range) at ``angle_deg`` (≥ 85°: the 85° value)."""
        t, rows = self.total_normal[method], self.ratio[method]
        row = np.array([np.interp(float(total), t, rows[:, j]) for j in range(rows.shape[1])])
        return np.interp(angle_deg, self.angles_deg, row)

    def object_mean(self, method: str, total: float, n: int = 256) -> float:
        """The ratio averaged over a rounded object's projected area: ∫₀¹ ratio(arccos μ) 2μ dμ (each view cosine μ
        weighted by the area it covers in an orthographic view of a sphere)."""
        mu = (np.arange(n) + 0.5) / n
        return float(np.mean(self.ratio_at(method, total, np.degrees(np.arccos(mu))) * 2.0 * mu))


@lru_cache(maxsize=1)
def view_response(path: str = str(VIEW_DATA)) -> ViewResponse:
    """The shipped view-angle table (see ``scripts/calibrate_view_angle.py``)."""
    p = Path(path)
    if not p.is_file():
        raise InputError("missing Cycles view-angle table; run scripts/calibrate_view_angle.py", where=str(p))
    data = json.loads(p.read_text())
    methods = data["methods"]
    return ViewResponse(np.array(data["angles_deg"], float),
                        {m: np.array(d["total_normal"], float) for m, d in methods.items()},
                        {m: np.array(d["ratio"], float) for m, d in methods.items()})


def to_version(method: str, albedo: np.ndarray, radius_mm: np.ndarray, sem: Semantics, g: float = 0.0):
    """Convert values fitted with the 4.x calibration to what ``sem``'s Blender needs for the same walk."""
    if sem.name == "legacy-4pi" or method == "RANDOM_WALK_SKIN":
        return np.asarray(albedo, float), np.asarray(radius_mm, float)
    alpha = atan_fit_albedo(albedo, g)
    return van_de_hulst_color(alpha, g), np.asarray(radius_mm, float) / (4 * math.pi)
