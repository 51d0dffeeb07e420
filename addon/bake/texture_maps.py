"""Skin maps from an albedo texture: every texel inverted to the node group's Melanin and Hemoglobin maps.

The node group's map value m ∈ [0, 1] scales the preset's melanin as C_m = C_m0 · 2^{(m − ½)·2·span}
(:func:`.lookup.map_to_value`; ½ is the preset, 0 and 1 are ¼× and 4× at the default span of 2), and the
hemoglobin map does the same for C_h. The inversion:

1. a table of the skin's total reflectance (the default model, working-space RGB) on a
   :data:`TABLE_POINTS` × :data:`TABLE_POINTS` grid of map values (only the layer that changes is
   re-solved: ~45 ms a cell with the transport model);
2. bicubic interpolation of log RGB to a :data:`FINE_POINTS`² grid, converted to CIELAB;
3. each distinct texel colour → the nearest grid colour in CIELAB (a k-d tree), vectorised;
4. CIEDE2000 between the texel and the skin it was given, per texel. A texel farther than
   ``reach_delta_e`` from every table colour is "out of reach": it still gets the nearest values.

Texel colours: 8/16-bit files are sRGB-encoded unless their metadata says linear; float files (EXR, HDR)
are linear. The albedo is read as total diffuse reflectance (the colour the bake targets).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError, check_output_dir
from ..physics.models import BEST_MODEL
from ..skin.colour_pipeline import colour_module, rgb_to_lab, working_space_name
from ..skin.parameters import SkinParameters
from ..skin.spectral_profile import ColourSettings, skin_total_rgb
from .lookup import DEFAULT_SPAN, map_to_value

TABLE_POINTS = 9
FINE_POINTS = 257
DEFAULT_REACH_DELTA_E = 2.0
#: Quantisation of texel values before de-duplication (14 bits: 8-bit sRGB values stay distinct).
_LEVELS = 16383
COLORSPACES = ("auto", "srgb", "linear")


@dataclass
class SkinTable:
    """Total reflectance of the skin over the two map values."""

    base: SkinParameters
    span: float
    map_values: np.ndarray  # (P,)
    rgb: np.ndarray  # (P, P, 3): [melanin map, hemoglobin map]
    settings: ColourSettings
    model: str
    seconds: float

    def params_at(self, m: float, h: float) -> SkinParameters:
        return params_at(self.base, m, h, self.span)


def params_at(base: SkinParameters, m: float, h: float, span: float = DEFAULT_SPAN) -> SkinParameters:
    """The skin the node group renders for melanin map ``m`` and hemoglobin map ``h``."""
    return base.replace(melanin=float(map_to_value(base.melanin, m, span, "melanin")),
                        hemoglobin=float(map_to_value(base.hemoglobin, h, span, "hemoglobin")))


def skin_table(base: SkinParameters, settings: ColourSettings | None = None, model: str = BEST_MODEL,
               span: float = DEFAULT_SPAN, points: int = TABLE_POINTS, roughness: float = 0.0) -> SkinTable:
    """Tabulate the skin's RGB total reflectance (under a surface of GGX ``roughness``) over both map values."""
    if base.melanin <= 0 or base.hemoglobin <= 0:
        raise InputError("the maps scale the preset's melanin and hemoglobin, which must be > 0", where="--preset")
    settings = settings or ColourSettings()
    t0 = time.perf_counter()
    xs = np.linspace(0.0, 1.0, points)
    rgb = np.array([[skin_total_rgb(params_at(base, m, h, span), settings, model=model, roughness=roughness)
                     for h in xs] for m in xs])
    return SkinTable(base, span, xs, rgb, settings, model, time.perf_counter() - t0)


def fine_grid(table: SkinTable, points: int = FINE_POINTS) -> tuple[np.ndarray, np.ndarray]:
    """(map values (F,), CIELAB (F, F, 3)) by bicubic interpolation of log RGB over the table."""
    from scipy.interpolate import RectBivariateSpline

    xs = np.linspace(0.0, 1.0, points)
    k = min(3, table.map_values.size - 1)
    logs = np.log(np.maximum(table.rgb, 1e-6))
    rgb = np.stack([np.exp(RectBivariateSpline(table.map_values, table.map_values, logs[..., c], kx=k, ky=k)(xs, xs))
                    for c in range(3)], axis=-1)
    return xs, rgb_to_lab(rgb, table.settings.working_space, table.settings.illuminant)


