"""Per skin preset: bake for both engines, render the material in EEVEE across a shadow edge, compare.

    .venv/bin/python scripts/closed_loop_eevee.py [--presets a,b] [--json]

Prints, per preset: the EEVEE fit error (max edge error), the measured EEVEE edge against the layered target
(largest binned |difference| from 0.1 mm to 3 mm, a fraction of the lit level; the first pixel is left out), the
rendered lit total against the bake's ``eevee_R_total``, and — for comparison — what EEVEE renders of the Cycles
lobe's values (predicted by the measured EEVEE table: edge error and total), i.e. the error of a Cycles-only bake
seen in EEVEE. About 40 s per preset on 2 cores.
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

#: The EEVEE frame: ±HALF mm at COLUMNS × ROWS px (0.05 mm per pixel).
HALF, COLUMNS, ROWS = 4.0, 160, 96


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--presets")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    from multilayer_skin.addon.bake.bake import bake
    from multilayer_skin.addon.bake.eevee_model import response_for
    from multilayer_skin.addon.blender.cycles_harness import measure_baked_edge
    from multilayer_skin.addon.blender.render_job import stdout_to_stderr
    from multilayer_skin.addon.physics.edge_response import edge_bins
    from multilayer_skin.addon.skin.presets import load_library

    lib = load_library()
    names = args.presets.split(",") if args.presets else [p.name for p in lib.presets.values() if p.kind == "skin"]
    rows = []
    for name in names:
        preset = lib.get(name)
        roughness = float(preset.surface.get("roughness", 0.4))
        res = bake(preset.skin, "skin", roughness=roughness, engine="both")
        with stdout_to_stderr():
            x, E, _ = measure_baked_edge(res.to_json(), "EEVEE", HALF, COLUMNS, ROWS, 64, roughness=roughness)
        claim, target = res.eevee_edges(x)
        T = np.array(res.eevee["eevee_R_total"])
        lit = E[:, x > 3.0].mean(axis=1)
        bins = edge_bins(x, 0.1, 3.0, 8)

        def worst(a, b):
            return np.max(np.abs(np.array([a[:, i].mean(axis=1) - b[:, i].mean(axis=1) for i in bins])), axis=0) / T

        cyc = res.lobes[0]  # what EEVEE makes of the Cycles values (one lobe)
        resp = response_for(res.blender_version)[0]
        cyc_edge = resp.edge(cyc["base_color"], cyc["radius_mm"], x) * (T / res.eevee_fit.total)[:, None]
        row = {"preset": name, "fit_error": [e["max_edge_error"] for e in res.eevee["fit_error"]],
               "eevee_vs_target": worst(E, target).tolist(), "measured_vs_claim": worst(E, claim).tolist(),
               "total_error": (lit / T - 1).tolist(),
               "cycles_values_in_eevee": worst(cyc_edge, target).tolist(),
               "cycles_values_total_error": (resp.total_at(np.array(cyc["base_color"])) / res.eevee_fit.total
                                             - 1).tolist()}
        rows.append(row)
        print(f"{name}: EEVEE fit {row['fit_error']}, measured vs target {row['eevee_vs_target']}", file=sys.stderr)
    if args.json:
        print(json.dumps(rows))
        return 0

    def f(v, pct=False):
        return " / ".join(f"{100 * x:+.1f} %" if pct else f"{x:.3f}" for x in v)

    print("| preset | EEVEE fit error R/G/B (max edge) | measured EEVEE vs target R/G/B | rendered total vs stated "
          "| Cycles values in EEVEE: edge error | …total error |")
    print("|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['preset']} | {f(r['fit_error'])} | {f(r['eevee_vs_target'])} | {f(r['total_error'], True)} | "
              f"{f(r['cycles_values_in_eevee'])} | {f(r['cycles_values_total_error'], True)} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
