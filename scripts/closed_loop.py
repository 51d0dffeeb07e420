"""Per skin preset: bake, render the baked SSS in Cycles (radial CDF), compare with the target layered CDF.

    .venv/bin/python scripts/closed_loop.py [--presets a,b] [--json]

Prints, per preset: lobes, method, the bake's reported fit error (max CDF error) and the measured
Cycles-vs-target CDF error at 0.1, 0.3, 1 and 3 mm (fractions of each channel's total).
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

RADII = [0.1, 0.3, 1.0, 3.0]


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--presets")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    from multilayer_skin.addon.bake.bake import bake
    from multilayer_skin.addon.bake.fit import profile_cdf
    from multilayer_skin.addon.blender.cycles_harness import measure_baked_cdf
    from multilayer_skin.addon.blender.render_job import stdout_to_stderr
    from multilayer_skin.addon.skin.presets import load_library

    lib = load_library()
    names = args.presets.split(",") if args.presets else [p.name for p in lib.presets.values() if p.kind == "skin"]
    rows = []
    for name in names:
        preset = lib.get(name)
        roughness = float(preset.surface.get("roughness", 0.4))
        res = bake(preset.skin, "skin", roughness=roughness)
        t = res.target
        cdf = profile_cdf(t)
        with stdout_to_stderr():  # Blender logs each render to fd 1
            measured, noise = measure_baked_cdf(res.to_json(), RADII + [None], roughness=roughness)
        total, measured, noise = measured[:, -1], measured[:, :-1], noise[:, :-1]
        total_err = total / np.array(res.cycles_R_total) - 1
        entering = np.array(res.light_entering)  # the target is per entering flux, the render per incident
        want = np.array([np.interp(RADII, t.r_mm, cdf[c]) for c in range(3)]) * entering[:, None]
        err = np.max(np.abs(measured - want), axis=1) / (t.R_total * entering)
        rows.append({"preset": name, "method": res.method, "lobes": len(res.lobes),
                     "fit_error": [e["max_cdf_error"] for e in res.fit_error], "cycles_vs_target": err.tolist(),
                     "noise": (noise.max(axis=1) / (t.R_total * entering)).tolist(), "cycles_R_total": res.cycles_R_total,
                     "rendered_total": total.tolist(), "total_error": total_err.tolist()})
        print(f"{name}: {res.method}, {len(res.lobes)} lobe(s), fit error "
              + "/".join(f"{e['max_cdf_error']:.3f}" for e in res.fit_error) + ", measured Cycles vs target "
              + "/".join(f"{x:.3f}" for x in err) + ", rendered total vs stated "
              + "/".join(f"{100 * x:+.1f} %" for x in total_err), file=sys.stderr, flush=True)
    if args.json:
        print(json.dumps(rows))
    else:
        print("| preset | method | lobes | fit error R/G/B (max CDF) | measured Cycles vs target R/G/B "
              "| rendered total vs stated R/G/B |")
        print("|---|---|---|---|---|---|")
        for r in rows:
            print(f"| {r['preset']} | {r['method']} | {r['lobes']} | " + " / ".join(f"{x:.3f}" for x in r["fit_error"])
                  + " | " + " / ".join(f"{x:.3f}" for x in r["cycles_vs_target"]) + " | "
                  + " / ".join(f"{100 * x:+.1f} %" for x in r["total_error"]) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
