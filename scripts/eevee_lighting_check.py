"""How far EEVEE's lighting alone is from Cycles' in the comparison scene (issue #17): BRDF only (no subsurface) in
both engines, the main view and both close-ups, skin-mean ΔE2000 and luminance ratio.

    .venv/bin/python scripts/eevee_lighting_check.py

Reads the BRDF colour from docs/render_eevee_fitzpatrick_iii/metrics.json (the README's frame); about 1 minute.
Whatever the close-ups of `render --models ...,eevee` show beyond these numbers is the subsurface part.
"""

import json
from pathlib import Path

import bpy
import numpy as np

from multilayer_skin.addon.blender import render_scene as S
from multilayer_skin.addon.blender import render_job as J
from multilayer_skin.addon.blender.cycles_harness import use_eevee


def main() -> None:
    m = json.loads((Path(__file__).resolve().parents[1] / "docs" / "render_eevee_fitzpatrick_iii" / "metrics.json").read_text())
    rgb = np.array(m['bakes']['eevee']['target_R_total']) * m['bakes']['eevee']['light_entering'][0]
    masks = S.region_masks((192, 120), 0)
    zoom = S.terminator_view(masks["terminator"], S.CLOSEUP_MM)
    out = {}
    for engine in ("CYCLES", "EEVEE"):
        for view in ("main", "Closeup", "Terminator"):
            sc = S.build_scene((192, 120), 32, 0)
            mat = S.diffuse_material("BRDF", rgb, m['roughness'], 1.4)
            S.assign(mat, S.skin_objects())
            if engine == "EEVEE":
                use_eevee(sc, 32)
            if view != "main":
                if view == "Terminator":
                    S.add_zoom_camera(sc, "Terminator", *zoom)
                sc.camera = bpy.data.objects[view]
                sc.render.resolution_x, sc.render.resolution_y = 64, 40
            p = f"/tmp/mls_brdf_{engine}_{view}.exr"
            sc.render.filepath = p
            bpy.ops.render.render(write_still=True)
            out[(engine, view)] = J._read(p)
    for view in ("main", "Closeup", "Terminator"):
        a, b = out[("EEVEE", view)], out[("CYCLES", view)]
        skin = b[..., 3] > 0.99
        scale = J.exposure_scale(b, skin)
        print("BRDF only, EEVEE vs Cycles,", view, "skin-mean dE", J.region_delta_e(a, b, skin, scale, "Linear Rec.709"),
              "mean lum ratio", float((a[..., :3][skin] @ J.LUMINANCE).mean() / (b[..., :3][skin] @ J.LUMINANCE).mean()))


if __name__ == "__main__":
    main()
