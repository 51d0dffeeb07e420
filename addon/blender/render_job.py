"""The main job: headless comparison renders of one skin under five models, with metrics and a report.

Models (identical scene, lights, camera, samples and seed):

1. ``brdf`` — no subsurface scattering: a diffuse surface with the same total reflectance;
2. ``dipole`` — the stack replaced by one semi-infinite layer (σa, σs′ thickness-averaged over the top
   1 mm, :func:`addon.physics.layers.homogeneous_equivalent`), its dipole profile baked to Cycles;
3. ``multipole`` — the product's bake: the layered profile (the default model, ``transport``; ``--bake-model``)
   baked to Cycles (the key keeps its historical name);
4. ``reference`` — ground truth: path-traced layered volumes (epidermis shell over dermis, the preset's g) under
   a dielectric surface of the skin's index, per-band coefficients (:func:`.render_scene.layered_reference`);
5. ``default`` — what a user gets by hand: Random Walk (Skin), Blender's default radius, same colour.

Every model renders the same skin at every quality (air above a dielectric surface, the same specular layer);
the quality changes resolution and samples only. The reference renders as two half-sample seeds, whose spread
is the noise floor reported beside every ΔE2000; region means (lit skin, terminator, backlit ear), two close-ups
(the ear's rim, the head's terminator) and the shadow-edge anchor (:mod:`.edge_anchor`, exact against the Monte
Carlo) are where the models separate above that floor (issue #14).

Outputs in the folder: ``<model>.exr`` (scene-linear), ``<model>.png`` (AgX view transform), the same with the
``closeup_`` and ``terminator_`` prefixes, the reference's halves, ``diff_*.png`` (false-colour ΔE2000 against the
reference, 0–10), ``contact_sheet*.png``, ``edge.png``, ``profile.png``, ``metrics.json`` and ``report.md``. Image
I/O, compositing and text with OpenImageIO, ΔE with colour-science.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

from ..errors import InputError, check_output_dir
from .image_io import read_image as _read
from .image_io import write_exr
from .image_io import write_png as _write_png

#: What ``render`` draws unless ``--models`` says otherwise; ``eevee`` (the product's bake rendered in EEVEE, from
#: the same material's EEVEE output) is on request: a CPU EEVEE frame costs its shader compilation (~20 s).
DEFAULT_MODELS = ("brdf", "dipole", "multipole", "reference", "default")
MODELS = DEFAULT_MODELS + ("eevee",)
LABELS = {
    "brdf": "(1) BRDF only",
    "dipole": "(2) dipole bake",
    "multipole": "(3) product bake",
    "reference": "(4) layered volumes (reference)",
    "default": "(5) Random Walk (Skin), default radius",
    "eevee": "(6) product bake in EEVEE",
}
#: Quality changes resolution and samples only: every quality renders the preset's own physics (its g, its index
#: with a dielectric surface, the same specular layer on every model).
#: The draft fits 2 minutes on 2 cores: the reference's g = 0.8 walks behind a dielectric cost ~2 s per 1000 pixels
#: at 64 samples here. The edge's middle 32 columns (±1.05 mm) get a strip of rows of their own: there a bin holds
#: one or two columns, so 8 + 48 rows instead of 12 took fitzpatrick_iii's render noise from 1.1 to 0.6 % of the
#: lit level for ~20 % more edge render time (far out, a bin averages dozens of columns).
QUALITY = {"draft": {"resolution": (192, 120), "samples": 32, "reference_samples": 48, "closeup": (64, 40),
                     "edge_samples": 512, "edge_rows": 8, "edge_strip": (32, 48), "edge_photons": 60_000},
           "final": {"resolution": (480, 300), "samples": 128, "reference_samples": 192, "closeup": (160, 100),
                     "edge_samples": 2048, "edge_rows": 24, "edge_strip": (32, 128),
                     "edge_photons": 1_000_000}}


def check_seed(seed) -> int:
    """A render seed: an integer in [0, 2^31) (Cycles' seed is a 32-bit int; the reference uses seed + 1)."""
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < 2**31 - 1:
        raise InputError(f"seed must be an integer in [0, 2^31 - 1), got {seed!r}", where="--seed")
    return seed


def parse_models(text: str | None) -> list[str]:
    models = [m.strip() for m in (text or ",".join(DEFAULT_MODELS)).split(",") if m.strip()]
    bad = [m for m in models if m not in MODELS]
    if bad or not models:
        raise InputError(f"unknown model(s) {bad}; choose from {', '.join(MODELS)}", where="--models")
    return models


def band_coefficients(params, weights_lam: np.ndarray, rgb_total: np.ndarray, r_lam: np.ndarray) -> dict:
    """Per RGB band, the layer coefficients at the wavelength of that band whose total reflectance equals
    the band's RGB total (so the 3-band reference reflects what the spectral pipeline predicts)."""
    from ..skin.parameters import skin_stack

    bands = {"R": (570.0, 700.0), "G": (490.0, 590.0), "B": (420.0, 510.0)}
    lam_fine = np.arange(400.0, 701.0, 1.0)
    r_fine = np.interp(lam_fine, weights_lam, r_lam)
    chosen = []
    for c, (lo, hi) in enumerate(bands.values()):
        sel = (lam_fine >= lo) & (lam_fine <= hi)
        i = int(np.argmin(np.abs(r_fine[sel] - rgb_total[c])))
        chosen.append(float(lam_fine[sel][i]))
    st = skin_stack(params, chosen)
    out = {"wavelengths_nm": chosen}
    for layer, key in zip(st.layers, ("epidermis", "dermis")):
        out[key] = {"sigma_a": layer.sigma_a.tolist(), "sigma_s_reduced": layer.sigma_s_reduced.tolist()}
    return out


@contextlib.contextmanager
def stdout_to_stderr():
    """Send Blender's C-level render log (it prints to fd 1) to stderr, so ``--json`` stdout stays clean."""
    sys.stdout.flush()
    saved = os.dup(1)
    try:
        os.dup2(2, 1)
        yield
    finally:
        sys.stdout.flush()
        os.dup2(saved, 1)
        os.close(saved)


class Progress:
    def __init__(self, total: int, quiet: bool = False):
        self.total, self.done, self.t0, self.quiet = total, 0, time.time(), quiet

    def step(self, what: str) -> None:
        self.done += 1
        el = time.time() - self.t0
        eta = el / self.done * (self.total - self.done)
        if not self.quiet:
            print(f"[{self.done}/{self.total}] {what} — {el:.0f} s elapsed, ETA {eta:.0f} s", file=sys.stderr,
                  flush=True)


def _render_model(sc, model: str, out: Path, prefix: str, n_samples: int, seed: int) -> None:
    """``<prefix><model>.exr/.png``; the reference as two half-sample renders with their own seeds (their spread is
    its noise floor) and their mean."""
    exr, png = out / f"{prefix}{model}.exr", out / f"{prefix}{model}.png"
    if model != "reference":
        _save_frame(sc, exr, png)
        return
    halves = []
    for k, half in enumerate(("a", "b")):
        sc.cycles.samples, sc.cycles.seed = max(1, n_samples // 2), seed + 1 + k
        halves.append(out / f"{prefix}reference_half_{half}.exr")
        _save_frame(sc, halves[-1], None)
    write_exr(exr, 0.5 * (_read(halves[0]) + _read(halves[1])))
    _save_png_of(sc, exr, png)


#: Rec. 709 luminance weights of the exposure rule.
LUMINANCE = np.array([0.2126, 0.7152, 0.0722])


def exposure_scale(ref: np.ndarray, mask: np.ndarray) -> float:
    """The one exposure every image of a comparison gets: the reference's 99th-percentile luminance in ``mask`` → 1."""
    lum = ref[..., :3] @ LUMINANCE
    return 1.0 / max(float(np.percentile(lum[mask], 99)), 1e-6) if mask.any() else 1.0


def pixel_stats(de: np.ndarray, mask: np.ndarray) -> tuple[float | None, float | None]:
    """(mean, 95th percentile) of a ΔE map over ``mask``; None for an empty mask."""
    vals = de[mask]
    return (float(vals.mean()), float(np.percentile(vals, 95))) if vals.size else (None, None)


def region_floor(half_a: np.ndarray, half_b: np.ndarray, mask: np.ndarray, scale: float, working_space: str):
    """Half the region ΔE2000 between the reference's two halves (the expected error of their mean); None if empty."""
    de = region_delta_e(half_a, half_b, mask, scale, working_space)
    return None if de is None else de / 2


def closeup_metrics(out: Path, models: list[str], working_space: str, mm_per_pixel: float,
                    prefix: str = "closeup_") -> dict:
    """dE2000 of each model's close-up against the reference's, per pixel (mean, p95) and of the mean colour of all
    the skin in frame, beside the floor from the reference's two halves; one exposure scale (the reference's)."""
    ref = _read(out / f"{prefix}reference.exr")
    a, b = _read(out / f"{prefix}reference_half_a.exr"), _read(out / f"{prefix}reference_half_b.exr")
    alpha = ref[..., 3] if ref.shape[2] > 3 else np.ones(ref.shape[:2])
    skin = alpha > 0.99
    scale = exposure_scale(ref, skin)
    res = {"resolution": [int(ref.shape[1]), int(ref.shape[0])], "mm_per_pixel": mm_per_pixel,
           "skin_pixels": int(skin.sum()), "exposure_scale": scale,
           "noise_floor": {"delta_e_mean": pixel_stats(0.5 * delta_e_map(a, b, skin, scale, working_space), skin)[0],
                           "skin_mean": region_floor(a, b, skin, scale, working_space)},
           "models": {}}
    for m in models:
        if m == "reference":
            continue
        img = _read(out / f"{prefix}{m}.exr")
        de = delta_e_map(img, ref, skin, scale, working_space)
        mean, p95 = pixel_stats(de, skin)
        res["models"][m] = {"delta_e_mean": mean, "delta_e_p95": p95,
                            "skin_mean": region_delta_e(img, ref, skin, scale, working_space)}
        _write_png(out / f"diff_{prefix}{m}.png", false_colour(de, skin))
    if "eevee" in res["models"] and "multipole" in res["models"]:
        img, cyc = _read(out / f"{prefix}eevee.exr"), _read(out / f"{prefix}multipole.exr")
        res["models"]["eevee"]["vs_cycles_bake"] = {
            "delta_e_mean": pixel_stats(delta_e_map(img, cyc, skin, scale, working_space), skin)[0],
            "skin_mean": region_delta_e(img, cyc, skin, scale, working_space)}
    return res


def _save_frame(sc, exr: Path, png: Path | None) -> None:
    """Render the scene; write the scene-linear EXR and (optionally) the view-transformed PNG."""
    import bpy

    bpy.ops.render.render(write_still=False)
    img = bpy.data.images["Render Result"]
    sc.render.image_settings.file_format = "OPEN_EXR"
    sc.render.image_settings.color_depth = "32"
    img.save_render(str(exr), scene=sc)
    if png is not None:
        sc.render.image_settings.file_format = "PNG"
        sc.render.image_settings.color_depth = "8"
        img.save_render(str(png), scene=sc)


def _save_png_of(sc, exr: Path, png: Path) -> None:
    """The PNG of a scene-linear EXR through the scene's view transform (as a render would be saved)."""
    import bpy

    img = bpy.data.images.load(str(exr))
    sc.render.image_settings.file_format = "PNG"
    sc.render.image_settings.color_depth = "8"
    img.save_render(str(png), scene=sc)
    bpy.data.images.remove(img)


#: Box blur (pixels) applied to both images inside the mask before ΔE, so Monte Carlo noise of a
#: low-sample reference does not dominate the colour difference.
BLUR_PX = 5


def masked_blur(img: np.ndarray, mask: np.ndarray, size: int = BLUR_PX) -> np.ndarray:
    """Normalised box blur of the RGB channels over the masked pixels only."""
    from scipy.ndimage import uniform_filter

    m = mask.astype(float)
    den = uniform_filter(m, size)
    out = np.zeros(img.shape[:2] + (3,))
    for c in range(3):
        out[..., c] = np.divide(uniform_filter(img[..., c] * m, size), den, out=np.zeros_like(den), where=den > 0)
    return out


def delta_e_map(img: np.ndarray, ref: np.ndarray, mask: np.ndarray, scale: float, working_space: str) -> np.ndarray:
    """Per-pixel ΔE2000 (img vs ref) on the masked pixels, after one common exposure scale and a masked blur."""
    from ..skin.colour_pipeline import delta_e2000

    a, b = masked_blur(img, mask), masked_blur(ref, mask)
    out = np.zeros(mask.shape)
    out[mask] = delta_e2000(np.clip(a[mask] * scale, 0, None), np.clip(b[mask] * scale, 0, None), working_space)
    return out


def sheet_footer(metrics: dict, models: list[str]) -> list[str]:
    """The contact sheet's text: the reference's noise floor, each model's region dE2000, the edge anchor."""
    lines = []
    nf = metrics.get("noise_floor", {})
    if nf.get("delta_e_mean") is not None:
        lines.append(f"reference noise floor: per-pixel dE2000 mean {nf['delta_e_mean']:.2f} (p95 {nf['delta_e_p95']:.2f}); "
                     "region means: " + ", ".join(f"{k} {v['noise_floor']:.2f}" for k, v in
                                                   metrics.get("regions", {}).items()
                                                   if v.get("noise_floor") is not None))
    edge = metrics.get("edge", {}).get("models", {})
    for m in models:
        d = metrics["models"].get(m, {})
        parts = [f"{k} {v:.2f}" for k, v in d.get("regions", {}).items() if v is not None]
        if m in edge:
            parts.append(f"shadow edge {100 * edge[m]['worst']:.1f} % of lit")
        if parts:
            lines.append(f"{LABELS[m]}: region dE2000 " + ", ".join(parts))
    vs = metrics["models"].get("eevee", {}).get("vs_cycles_bake")
    if vs and vs["delta_e_mean"] is not None:
        lines.append(f"{LABELS['eevee']} vs (3) in Cycles: per-pixel dE2000 {vs['delta_e_mean']:.2f}; region "
                     + ", ".join(f"{k} {v:.2f}" for k, v in vs["regions"].items() if v is not None))
    return lines


def region_delta_e(img: np.ndarray, ref: np.ndarray, mask: np.ndarray, scale: float, working_space: str):
    """ΔE2000 between the mean colours of a region (where per-pixel noise averages out); None if it is empty."""
    from ..skin.colour_pipeline import delta_e2000

    if not mask.any():
        return None
    a = np.clip(img[..., :3][mask].mean(axis=0) * scale, 0, None)
    b = np.clip(ref[..., :3][mask].mean(axis=0) * scale, 0, None)
    return float(delta_e2000(a, b, working_space))


def rank_models(metrics: dict) -> dict:
    """Does the product's bake beat BRDF only and the default Random Walk (Skin) by 2× where subsurface light shows
    (issue #14: the terminator band and the shadow edge; also lit skin and the backlit ear), and by more than twice
    the noise floor (region ΔE2000 of the frames; the edge anchor's max difference, fractions of the lit level)?"""
    out = {}
    models = metrics["models"]
    for region in ("terminator", "shadow edge", "lit skin", "backlit ear"):
        where = "frame region means"
        close = metrics.get({"terminator": "closeup_terminator", "backlit ear": "closeup"}.get(region, ""), {})
        if region == "shadow edge":
            edge = metrics.get("edge", {}).get("models", {})
            err = {m: edge[m]["worst"] for m in ("multipole", "brdf", "default") if m in edge}
            floor = max((max(edge[m]["noise_fraction"]) for m in err), default=None)
            where = "edge anchor, max difference as a fraction of the lit level"
        elif close:  # where the mean free path spans pixels
            err = {m: close["models"][m]["skin_mean"] for m in ("multipole", "brdf", "default")
                   if m in close["models"] and close["models"][m]["skin_mean"] is not None}
            floor = close["noise_floor"]["skin_mean"]
            where = "close-up, ΔE2000 of the skin's mean colour"
        else:
            err = {m: models[m].get("regions", {}).get(region) for m in ("multipole", "brdf", "default")
                   if m in models}
            err = {m: v for m, v in err.items() if v is not None}
            floor = metrics.get("regions", {}).get(region, {}).get("noise_floor")
        if "multipole" not in err or len(err) < 2:
            continue
        others = {m: v for m, v in err.items() if m != "multipole"}
        out[region] = {"product": err["multipole"], **others, "noise_floor": floor, "measured_on": where,
                       "product_at_most_half": all(err["multipole"] <= 0.5 * v for v in others.values()),
                       "margin_above_noise": floor is not None and all(v - err["multipole"] > 2 * floor
                                                                       for v in others.values())}
    return out


def false_colour(de: np.ndarray, mask: np.ndarray, vmax: float = 10.0) -> np.ndarray:
    """ΔE → inferno-like colours (OpenImageIO's colour map), black outside the mask."""
    import OpenImageIO as oiio

    h, w = de.shape
    src = oiio.ImageBuf(oiio.ImageSpec(w, h, 1, "float"))
    src.set_pixels(oiio.ROI(0, w, 0, h, 0, 1, 0, 1), (np.clip(de / vmax, 0, 1)[..., None]).astype(np.float32))
    dst = oiio.ImageBufAlgo.color_map(src, -1, "inferno")
    rgb = np.asarray(dst.get_pixels(oiio.FLOAT), dtype=float).reshape(h, w, 3)
    rgb[~mask] = 0.0
    return rgb


def contact_sheet(tiles: list[tuple[str, Path]], out: Path, cols: int = 3, footer: list[str] | None = None,
                  vmax: float = 10.0) -> None:
    """Labelled grid of PNGs (OpenImageIO paste + render_text), then a colour bar of the dE maps (0 to ``vmax``) and
    the ``footer`` lines (the noise floor). Labels are ASCII: the default font has no Greek letters."""
    import OpenImageIO as oiio

    bufs = [(label, oiio.ImageBuf(str(p))) for label, p in tiles]
    w0 = max(b.spec().width for _, b in bufs)
    f = max(1, math.ceil(320 / w0))  # small (draft) frames are enlarged so labels and text fit
    if f > 1:
        bufs = [(label, oiio.ImageBufAlgo.resize(b, "box", roi=oiio.ROI(0, b.spec().width * f, 0,
                                                                        b.spec().height * f, 0, 1, 0, 3)))
                for label, b in bufs]
    w = max(b.spec().width for _, b in bufs)
    h = max(b.spec().height for _, b in bufs)
    pad, line = 22, 16
    rows = math.ceil(len(bufs) / cols)
    footer = footer or []
    bar_h = 46
    width = max(cols * w, 480)
    height = rows * (h + pad) + bar_h + line * len(footer) + 8
    sheet = oiio.ImageBuf(oiio.ImageSpec(width, height, 3, "uint8"))
    oiio.ImageBufAlgo.fill(sheet, [0.08, 0.08, 0.08])
    for i, (label, b) in enumerate(bufs):
        x, y = (i % cols) * w, (i // cols) * (h + pad)
        rgb = oiio.ImageBufAlgo.channels(b, (0, 1, 2))
        oiio.ImageBufAlgo.paste(sheet, x, y + pad, 0, 0, rgb)
        oiio.ImageBufAlgo.render_text(sheet, x + 4, y + 16, label, 13, "", [1, 1, 1])
    y0 = rows * (h + pad) + 6
    bar_w = width - 120
    ramp = np.tile(np.linspace(0.0, vmax, bar_w), (12, 1))
    bar = false_colour(ramp, np.ones(ramp.shape, bool), vmax)
    bar_buf = oiio.ImageBuf(oiio.ImageSpec(bar_w, 12, 3, "float"))
    bar_buf.set_pixels(oiio.ROI(0, bar_w, 0, 12, 0, 1, 0, 3), bar.astype(np.float32))
    oiio.ImageBufAlgo.paste(sheet, 60, y0 + 14, 0, 0, bar_buf)
    oiio.ImageBufAlgo.render_text(sheet, 4, y0 + 10, "dE2000 maps:", 12, "", [1, 1, 1])
    for k in range(int(vmax) // 2 + 1):
        v = 2.0 * k
        oiio.ImageBufAlgo.render_text(sheet, 60 + int(v / vmax * (bar_w - 1)) - 4, y0 + 40, f"{v:g}", 12, "",
                                      [1, 1, 1])
    for j, text in enumerate(footer):
        oiio.ImageBufAlgo.render_text(sheet, 4, y0 + bar_h + 8 + j * line, text, 13, "", [0.9, 0.9, 0.9])
    if not sheet.write(str(out)):
        raise OSError(f"cannot write {out}: {sheet.geterror()}")


def profile_plot(path: Path, targets: dict, title: str) -> None:
    """log R(r) per channel for the baked targets (matplotlib, optional)."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return
    fig, ax = plt.subplots(figsize=(6, 4))
    styles = {"multipole": "-", "dipole": "--"}
    for name, prof in targets.items():
        for c, col in enumerate(("tab:red", "tab:green", "tab:blue")):
            keep = prof.r_mm > 0
            ax.loglog(prof.r_mm[keep], np.maximum(prof.R[c][keep], 1e-12), styles.get(name, ":"), color=col,
                      label=f"{name} {'RGB'[c]}")
    ax.set_xlabel("r (mm)")
    ax.set_ylabel("R(r) (1/mm²)")
    ax.set_title(title)
    ax.set_ylim(bottom=1e-6)
    ax.legend(fontsize=7, ncol=2)
    ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.canvas.draw()
    rgba = np.asarray(fig.canvas.buffer_rgba(), dtype=np.float32) / 255.0  # written with OpenImageIO below
    plt.close(fig)
    _write_png(path, rgba[..., :3])


def run(params, preset_name: str | None, out_dir, models, resolution=None, samples=None, seed: int = 0,
        quality: str = "draft", scene_file: str | None = None, object_name: str | None = None,
        working_space: str = "Linear Rec.709", quiet: bool = False, roughness: float = 0.4,
        bake_model: str | None = None, edge: bool = True) -> dict:
    """Render ``models`` for skin ``params`` into ``out_dir``; returns the metrics dictionary. ``roughness``: the
    surface of every model; ``bake_model``: the profile model of the product's bake (default the best); ``edge``:
    also the shadow-edge anchor (:mod:`.edge_anchor`) for the models it covers."""
    if quality not in QUALITY:
        raise InputError(f"unknown quality {quality!r}; choose draft or final", where="--quality")
    q = QUALITY[quality]
    resolution = tuple(resolution or q["resolution"])
    if len(resolution) != 2 or min(resolution) < 8 or max(resolution) > 8192:
        raise InputError(f"resolution must be two integers in 8–8192, got {resolution}", where="--resolution")
    samples = q["samples"] if samples is None else samples
    if isinstance(samples, bool) or not isinstance(samples, int) or not 1 <= samples <= 1_000_000:
        raise InputError(f"samples must be an integer in 1–1000000, got {samples!r}", where="--samples")
    check_seed(seed)
    if isinstance(roughness, bool) or not (isinstance(roughness, (int, float)) and 0.0 <= roughness <= 1.0):
        raise InputError(f"must be in 0–1, got {roughness!r}", where="--roughness")
    if bake_model is not None:
        from ..physics.models import get_model

        try:  # an unknown name is refused here, before --out exists
            get_model(bake_model)
        except InputError as exc:
            raise InputError(str(exc), where="--bake-model") from None
    if scene_file is not None:
        if not Path(scene_file).is_file():
            raise InputError("no such file", where=f"--scene {scene_file}")
        if not object_name:
            raise InputError("--scene needs --object NAME", where="--object")
    elif object_name:
        raise InputError("--object applies to --scene only", where="--object")
    out = check_output_dir(out_dir, where=f"--out {out_dir}")  # created only once every other input is valid
    import bpy

    from ..bake.bake import bake
    from ..physics.layers import homogeneous_equivalent
    from ..physics.models import BEST_MODEL
    from ..physics.profile import total_reflectance
    from ..skin.parameters import skin_stack
    from ..skin.spectral_profile import ColourSettings, weights_for
    from . import render_scene as S

    if scene_file is not None:
        with stdout_to_stderr():
            bpy.ops.wm.open_mainfile(filepath=str(scene_file))
        if object_name not in bpy.data.objects:
            raise InputError(f"no object named {object_name!r} in {scene_file}", where="--object")
    t_start = time.time()
    from .edge_anchor import EDGE_MODELS

    import importlib.util

    edge_models = [m for m in models if m in EDGE_MODELS] if edge else []
    edge_skipped = None
    if edge_models and importlib.util.find_spec("numba") is None:  # Blender's Python: no Monte Carlo reference
        edge_models, edge_skipped = [], "the shadow-edge anchor needs the Monte Carlo reference (numba)"
    steps = Progress(len(models) + 2 + bool(edge_models), quiet)
    skin_params = params  # the preset's own physics (g included) for the edge anchor
    g_ref = params.anisotropy  # the preset's own, for the reference and the bakes alike
    settings = ColourSettings(working_space=working_space)
    lam = settings.wavelengths()
    # air above a dielectric skin surface for every model, like the path-traced reference
    spectral = skin_stack(params, lam, roughness=roughness)  # the light leaves through the rough surface
    bake_model = bake_model or BEST_MODEL
    r_lam = total_reflectance(spectral, bake_model)
    rgb_total = weights_for(lam, settings) @ r_lam
    bakes, targets = {}, {}
    if "multipole" in models or "eevee" in models:  # one material for both engines, as the add-on bakes it
        res = bake(spectral, "stack", max_lobes=1, settings=settings, model=bake_model, roughness=roughness,
                   engine="both" if "eevee" in models else "cycles")
        for name in {"multipole", "eevee"} & set(models):
            bakes[name] = res.to_json()
        targets["multipole"] = res.target
    if "dipole" in models:
        eq = homogeneous_equivalent(spectral)
        eq = type(eq)(eq.layers, eq.outside_eta, eq.below_eta, wavelengths_nm=spectral.wavelengths_nm)
        res = bake(eq, "stack", max_lobes=1, model="dipole", settings=settings, roughness=roughness)
        bakes["dipole"], targets["dipole"] = res.to_json(), res.target
    steps.step("baked the models")
    bands = band_coefficients(params, lam, rgb_total, r_lam)
    metrics = {"preset": preset_name, "skin": params.to_dict(), "resolution": list(resolution), "samples": samples,
               "seed": seed, "quality": quality, "working_space": working_space, "view_transform_png": "AgX",
               "models": {}, "bands": bands, "reference_anisotropy": g_ref, "bakes": bakes,
               "roughness": float(roughness), "bake_model": bake_model}
    paths = {}
    masks, zoom = None, None
    if scene_file is None and "reference" in models:
        with stdout_to_stderr():
            masks = S.region_masks(resolution, seed)
        zoom = S.terminator_view(masks["terminator"], S.CLOSEUP_MM)
    for model in models:
        t0 = time.time()
        if scene_file is None:
            sc = S.build_scene(resolution, samples, seed)
        else:
            with stdout_to_stderr():
                bpy.ops.wm.open_mainfile(filepath=str(scene_file))
            sc = bpy.context.scene
            sc.render.engine = "CYCLES"
            sc.cycles.samples, sc.cycles.seed = samples, seed
            sc.render.resolution_x, sc.render.resolution_y = resolution
        n_samples = samples
        objs = [bpy.data.objects[object_name]] if scene_file else S.skin_objects()
        mmpu = S.MM_PER_UNIT if scene_file is None else 1000.0 * sc.unit_settings.scale_length
        mat = None
        if model == "brdf":
            mat = S.diffuse_material("BRDF", rgb_total, roughness, params.eta)
        elif model == "default":
            mat = S.default_skin_material("Default skin", rgb_total, roughness, params.eta)
        elif model in ("multipole", "dipole", "eevee"):
            mat = S.baked_material(LABELS[model], bakes[model], roughness, mmpu)
        if model == "eevee":
            from .cycles_harness import use_eevee

            use_eevee(sc, samples)
        if mat is not None:
            S.assign(mat, objs)  # every model keeps its specular layer: the skin's surface, the same for all
        elif model == "reference":
            n_samples = max(samples, q["reference_samples"])
            sc.cycles.samples = n_samples
            e, d = bands["epidermis"], bands["dermis"]
            S.layered_reference(
                {"sigma_a": e["sigma_a"], "sigma_s": np.array(e["sigma_s_reduced"]) / (1 - g_ref)},
                {"sigma_a": d["sigma_a"], "sigma_s": np.array(d["sigma_s_reduced"]) / (1 - g_ref)},
                params.epidermis_mm, g_ref, objs, mmpu, eta=params.eta, roughness=roughness)
        exr, png = out / f"{model}.exr", out / f"{model}.png"
        views = [("", None, resolution)]
        if scene_file is None:
            views.append(("closeup_", "Closeup", q["closeup"]))
            if zoom is not None:
                S.add_zoom_camera(sc, "Terminator", *zoom)
                views.append(("terminator_", "Terminator", q["closeup"]))
        with stdout_to_stderr():
            for prefix, camera, res in views:
                if camera is not None:
                    sc.camera = bpy.data.objects[camera]
                    sc.render.resolution_x, sc.render.resolution_y = res
                _render_model(sc, model, out, prefix, n_samples, seed)
        paths[model] = (exr, png)
        metrics["models"][model] = {"label": LABELS[model], "render_s": round(time.time() - t0, 2),
                                    "samples": n_samples, "exr": exr.name, "png": png.name}
        steps.step(f"rendered {LABELS[model]}")
    # metrics against the reference, each beside the reference's own noise floor
    if "reference" in paths:
        ref = _read(paths["reference"][0])
        half_a, half_b = _read(out / "reference_half_a.exr"), _read(out / "reference_half_b.exr")
        lum = ref[..., :3] @ LUMINANCE
        alpha = ref[..., 3] if ref.shape[2] > 3 else np.ones(lum.shape)
        covered = alpha > 0.99
        lit = covered & (lum > 0.05 * np.percentile(lum[covered], 99)) if covered.any() else covered
        scale = exposure_scale(ref, lit)
        metrics["mask"] = {"lit_skin_pixels": int(lit.sum()), "exposure_scale": float(scale),
                           "rule": "alpha > 0.99 and luminance > 5 % of the reference's 99th percentile",
                           "blur_px": BLUR_PX}
        floor_mean, floor_p95 = pixel_stats(0.5 * delta_e_map(half_a, half_b, lit, scale, working_space), lit)
        metrics["noise_floor"] = {
            "delta_e_mean": floor_mean, "delta_e_p95": floor_p95,
            "rule": "half the ΔE2000 between the reference's two half-sample renders (seeds seed+1, seed+2): the "
                    "expected error of their mean, the reference"}
        regions = {}
        if masks is not None:
            regions = {"lit skin": masks["lit"] & lit, "terminator": masks["terminator"] & covered,
                       "backlit ear": masks["ear"] & covered}
            metrics["regions"] = {name: {"pixels": int(m.sum()),
                                         "noise_floor": region_floor(half_a, half_b, m, scale, working_space)}
                                  for name, m in regions.items()}
            # where each region lies (red: lit skin, green: terminator band, blue: backlit ear), readable as masks
            _write_png(out / "regions.png", np.stack([regions[k] for k in ("lit skin", "terminator", "backlit ear")],
                                                     axis=-1).astype(float))
        for model, (exr, _) in paths.items():
            if model == "reference":
                continue
            img = _read(exr)
            de = delta_e_map(img, ref, lit, scale, working_space)
            d = metrics["models"][model]
            d["delta_e_mean"], d["delta_e_p95"] = pixel_stats(de, lit)
            d["regions"] = {name: region_delta_e(img, ref, m, scale, working_space) for name, m in regions.items()}
            _write_png(out / f"diff_{model}.png", false_colour(de, lit))
        if "eevee" in paths and "multipole" in paths:  # the same material in the two engines
            img, cyc = _read(paths["eevee"][0]), _read(paths["multipole"][0])
            de = delta_e_map(img, cyc, lit, scale, working_space)
            mean, p95 = pixel_stats(de, lit)
            metrics["models"]["eevee"]["vs_cycles_bake"] = {
                "delta_e_mean": mean, "delta_e_p95": p95,
                "regions": {name: region_delta_e(img, cyc, m, scale, working_space) for name, m in regions.items()}}
    if targets:
        profile_plot(out / "profile.png", targets, f"{preset_name or 'skin'}: baked target profiles")
    if edge_models:
        from .edge_anchor import edge_metrics, edge_plot, run_edge

        with stdout_to_stderr():
            e = run_edge(params, bands["wavelengths_nm"], edge_models, roughness, bake_model,
                         q["edge_samples"], seed, q["edge_photons"], rows=q["edge_rows"], quiet=quiet,
                         strip=q["edge_strip"])
        metrics["edge"] = edge_metrics(e)
        edge_plot(out / "edge.png", e, f"{preset_name or 'skin'}: exitance across a shadow edge")
        steps.step("shadow-edge anchor")
    elif edge_skipped:
        metrics["edge"] = {"skipped": edge_skipped}
    if "reference" in paths and (out / "closeup_reference.exr").is_file():
        metrics["closeup"] = closeup_metrics(out, models, working_space, S.CLOSEUP_MM / q["closeup"][0])
    if "reference" in paths and (out / "terminator_reference.exr").is_file():
        metrics["closeup_terminator"] = closeup_metrics(out, models, working_space,
                                                        zoom[2] / q["closeup"][0], "terminator_")
    if "reference" in paths or "models" in metrics.get("edge", {}):
        metrics["ranking"] = rank_models(metrics)
    tiles = [(LABELS[m], paths[m][1]) for m in models]
    tiles += [(f"dE2000 {LABELS[m].split(' ', 1)[0]} vs (4)", out / f"diff_{m}.png") for m in models
              if (out / f"diff_{m}.png").exists()]
    contact_sheet(tiles, out / "contact_sheet.png", footer=sheet_footer(metrics, models))
    for prefix, key, sheet, title in (("closeup_", "closeup", "contact_sheet_closeup.png", "the backlit ear's rim"),
                                      ("terminator_", "closeup_terminator", "contact_sheet_terminator.png",
                                       "the head's terminator band")):
        if not any((out / f"{prefix}{m}.png").is_file() for m in models):
            continue
        close = [(LABELS[m], out / f"{prefix}{m}.png") for m in models]
        close += [(f"dE2000 {LABELS[m].split(' ', 1)[0]} vs (4)", out / f"diff_{prefix}{m}.png") for m in models
                  if (out / f"diff_{prefix}{m}.png").exists()]
        cm = metrics.get(key, {})
        foot = [f"close-up of {title}: about {S.CLOSEUP_MM:g} mm wide, {cm.get('mm_per_pixel', 0):.2f} mm per pixel"]
        if cm:
            foot.append(f"reference noise floor: per-pixel dE2000 {cm['noise_floor']['delta_e_mean']:.2f}, "
                        f"skin mean {cm['noise_floor']['skin_mean']:.2f}")
            foot += [f"{LABELS[m]}: per-pixel dE2000 {d['delta_e_mean']:.2f}, skin mean {d['skin_mean']:.2f}"
                     for m, d in cm["models"].items()]
        contact_sheet(close, out / sheet, footer=foot)
    metrics["total_s"] = round(time.time() - t_start, 1)
    (out / "metrics.json").write_text(json.dumps(metrics, indent=1))
    write_report(out, metrics, models)
    steps.step("metrics, contact sheet and report")
    return metrics


def metrics_table(m: dict) -> str:
    """The job's numbers as a Markdown table: per-pixel and region dE2000, close-up, shadow edge, noise floor."""

    def f2(v):
        return "—" if v is None else f"{v:.2f}"

    regions = list(m.get("regions", {}))
    close = m.get("closeup", {}).get("models", {})
    term = m.get("closeup_terminator", {}).get("models", {})
    edge = m.get("edge", {}).get("models", {})
    out = ["| model | per-pixel ΔE2000 mean | " + " | ".join(f"{r} ΔE" for r in regions)
           + " | ear close-up ΔE | terminator close-up ΔE | shadow edge (max, % of lit) | render time (s) | samples |",
           "|---" * (7 + len(regions)) + "|"]
    for name, d in m["models"].items():
        regs = " | ".join(f2(d.get("regions", {}).get(r)) for r in regions)
        e = edge.get(name)
        e = "—" if e is None else "/".join(f"{100 * v:.1f}" for v in e["max_difference"])
        out.append(f"| {d['label']} | {f2(d.get('delta_e_mean'))} | {regs} | {f2(close.get(name, {}).get('skin_mean'))} "
                   f"| {f2(term.get(name, {}).get('skin_mean'))} | {e} | {d['render_s']:.1f} | {d['samples']} |")
    nf = m.get("noise_floor", {})
    floor_regions = " | ".join(f2(m["regions"][r].get("noise_floor")) for r in regions)
    cf = m.get("closeup", {}).get("noise_floor", {}).get("skin_mean")
    tf = m.get("closeup_terminator", {}).get("noise_floor", {}).get("skin_mean")
    ef = max((max(v["noise_fraction"]) for v in edge.values()), default=None)
    if nf:
        out.append(f"| *noise floor of the reference* | {f2(nf.get('delta_e_mean'))} | {floor_regions} | {f2(cf)} | {f2(tf)} | "
                   f"{'—' if ef is None else f'{100 * ef:.1f}'} (render) | | |")
    vs = m["models"].get("eevee", {}).get("vs_cycles_bake")
    if vs:
        out.append(f"\n(6) against (3), the same material in EEVEE and in Cycles: per-pixel ΔE2000 mean "
                   f"{f2(vs['delta_e_mean'])}; " + ", ".join(f"{r} {f2(v)}" for r, v in vs["regions"].items())
                   + f"; ear close-up {f2(close.get('eevee', {}).get('vs_cycles_bake', {}).get('skin_mean'))}, "
                   f"terminator close-up {f2(term.get('eevee', {}).get('vs_cycles_bake', {}).get('skin_mean'))}.")
    out.append(f"\nTotal {m['total_s']} s for {m['resolution'][0]}×{m['resolution'][1]} px (close-up "
               f"{m.get('closeup', {}).get('resolution', ['—', '—'])[0]} px across about 25 mm; the terminator row of the ranking reads the terminator close-up).")
    rank = m.get("ranking", {})
    if rank:
        out.append("Product at most half the error of BRDF only and the default Random Walk (Skin): "
                   + "; ".join(f"{k} {'yes' if v['product_at_most_half'] else 'no'}"
                               f"{' (above 2× the noise floor)' if v['margin_above_noise'] else ' (not above 2× the noise floor)'}"
                               for k, v in rank.items()) + ".")
    return "\n".join(out)


def write_report(out: Path, metrics: dict, models: list[str]) -> None:
    lines = [f"# Multilayer Skin comparison: {metrics['preset'] or 'custom skin'}", "",
             f"{metrics['resolution'][0]}×{metrics['resolution'][1]} px, {metrics['samples']} samples "
             f"(reference {metrics['models'].get('reference', {}).get('samples', '—')}), seed {metrics['seed']}, "
             f"quality {metrics['quality']}; PNGs with the AgX view transform, EXRs scene-linear in "
             f"{metrics['working_space']}. Reference bands at "
             + ", ".join(f"{w:g} nm" for w in metrics["bands"]["wavelengths_nm"])
             + f", anisotropy g = {metrics['reference_anisotropy']:g} for the reference and the bakes alike.", "", "![contact sheet](contact_sheet.png)", "",
             metrics_table(metrics)]
    for sheet, title in (("contact_sheet_closeup.png", "the backlit ear"), ("contact_sheet_terminator.png",
                                                                          "the head's terminator band")):
        if (out / sheet).exists():
            lines += ["", f"Close-up of {title} (about 25 mm across, the mean free path spans pixels):", "",
                      f"![close-up]({sheet})"]
    if (out / "profile.png").exists():
        lines += ["", "![profiles](profile.png)"]
    if "models" in metrics.get("edge", {}):
        e = metrics["edge"]
        n = e["monte_carlo"]["photons"]
        photons = "/".join(f"{x:,}" for x in n) + " (R/G/B)" if isinstance(n, list) else f"{n:,}"
        lines += ["", "## Shadow-edge anchor", "",
                  f"A flat slab of the skin (at {', '.join(f'{w:g}' for w in e['wavelengths_nm'])} nm, its own g, air "
                  f"above) lit over x > 0, seen across the edge ({e['pixel_mm']:g} mm pixels, {e['samples']} samples, "
                  f"highlight subtracted), against the project's Monte Carlo ({photons} photons, "
                  "exact up to its noise; the face rough as the bakes'). Max |difference| over log-spaced bins for "
                  f"{e['window_mm'][0]:g} mm ≤ |x| ≤ {e['window_mm'][1]:g} mm, as a fraction of the lit level "
                  f"(pass ≤ {100 * e['pass_fraction']:g} %), beside the noise floor of the render.", "",
                  "![edge](edge.png)", "", "| model | max difference R/G/B | noise floor R/G/B | passes |",
                  "|---|---|---|---|"]
        for d in e["models"].values():
            lines.append(f"| {d['label']} | " + " / ".join(f"{100 * v:.1f} %" for v in d["max_difference"]) + " | "
                         + " / ".join(f"{100 * v:.1f} %" for v in d["noise_fraction"])
                         + f" | {'yes' if d['passes'] else 'no'} |")
    lines += ["", f"Total time {metrics['total_s']} s. ΔE over {metrics.get('mask', {}).get('lit_skin_pixels', 0)} "
              "lit skin pixels after one common exposure scale and a 5-px masked box blur of both images."]
    (out / "report.md").write_text("\n".join(lines) + "\n")