@dataclass
class MapResult:
    melanin_map: np.ndarray  # (H, W) float32 in [0, 1]
    hemoglobin_map: np.ndarray
    delta_e: dict  # CIEDE2000 of the reconstruction over texels: median, p95, max
    out_of_reach: float  # share of texels farther than reach_delta_e
    reach_delta_e: float
    distinct_colours: int
    seconds: float

    def summary(self) -> dict:
        return {"texels": int(self.melanin_map.size), "distinct_colours": self.distinct_colours,
                "delta_e_median": self.delta_e["median"], "delta_e_p95": self.delta_e["p95"],
                "delta_e_max": self.delta_e["max"], "out_of_reach": self.out_of_reach,
                "reach_delta_e": self.reach_delta_e, "seconds": self.seconds}


def invert_texels(rgb: np.ndarray, table: SkinTable, texel_space: str | None = None,
                  reach_delta_e: float = DEFAULT_REACH_DELTA_E, srgb_encoded: bool = False) -> MapResult:
    """Map values of every texel of an RGB image (H, W, 3) in ``texel_space`` (default: the table's), linear
    or (``srgb_encoded``) with the sRGB transfer function, decoded per distinct colour."""
    from scipy.spatial import cKDTree

    t0 = time.perf_counter()
    img = np.asarray(rgb, dtype=float)
    if img.ndim != 3 or img.shape[2] != 3:
        raise InputError(f"expected an RGB image, got shape {img.shape}", where="--albedo")
    if not np.all(np.isfinite(img)):
        raise InputError("the texture has NaN or infinite texels", where="--albedo")
    h, w, _ = img.shape
    q = np.rint(np.clip(img.reshape(-1, 3), 0.0, 1.0) * _LEVELS).astype(np.int64)
    packed = (q[:, 0] << 28) | (q[:, 1] << 14) | q[:, 2]
    uniq, inverse = np.unique(packed, return_inverse=True)
    colours = np.stack([(uniq >> 28) & _LEVELS, (uniq >> 14) & _LEVELS, uniq & _LEVELS], axis=1) / _LEVELS
    if srgb_encoded:
        colours = srgb_to_linear(colours)
    space = working_space_name(texel_space or table.settings.working_space)
    lab = rgb_to_lab(colours, space, table.settings.illuminant)
    xs, fine_lab = fine_grid(table)
    flat = fine_lab.reshape(-1, 3)
    _, idx = cKDTree(flat).query(lab)
    de = colour_module().delta_E(lab, flat[idx], method="CIE 2000")
    mi, hi = np.unravel_index(idx, fine_lab.shape[:2])
    far = de > reach_delta_e
    counts = np.bincount(inverse.ravel(), minlength=uniq.size)  # texels per distinct colour
    order = np.argsort(de)
    cum = np.cumsum(counts[order])
    quantile = lambda f: float(de[order][np.searchsorted(cum, f * cum[-1])])  # noqa: E731 - texel-weighted
    return MapResult(xs[mi][inverse].reshape(h, w).astype(np.float32),
                     xs[hi][inverse].reshape(h, w).astype(np.float32),
                     {"median": quantile(0.5), "p95": quantile(0.95), "max": float(de.max())},
                     float(counts[far].sum() / counts.sum()), reach_delta_e, int(uniq.size),
                     time.perf_counter() - t0)


# ----------------------------------------------------------------------------- image files
def _is_linear(spec, colorspace: str) -> bool:
    if colorspace != "auto":
        return colorspace == "linear"
    named = str(spec.getattribute("oiio:ColorSpace") or "").lower()
    if named:
        return "lin" in named or named in ("scene_linear", "acescg", "aces2065-1")
    return spec.format.basetype in (_oiio().FLOAT, _oiio().HALF, _oiio().DOUBLE)


