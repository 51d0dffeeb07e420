"""Measure Cycles' subsurface response and write addon/bake/data/cycles_calibration.json.

For each method (RANDOM_WALK, RANDOM_WALK_SKIN) and Base Color A on a grid, renders
the total and the radial CDF C(a) of a thick slab with the recipe of blender.md §2
(addon/blender/cycles_harness.py), on a Principled BSDF set up exactly like one lobe of the
node group as the artist gets it: radius 1 scene unit, IOR 1.4, Roughness 0.4, Specular IOR
Level 0.5 (the specular layer on), anisotropy 0. The highlight is rendered on its own (Base
Color black, no subsurface) and subtracted, so the table holds the subsurface light the group
renders, the specular layer's share already taken (issue #14). Three albedos share one render
(one per RGB channel). Run with the pinned pip bpy:

    .venv/bin/python scripts/calibrate_cycles.py [--samples 4096]

About 2–3 minutes on 2 cores.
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
ALBEDO = [0.02, 0.05, 0.1, 0.15, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.85, 0.9, 0.95, 1.0]
A_OVER_R = np.geomspace(0.003, 8.0, 14).tolist()
IOR, ROUGHNESS, SPECULAR_LEVEL = 1.4, 0.4, 0.5
#: The totals are rendered with this many times the samples: with the specular layer on, a dark skin's walk is
#: chosen less often at the camera hit, and 4096 samples left its total ~0.7 % noisy (issue #14 wants 1 %).
TOTAL_SAMPLES_FACTOR = 4


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=4096)
    ap.add_argument("--out", default=str(ROOT / "addon" / "bake" / "data" / "cycles_calibration.json"))
    args = ap.parse_args()
    import bpy
    from multilayer_skin.addon.blender import cycles_harness as H

    t0 = time.time()
    methods = {}
    for method in ("RANDOM_WALK", "RANDOM_WALK_SKIN"):
        cdf = np.zeros((len(ALBEDO), len(A_OVER_R)))
        total = np.zeros(len(ALBEDO))
        for k in range(0, len(ALBEDO), 3):
            albedo = (ALBEDO + [ALBEDO[-1]] * 2)[k:k + 3]
            rig = H.cdf_rig(lambda: H.principled_lobe_material("cal", method, albedo, 1.0, IOR, ROUGHNESS,
                                                               SPECULAR_LEVEL), args.samples)
            rig.set_hole(None)
            rig.scene.cycles.samples = TOTAL_SAMPLES_FACTOR * args.samples  # the totals set every bake's Base Color
            highlight = rig.render_with(H.specular_twin_material("highlight", IOR, ROUGHNESS, SPECULAR_LEVEL))
            tot = rig.render() - highlight
            rig.scene.cycles.samples = args.samples
            for j, a in enumerate(A_OVER_R):
                rig.set_hole(a)
                vals = rig.render() - highlight
                for c in range(3):
                    if k + c < len(ALBEDO):
                        cdf[k + c, j] = vals[c]
            for c in range(3):
                if k + c < len(ALBEDO):
                    total[k + c] = tot[c]
            print(f"{method} A={albedo}: total {np.round(tot, 4)} ({time.time() - t0:.0f} s)", file=sys.stderr,
                  flush=True)
        methods[method] = {"albedo": ALBEDO, "a_over_r": A_OVER_R, "cdf": cdf.round(6).tolist(),
                           "total": total.round(6).tolist()}
    out = {
        "blender_version": bpy.app.version_string,
        "measured": datetime.date.today().isoformat(),
        "recipe": "radial CDF: sun (strength pi) through an annulus occluder, 4x4 px orthographic camera on the axis "
                  "(blender.md section 2); Principled BSDF as one lobe of the node group (Subsurface Weight 1, "
                  "radius 1, scale 1, specular layer on), the highlight rendered alone and subtracted; world "
                  "Background black (no ambient light)",
        "ior": IOR,
        "roughness": ROUGHNESS,
        "entry_roughness_alpha": ROUGHNESS**2,
        "specular_ior_level": SPECULAR_LEVEL,
        "specular_albedo_normal": H.specular_albedo(IOR, ROUGHNESS, samples=2048),
        "anisotropy": 0.0,
        "samples": args.samples,
        "total_samples": TOTAL_SAMPLES_FACTOR * args.samples,
        "noise": "about +-0.001 per CDF value at 4096 samples; totals about +-0.0002",
        "applies_to": f"bakes for Blender {bpy.app.version[0]}.{bpy.app.version[1]} up to the next version measured "
                      "with the same SSS semantics (cycles_model.calibration_for)",
        "methods": methods,
    }
    Path(args.out).write_text(json.dumps(out, indent=1))
    print(f"wrote {args.out} in {time.time() - t0:.0f} s", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
