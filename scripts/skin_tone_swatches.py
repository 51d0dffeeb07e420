"""Write docs/skin_tones.png and the README's skin tone table: every skin preset beside its measured anchor.

    .venv/bin/python scripts/skin_tone_swatches.py

Each tile, left to right: the preset's colour as its anchor's instrument sees it (its spectrum), what Cycles
renders of the preset's bake (the baked Multilayer Skin group, specular layer off, total reflectance at
20 mm by the CDF harness of ``addon/blender/cycles_harness.py``, seen through the same Fresnel term), and the
measured mean. Needs pip bpy (about a minute: one bake and two 4 × 4 px renders per preset).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from multilayer_skin.addon.skin.anchors import delta_e_lab, get_anchor, ita_class, ita_degrees, skin_lab
from multilayer_skin.addon.skin.colour_pipeline import OBSERVERS, colour_module
from multilayer_skin.addon.skin.presets import load_library

ROOT = Path(__file__).resolve().parents[1]
TILE = 64


def lab_to_srgb(lab, observer: int) -> np.ndarray:
    colour = colour_module()
    white = colour.CCS_ILLUMINANTS[OBSERVERS[observer]]["D65"]
    xyz = colour.Lab_to_XYZ(np.asarray(lab, float), white)
    return np.clip(colour.XYZ_to_sRGB(xyz, white), 0.0, 1.0)


def linear_to_srgb(rgb) -> np.ndarray:
    return np.clip(colour_module().models.eotf_inverse_sRGB(np.clip(np.asarray(rgb, float), 0.0, 1.0)), 0.0, 1.0)


def rendered_rgb(preset) -> np.ndarray:
    """Subsurface light Cycles renders for the preset's bake (linear Rec.709, the group as built: its specular layer
    on at the preset's roughness, the highlight subtracted), per unit incident flux."""
    from multilayer_skin.addon.bake.bake import bake
    from multilayer_skin.addon.blender.cycles_harness import measure_baked_cdf

    roughness = float(preset.surface.get("roughness", 0.4))
    res = bake(preset.skin, "skin", roughness=roughness)
    measured, _ = measure_baked_cdf(res.to_json(), [None], seeds=(1, 2), samples=1024, roughness=roughness)
    return measured[:, 0]


def main() -> int:
    import OpenImageIO as oiio

    from multilayer_skin.addon.physics.fresnel import rough_dielectric_reflectance
    from multilayer_skin.addon.skin.colour_pipeline import delta_e2000
    from multilayer_skin.addon.skin.spectral_profile import skin_total_rgb

    lib = load_library(user_directory="/nonexistent-user-dir")
    skins = [p for p in lib.presets.values() if p.kind == "skin" and p.anchor]
    img = np.zeros((TILE, TILE * 3 * len(skins) + 8 * (len(skins) - 1), 3), np.float32) + 1.0
    rows = ["| preset | anchor (measured) | measured L\\*a\\*b\\* | preset L\\*a\\*b\\* | ITA° (class) | ΔE2000 | "
            "Cycles render vs preset ΔE2000 | melanin | blood | epidermis (mm) |",
            "|---|---|---|---|---|---|---|---|---|---|"]
    for i, p in enumerate(skins):
        anchor = get_anchor(p.anchor)
        lab = skin_lab(p.skin, anchor, roughness=p.roughness)  # through the preset's own rough surface
        f0 = rough_dielectric_reflectance(p.skin.eta, p.roughness)
        seen = lambda rgb: (1 - f0) * np.asarray(rgb) + (f0 if anchor.specular_included else 0.0)  # noqa: E731
        model_rgb = seen(skin_total_rgb(p.skin, roughness=p.roughness))
        rendered = rendered_rgb(p) + (f0 if anchor.specular_included else 0.0)  # the surface's share is in it
        x = i * (3 * TILE + 8)
        img[:, x:x + TILE] = lab_to_srgb(lab, anchor.observer)
        img[:, x + TILE:x + 2 * TILE] = linear_to_srgb(rendered)
        img[:, x + 2 * TILE:x + 3 * TILE] = lab_to_srgb(anchor.lab, anchor.observer)
        de_render = float(delta_e2000(rendered, model_rgb))
        ita = ita_degrees(lab[0], lab[2])
        rows.append(f"| `{p.name}` | {anchor.label} (`{anchor.id}`) | "
                    + ", ".join(f"{v:.1f}" for v in anchor.lab) + " | " + ", ".join(f"{v:.1f}" for v in lab)
                    + f" | {ita:.1f} ({ita_class(ita)}) | {delta_e_lab(lab, anchor.lab):.2f} | {de_render:.2f} | "
                    f"{p.skin.melanin:.4f} | {p.skin.hemoglobin:.4f} | {p.skin.epidermis_mm:.3f} |")
    out = ROOT / "docs" / "skin_tones.png"
    h, w, _ = img.shape
    buf = oiio.ImageBuf(oiio.ImageSpec(w, h, 3, "uint8"))
    buf.set_pixels(oiio.ROI(0, w, 0, h, 0, 1, 0, 3), img)
    if not buf.write(str(out)):
        print(buf.geterror(), file=sys.stderr)
        return 1
    print("\n".join(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
