"""Write docs/skin_tones.png and the README's skin tone table: every skin preset beside its measured anchor.

    .venv/bin/python scripts/skin_tone_swatches.py

Each tile: the preset's colour as its anchor's instrument sees it (left) and the measured mean (right),
both converted from CIELAB (the anchor's observer, D65) to sRGB for display.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from multilayer_skin.addon.skin.anchors import delta_e_lab, get_anchor, ita_class, ita_degrees, skin_lab
from multilayer_skin.addon.skin.colour_pipeline import OBSERVERS, colour_module
from multilayer_skin.addon.skin.presets import load_library

ROOT = Path(__file__).resolve().parents[1]
TILE = 96


def lab_to_srgb(lab, observer: int) -> np.ndarray:
    colour = colour_module()
    white = colour.CCS_ILLUMINANTS[OBSERVERS[observer]]["D65"]
    xyz = colour.Lab_to_XYZ(np.asarray(lab, float), white)
    return np.clip(colour.XYZ_to_sRGB(xyz, white), 0.0, 1.0)


def main() -> int:
    import OpenImageIO as oiio

    lib = load_library(user_directory="/nonexistent-user-dir")
    skins = [p for p in lib.presets.values() if p.kind == "skin" and p.anchor]
    img = np.zeros((TILE, TILE * 2 * len(skins) + 8 * (len(skins) - 1), 3), np.float32) + 1.0
    rows = ["| preset | anchor (measured) | measured L\\*a\\*b\\* | preset L\\*a\\*b\\* | ITA° (class) | ΔE2000 | "
            "melanin | blood | epidermis (mm) |", "|---|---|---|---|---|---|---|---|---|"]
    for i, p in enumerate(skins):
        anchor = get_anchor(p.anchor)
        lab = skin_lab(p.skin, anchor)
        x = i * (2 * TILE + 8)
        img[:, x:x + TILE] = lab_to_srgb(lab, anchor.observer)
        img[:, x + TILE:x + 2 * TILE] = lab_to_srgb(anchor.lab, anchor.observer)
        ita = ita_degrees(lab[0], lab[2])
        rows.append(f"| `{p.name}` | {anchor.label} (`{anchor.id}`) | "
                    + ", ".join(f"{v:.1f}" for v in anchor.lab) + " | " + ", ".join(f"{v:.1f}" for v in lab)
                    + f" | {ita:.1f} ({ita_class(ita)}) | {delta_e_lab(lab, anchor.lab):.2f} | "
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