def _oiio():
    import OpenImageIO as oiio

    return oiio


def srgb_to_linear(v: np.ndarray) -> np.ndarray:
    """IEC 61966-2-1 decoding (colour-science's implementation)."""
    return colour_module().models.eotf_sRGB(v)


def read_albedo(path: str | Path, colorspace: str = "auto") -> tuple[np.ndarray, bool]:
    """(RGB (H, W, 3) as stored, whether it is linear; otherwise it is sRGB-encoded)."""
    if colorspace not in COLORSPACES:
        raise InputError(f"must be one of {', '.join(COLORSPACES)}, got {colorspace!r}", where="--colorspace")
    oiio = _oiio()
    p = Path(path)
    if not p.is_file():
        raise InputError("no such file", where=str(p))
    inp = oiio.ImageInput.open(str(p))
    if inp is None:
        raise InputError(f"cannot read the image: {oiio.geterror()}", where=str(p))
    try:
        spec = inp.spec()
        if spec.nchannels < 3:
            raise InputError(f"needs 3 colour channels, the file has {spec.nchannels}", where=str(p))
        px = np.asarray(inp.read_image(0, 0, 0, 3, format="float"), dtype=float)
        linear = _is_linear(spec, colorspace)
    finally:
        inp.close()
    return px.reshape(spec.height, spec.width, 3), linear


def write_map(path: Path, values: np.ndarray) -> None:
    """One-channel float EXR (Non-Color data)."""
    oiio = _oiio()
    h, w = values.shape
    spec = oiio.ImageSpec(w, h, 1, "half")
    spec.channelnames = ("Y",)
    spec.attribute("compression", "zip")
    buf = oiio.ImageBuf(spec)
    buf.set_pixels(oiio.ROI(0, w, 0, h, 0, 1, 0, 1), values.astype(np.float32).reshape(h, w, 1))
    if not buf.write(str(path)):
        raise InputError(f"cannot write: {buf.geterror()}", where=str(path))


def albedo_to_maps(albedo: str | Path, out: str | Path, base: SkinParameters, settings: ColourSettings | None = None,
                   model: str = BEST_MODEL, colorspace: str = "auto",
                   reach_delta_e: float = DEFAULT_REACH_DELTA_E, roughness: float = 0.0) -> dict:
    """Read ``albedo``, invert it, write ``melanin.exr`` and ``hemoglobin.exr`` into ``out``; the report.
    ``roughness``: the skin surface's (the albedo is the skin's total reflectance under it)."""
    if not (reach_delta_e > 0 and math.isfinite(reach_delta_e)):
        raise InputError(f"must be a finite number > 0, got {reach_delta_e!r}", where="--reach-delta-e")
    t0 = time.perf_counter()
    rgb, linear = read_albedo(albedo, colorspace)
    d = check_output_dir(out, where=f"--out {out}")
    table = skin_table(base, settings, model, roughness=roughness)
    texel_space = None if linear else "Linear Rec.709"  # sRGB files carry Rec.709 primaries
    result = invert_texels(rgb, table, texel_space, reach_delta_e, srgb_encoded=not linear)
    paths = {"melanin_map": d / "melanin.exr", "hemoglobin_map": d / "hemoglobin.exr"}
    write_map(paths["melanin_map"], result.melanin_map)
    write_map(paths["hemoglobin_map"], result.hemoglobin_map)
    return {**{k: str(v) for k, v in paths.items()}, "width": int(rgb.shape[1]), "height": int(rgb.shape[0]),
            "input_linear": linear, **result.summary(), "table_seconds": table.seconds,
            "seconds": time.perf_counter() - t0, "model": model, "span": table.span,
            "working_space": table.settings.working_space,
            "map_meaning": f"Non-Color; value v scales the preset's melanin / hemoglobin by 2^((v - 0.5) * 2 * "
                           f"{table.span:g}): 0.5 = the preset, 0 = {2 ** -table.span:g}x, 1 = {2 ** table.span:g}x"}
