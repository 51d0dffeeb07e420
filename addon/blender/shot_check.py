"""Is the shot plan's predicted error honest? Render the plan's choice and the best model at several distances.

For one skin, the default comparison scene's head (``addon/blender/render_scene.py``) is framed from
several camera distances. At each: the head's footprint range from the camera, the plan
(:func:`..studies.shot_budget.plan_skin`), then two renders with the same seed — the chosen setting's bake (BRDF
only: a diffuse Principled with the exact total) and the best model's bake, specular off for both — and a
third of the best model with another seed. Measured error: the largest CIEDE2000 between the two
settings' region means (a 3 × 3 grid over the head's pixels; one region when the head has fewer than
100 px per region); noise floor: the same between the two
seeds of the best model. The prediction is conservative where predicted ≥ measured − noise floor. BRDF only is
rendered at every distance too (its predicted error, blur plus view angle, against its measured one), chosen or not.
Needs bpy.
"""

from __future__ import annotations

import math
import tempfile
import time
from pathlib import Path

import numpy as np

from ..physics.models import BEST_MODEL
from ..skin.colour_pipeline import delta_e2000
from ..skin.parameters import SkinParameters
from ..skin.presets import DEFAULT_ROUGHNESS
from ..skin.spectral_profile import ColourSettings, skin_total_rgb
from ..studies.shot_budget import DEFAULT_BUDGET_DE, plan_skin

#: Camera distances from the head's centre (scene units of the default scene: 1 unit = 100 mm).
DISTANCES = {"close-up": 1.3, "medium": 4.0, "far": 40.0}
REGIONS = 3
#: Pixels a region needs on average, or the head is measured as one region.
MIN_REGION_PX = 100


def region_means(img: np.ndarray, mask: np.ndarray, n: int = REGIONS) -> np.ndarray:
    """Mean RGB of the masked pixels in an n × n grid over the mask's bounding box (regions with ≥ 4 px)."""
    ys, xs = np.nonzero(mask)
    y0, y1, x0, x1 = ys.min(), ys.max() + 1, xs.min(), xs.max() + 1
    out = []
    for i in range(n):
        for j in range(n):
            ya, yb = y0 + (y1 - y0) * i // n, y0 + (y1 - y0) * (i + 1) // n
            xa, xb = x0 + (x1 - x0) * j // n, x0 + (x1 - x0) * (j + 1) // n
            m = mask[ya:yb, xa:xb]
            if m.sum() >= 4:
                out.append(img[ya:yb, xa:xb][m].mean(axis=0))
    return np.array(out)


def _render(scene, path: Path, seed: int) -> np.ndarray:
    import bpy

    from .render_job import _read, stdout_to_stderr

    scene.cycles.seed = seed
    scene.render.filepath = str(path)
    scene.render.image_settings.file_format = "OPEN_EXR"
    with stdout_to_stderr():
        bpy.ops.render.render(write_still=True)
    return _read(path)


def check_distances(params: SkinParameters, resolution=(96, 64), samples: int = 64,
                    distances: dict[str, float] | None = None, budget_de: float = DEFAULT_BUDGET_DE,
                    out_dir: str | Path | None = None) -> list[dict]:
    """One row per distance: footprint, choice, predicted and measured ΔE2000, noise floor, images."""
    import bpy

    from ..bake.bake import bake
    from . import render_scene as S
    from .shot_plan import object_footprint

    out = Path(out_dir or tempfile.mkdtemp(prefix="mls_shot_"))
    out.mkdir(parents=True, exist_ok=True)
    settings = ColourSettings()
    rows = []
    baked: dict[str, dict] = {}
    for name, dist in (distances or DISTANCES).items():
        t0 = time.time()
        sc = S.build_scene(tuple(resolution), samples, 0)
        head, cam = bpy.data.objects["Head"], sc.camera
        for other in S.skin_objects():  # only the head: the region means see skin and nothing else
            other.hide_render = other is not head
        target = np.array(head.location)
        cam.location = (target[0], target[1] - dist, target[2])
        cam.rotation_euler = (math.radians(90), 0.0, 0.0)
        bpy.context.view_layer.update()
        footprint = object_footprint(sc, cam, head, S.MM_PER_UNIT)
        plan = plan_skin(params, footprint, budget_de, settings)
        images = {}
        runs = [("chosen", plan["model"]), ("best", BEST_MODEL)] + ([("brdf", "brdf")] if plan["model"] != "brdf" else [])
        for label, model in runs:
            if model == "brdf":
                mat = S.diffuse_material("BRDF", skin_total_rgb(params, settings, roughness=DEFAULT_ROUGHNESS),
                                         DEFAULT_ROUGHNESS)
            else:
                if model not in baked:
                    baked[model] = bake(params, "skin", max_lobes=1, model=model, settings=settings,
                                        roughness=DEFAULT_ROUGHNESS).to_json()
                mat = S.baked_material(f"{label} {model}", baked[model], DEFAULT_ROUGHNESS, S.MM_PER_UNIT)
            S.without_specular(mat)
            S.assign(mat, [head])
            images[label] = _render(sc, out / f"{name}_{label}.exr", seed=1)
            if label == "best":
                images["best_seed2"] = _render(sc, out / f"{name}_best_seed2.exr", seed=2)
        mask = images["best"][..., 3] > 0.99 if images["best"].shape[-1] > 3 else np.ones(images["best"].shape[:2], bool)
        n = REGIONS if mask.sum() >= MIN_REGION_PX * REGIONS**2 else 1  # a distant head: one region, less noise
        means = {k: region_means(v[..., :3], mask, n) for k, v in images.items()}
        measured = float(np.max(delta_e2000(means["chosen"], means["best"])))
        noise = float(np.max(delta_e2000(means["best_seed2"], means["best"])))
        brdf = next(c for c in plan["candidates"] if c["model"] == "brdf")
        brdf_measured = float(np.max(delta_e2000(means.get("brdf", means["chosen"]), means["best"])))
        rows.append({"shot": name, "distance_units": dist, "footprint_mm_per_px": list(footprint),
                     "chosen": plan["chosen"], "predicted_delta_e": plan["predicted_delta_e"],
                     "measured_delta_e": measured, "noise_floor_delta_e": noise,
                     "conservative": plan["predicted_delta_e"] >= measured - noise,
                     "time_saved_ms": plan["time_saved_ms"], "regions": int(len(means["best"])),
                     "brdf_predicted_delta_e": brdf["predicted_delta_e"], "brdf_measured_delta_e": brdf_measured,
                     "brdf_conservative": brdf["predicted_delta_e"] >= brdf_measured - noise,
                     "seconds": time.time() - t0, "images": {k: str(out / f"{name}_{k}.exr") for k in images}})
    return rows
