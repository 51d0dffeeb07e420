"""Measure how Cycles' random walk brightens with the view angle; write addon/bake/data/cycles_view_response.json.

A BRDF-only stand-in (a Lambertian Principled diffuse with the skin's total) renders its albedo from every
direction under uniform light; Cycles' random walk renders more towards grazing views (blender.md §1.4: the walk
starts along the refracted view ray). The shot plan (addon/studies/shot_budget.py) adds this to the error of
BRDF only. For each method and Base Color A (three per render, one per channel), a thick slab with the SSS node
(radius 1 mm, IOR 1.4, entry roughness α = 0.16 as the calibration table) under a uniform white world is
rendered from each view angle (cycles_harness.view_response). Run with the pinned pip bpy:

    .venv/bin/python scripts/calibrate_view_angle.py [--samples 1024]

About 30 s on 2 cores.
"""

from __future__ import annotations

import argparse
import datetime
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
ALBEDO = [0.1, 0.3, 0.5, 0.7, 0.85, 0.95]
ANGLES_DEG = [0.0, 15.0, 30.0, 45.0, 55.0, 65.0, 75.0, 85.0]
IOR, ROUGHNESS = 1.4, 0.16


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=1024)
    ap.add_argument("--out", default=str(ROOT / "addon" / "bake" / "data" / "cycles_view_response.json"))
    args = ap.parse_args()
    import bpy
    from multilayer_skin.addon.blender import cycles_harness as H

    t0 = time.time()
    methods = {}
    for method in ("RANDOM_WALK", "RANDOM_WALK_SKIN"):
        rgb = np.zeros((len(ALBEDO), len(ANGLES_DEG)))
        for k in range(0, len(ALBEDO), 3):
            albedo = ALBEDO[k:k + 3]
            vals = H.view_response(lambda: H.sss_node_material("view", method, albedo, 1.0, IOR, ROUGHNESS),  # noqa: B023
                                   ANGLES_DEG, args.samples)
            rgb[k:k + 3] = vals.T
            print(f"{method} A={albedo}: normal {np.round(vals[0], 4)}, {ANGLES_DEG[-1]:g}° {np.round(vals[-1], 4)} "
                  f"({time.time() - t0:.0f} s)", file=sys.stderr, flush=True)
        methods[method] = {"albedo": ALBEDO, "total_normal": rgb[:, 0].round(6).tolist(),
                           "ratio": (rgb / rgb[:, :1]).round(5).tolist()}
    out = {
        "blender_version": bpy.app.version_string,
        "measured": datetime.date.today().isoformat(),
        "recipe": "thick slab (2000 x 200 units, 1 unit = 1 mm), SSS node radius 1, uniform white world, 16x16 px "
                  "orthographic camera at each view angle from the normal; ratio = value / value at the normal",
        "ior": IOR,
        "entry_roughness_alpha": ROUGHNESS,
        "samples": args.samples,
        "angles_deg": ANGLES_DEG,
        "used_by": "shot plans: the view-angle error of BRDF only (studies/shot_budget.view_angle_delta_e)",
        "methods": methods,
    }
    Path(args.out).write_text(json.dumps(out, indent=1))
    print(f"wrote {args.out} in {time.time() - t0:.0f} s", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
