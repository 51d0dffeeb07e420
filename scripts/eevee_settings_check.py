"""Which EEVEE settings change what the subsurface blur renders (issue #17: "say which settings matter").

    .venv/bin/python scripts/eevee_settings_check.py

Renders the calibration's shadow edge (one frame, Base Color 0.5, Radius 1 mm in every channel) at the
calibration's settings and with one setting changed at a time, and prints the largest difference of the edge (a
fraction of the lit total, from 1.5 pixels out) and the change of the lit total. About 3 minutes on 2 cores.
"""

from __future__ import annotations

import sys

import numpy as np

HALF, COLUMNS, ROWS = 6.0, 240, 96  # 0.05 mm per pixel


def main() -> int:
    from multilayer_skin.addon.blender import cycles_harness as H

    def frame(change=None):
        x, E, _ = H.render_edge(lambda: H.principled_lobe_material("cal", "RANDOM_WALK", 0.5, 1.0, 1.4, 0.4, 0.5),
                                lambda: H.specular_twin_material("highlight", 1.4, 0.4, 0.5), HALF, COLUMNS,
                                ROWS, 64, engine="EEVEE", setup=change)
        return x, E.mean(axis=0)

    def light(**kw):
        def change(sc):
            for obj in sc.objects:
                if obj.type == "LIGHT":
                    for k, v in kw.items():
                        setattr(obj.data, k, v)
        return change

    def eevee(**kw):
        def change(sc):
            for k, v in kw.items():
                setattr(sc.eevee, k, v)
        return change

    cases = [("16 render samples (default 64)", eevee(taa_render_samples=16)),
             ("256 render samples", eevee(taa_render_samples=256)),
             ("sun shadow filter radius 1 (the default)", light(shadow_filter_radius=1.0)),
             ("sun angle 0.526° (the UI default)", light(angle=0.00918)),
             ("ray tracing on", eevee(use_raytracing=True)),
             ("fast GI off", eevee(use_fast_gi=False)),
             ("shadows off", eevee(use_shadows=False))]
    x, base = frame()
    lit = (x > 4.5) & (x < 5.75)
    keep = (np.abs(x) >= 0.075) & (np.abs(x) <= 4.5)
    T = base[lit].mean()
    print("| setting changed | edge change (max, % of lit) | lit total change |")
    print("|---|---|---|")
    for name, change in cases:
        try:
            _, E = frame(change)
        except (AttributeError, TypeError) as exc:
            print(f"| {name} | not in this Blender ({exc}) | |")
            continue
        print(f"| {name} | {100 * np.max(np.abs(E - base)[keep]) / T:.2f} % | "
              f"{100 * (E[lit].mean() / T - 1):+.2f} % |", flush=True)
        print(name, file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
