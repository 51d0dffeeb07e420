"""Flat-slab albedo of the comparison's reference and product bake against the view angle and the surface roughness.

    ./run.sh out && .venv/bin/python scripts/surface_roughness_check.py out/metrics.json [--angles 0,30,50,70]
        [--samples 256] [--roughness 0.4,0]

A flat slab of the render's skin (its reference bands and its product bake, from the job's metrics.json) under a
uniform white world, seen by an orthographic camera at each view angle: by reciprocity the pixel is the
directional albedo (specular layer included). Prints one line per model and angle: the product bake at the job's
roughness, the reference with the surface the physics assumes (rough from outside, smooth from inside) and with
its default rough Glass boundary at each roughness (README, "Why the product bake is a few % darker than the
reference").
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("metrics")
    ap.add_argument("--angles", default="0,30,50,70")
    ap.add_argument("--samples", type=int, default=256)
    ap.add_argument("--roughness", default=None, help="reference glass roughness values (default: the job's, and 0)")
    args = ap.parse_args()
    from multilayer_skin.addon.blender import cycles_harness as H
    from multilayer_skin.addon.blender import render_scene as S
    from multilayer_skin.addon.skin.presets import load_library

    m = json.loads(Path(args.metrics).read_text())
    skin = load_library("/nonexistent").get(m["preset"]).skin
    g, bands, rough = m["reference_anisotropy"], m["bands"], float(m["roughness"])

    def medium(d):
        return {"sigma_a": d["sigma_a"], "sigma_s": (np.array(d["sigma_s_reduced"]) / (1 - g)).tolist()}

    def albedo(build, theta: float) -> np.ndarray:
        sc, slab = H.white_world_slab(args.samples)
        build(slab)
        H.albedo_camera(sc, slab, theta)
        return H.mean_over_seeds(sc)

    angles = [float(a) for a in args.angles.split(",")]
    roughs = [float(r) for r in args.roughness.split(",")] if args.roughness else [rough, 0.0]
    for theta in angles:
        def product(slab):
            S.assign(S.baked_material("product", m["bakes"]["multipole"], rough, 1.0), [slab])
        print(f"product bake   roughness {rough:g}  {theta:4.0f}°  {np.round(albedo(product, theta), 4)}", flush=True)
        def reference(slab):
            S.layered_reference(medium(bands["epidermis"]), medium(bands["dermis"]), skin.epidermis_mm, g, [slab], 1.0,
                                eta=skin.eta, roughness=rough, smooth_exit=True)
        print(f"reference      rough in {rough:g}, smooth out  {theta:4.0f}°  {np.round(albedo(reference, theta), 4)}",
              flush=True)
        for r in roughs:
            def rough_glass(slab, r=r):
                S.layered_reference(medium(bands["epidermis"]), medium(bands["dermis"]), skin.epidermis_mm, g, [slab],
                                    1.0, eta=skin.eta, roughness=r)
            print(f"reference      glass roughness {r:g}  {theta:4.0f}°  {np.round(albedo(rough_glass, theta), 4)}",
                  flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
