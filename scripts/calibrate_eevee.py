"""Measure EEVEE's subsurface response and write addon/bake/data/eevee_calibration.json.

EEVEE blurs the diffuse light of a subsurface closure in screen space, so the radial-CDF recipe of the Cycles
table (a 4-pixel camera) cannot see it. The straight shadow edge can (blender.md §8): a thick slab under a sun of
strength π, its light blocked over x < 0 by a camera-invisible occluder, seen by an orthographic camera
(addon/blender/cycles_harness.render_edge with engine="EEVEE"). For each Base Color A on a grid the table holds the
lit side's total T(A) and the edge exitance across the edge, with the Principled BSDF set up exactly like the node
group's EEVEE lobe: Subsurface Weight 1, Radius 1 mm, Scale 1, IOR 1.4, Roughness 0.4, Specular IOR Level 0.5. The
highlight is rendered on its own (Base Color black, no subsurface) and subtracted.

EEVEE's blur (``eevee_subsurface_convolve_comp.glsl``) shapes each channel's Burley kernel by that channel's Base
Color *divided by the largest channel's* (measured: the shape follows A_c / max A, not A_c), so the table stores the
normalised edge E(x/r)/T per relative albedo ρ = A_c / max A, and the total T(A) per Base Color: each frame sets
blue to m and red, green to ρ₁·m, ρ₂·m. Also measured and stored: the edge of a Lambertian surface (no subsurface:
the instrument's own sharpness) and one frame with Radius 0.5, 1 and 2 mm (how far EEVEE's blur is from scaling
with Radius at a fixed pixel size).

Settings are a new scene's EEVEE defaults (what an artist has: 64 render samples, shadows on, no ray tracing) except
the sun's shadow Filter radius 0, which keeps the instrument sharp (scripts/eevee_settings_check.py: its default 1
moves the edge by 0.04 % of the lit level, render samples 16 instead of 64 by 0.5 %, ray tracing and fast GI not
at all). Run with the pinned pip bpy (or any version's, for the version matrix):

    .venv/bin/python scripts/calibrate_eevee.py [--samples 64] [--out FILE]

About 6 minutes on 2 cores (8 EEVEE frames of 480 × 160 px).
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
#: Frames: (m, ρ₁, ρ₂): blue m, red ρ₁·m, green ρ₂·m.
FRAMES = [(0.3, 0.05, 0.1), (0.5, 0.2, 0.3), (0.7, 0.4, 0.5), (0.9, 0.6, 0.7), (1.0, 0.8, 0.9)]
IOR, ROUGHNESS, SPECULAR_LEVEL = 1.4, 0.4, 0.5
#: The frame: ±HALF_WIDTH mm at COLUMNS × ROWS pixels (0.025 mm per pixel, 4 mm tall; the middle 80 rows are used:
#: a 2.4 mm tall frame lost up to 10 % of the light 0.5 mm into the shadow at Radius 2, samples leaving the frame).
HALF_WIDTH, COLUMNS, ROWS = 6.0, 480, 160
#: Stored part of the edge (mm from it, at Radius 1 mm) and the lit side's plateau the total is read from.
STORED, PLATEAU = 4.5, (4.5, 5.75)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=64)
    ap.add_argument("--radius", type=float, default=1.0,
                    help="Radius (mm) of the measured lobe (1; 1/(4 pi) for 5.2, whose Radius blurs 4 pi wider: "
                         "keep the blur within the frame)")
    ap.add_argument("--out", default=str(ROOT / "addon" / "bake" / "data" / "eevee_calibration.json"))
    args = ap.parse_args()
    import bpy
    from multilayer_skin.addon.blender import cycles_harness as H

    t0 = time.time()

    def frame(albedo, radius, subsurface=True, highlight=False):
        def lobe():
            if highlight:
                return H.specular_twin_material("highlight", IOR, ROUGHNESS, SPECULAR_LEVEL)
            mat = H.principled_lobe_material("cal", "RANDOM_WALK", albedo, radius, IOR, ROUGHNESS, SPECULAR_LEVEL)
            if not subsurface:
                H._input(mat.node_tree.nodes.get("Principled BSDF"), "Subsurface Weight").default_value = 0.0
            return mat

        x, E, noise = H.render_edge(lobe, None, HALF_WIDTH, COLUMNS, ROWS, args.samples, engine="EEVEE")
        print(f"frame {albedo} {radius}: {time.time() - t0:.0f} s", file=sys.stderr)
        return x, E, noise

    x, spec, _ = frame(0.0, 1.0, highlight=True)
    keep = np.abs(x) <= STORED
    plateau = (x >= PLATEAU[0]) & (x <= PLATEAU[1])

    def measured(albedo, radius, subsurface=True):
        _, E, noise = frame(albedo, radius, subsurface)
        E = E - spec
        T = E[:, plateau].mean(axis=1)
        return E[:, keep] / T[:, None], T, float((noise[:, keep] / T[:, None]).max())

    totals, shapes, noise = {}, {}, 0.0
    for m, r1, r2 in FRAMES:
        u, T, n = measured((r1 * m, r2 * m, m), args.radius)
        noise = max(noise, n)
        for c, (a, rho) in enumerate(((r1 * m, r1), (r2 * m, r2), (m, 1.0))):
            totals.setdefault(round(a, 6), []).append(float(T[c]))
            shapes.setdefault(rho, []).append(u[c])
    rho = sorted(shapes)
    lam, lam_tot, _ = measured((1.0, 1.0, 1.0), args.radius, subsurface=False)
    xs = x[keep]
    width = float(np.interp(0.9, lam[0], xs) - np.interp(0.1, lam[0], xs))
    check_radii = [0.5 * args.radius, args.radius, 2.0 * args.radius]
    check, check_tot, _ = measured((0.5, 0.5, 0.5), tuple(check_radii))
    ones = np.array(shapes[1.0])
    albedo = sorted(totals)
    data = {
        "blender_version": ".".join(str(v) for v in bpy.app.version),
        "engine": H.eevee_engine_id(),
        "measured": datetime.date.today().isoformat(),
        "recipe": "shadow edge: sun (strength pi, angle 0, shadow filter radius 0) blocked over x < 0 by a "
                  "camera-invisible occluder 0.5 mm above a thick slab; orthographic camera "
                  f"{2 * HALF_WIDTH:g} mm wide at {COLUMNS} x {ROWS} px, the middle half of the rows averaged; "
                  f"Principled BSDF as the node group's EEVEE lobe (Subsurface Weight 1, radius {args.radius:g} mm, scale 1, "
                  "specular layer on), the highlight rendered alone and subtracted; world black",
        "settings": f"a new scene's EEVEE defaults, {args.samples} render samples (scene.eevee.taa_render_samples)",
        "ior": IOR, "roughness": ROUGHNESS, "specular_ior_level": SPECULAR_LEVEL,
        "samples": args.samples,
        "pixel_mm": 2 * HALF_WIDTH / COLUMNS,
        "noise": f"largest column noise {noise:.5f} of the total (row spread / sqrt(rows))",
        "repeatability": f"the rho = 1 shape measured {len(ones)} times: largest spread "
                         f"{float((ones.max(axis=0) - ones.min(axis=0)).max()):.4f} of the total",
        "instrument_edge_10_90_mm": round(width, 5),
        "albedo": albedo,
        "total": [round(float(np.mean(totals[a])), 6) for a in albedo],
        "rho": rho,
        "radius_mm": args.radius,
        "x_over_r": [round(float(v) / args.radius, 6) for v in xs],
        "shape": [[round(float(v), 6) for v in np.mean(shapes[r], axis=0)] for r in rho],
        "radius_check": {"albedo": 0.5, "radius_mm": check_radii, "x_mm": [round(float(v), 6) for v in xs],
                         "total": [round(float(t), 6) for t in check_tot],
                         "shape": [[round(float(v), 6) for v in row] for row in check]},
        "seconds": round(time.time() - t0, 1),
    }
    Path(args.out).write_text(json.dumps(data, indent=1) + "\n")
    print(f"wrote {args.out} in {data['seconds']} s; instrument edge 10-90 % {width:.4f} mm", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
