"""Refit the six Fitzpatrick skin presets to the measured colours they represent.

    .venv/bin/python scripts/fit_skin_presets.py [--write]

Each preset keeps the shared physiology below (eumelanin share, carotene, dermal scattering, blood
oxygenation, refractive index, anisotropy) and gets the melanin fraction, blood fraction and epidermis
thickness whose colour, seen as its anchor was measured (illuminant, observer, specular mode) through the
preset's own rough surface (``[surface] roughness``: it lets a few % more light out than a smooth one), matches
the anchor's mean CIELAB (``multilayer-skin match --anchor``; default model). ``--write`` rewrites
``presets/fitzpatrick_*.toml``; without it the fit is printed only.
"""

from __future__ import annotations

import argparse
import sys

from multilayer_skin.addon.skin.anchors import delta_e_to_anchor, get_anchor
from multilayer_skin.addon.skin.match import match_anchor
from multilayer_skin.addon.skin.parameters import SkinParameters
from multilayer_skin.addon.skin.presets import BUILTIN_DIR, load_preset_file, save_preset

#: Preset → the anchor it represents (one per ITA class, very light to dark).
ANCHORS = {
    "fitzpatrick_i": "issa_very_light",
    "fitzpatrick_ii": "alaluf2002_european_upper_arm",
    "fitzpatrick_iii": "alaluf2002_chinese_upper_arm",
    "fitzpatrick_iv": "alaluf2002_indian_upper_arm",
    "fitzpatrick_v": "alaluf2002_african_upper_arm",
    "fitzpatrick_vi": "alaluf2002_african_forearm",
}
FREE = ("melanin", "hemoglobin", "epidermis_mm")
#: Shared physiology (sources in SOURCE).
BASE = SkinParameters(melanin=0.02, melanin_blend=0.7, hemoglobin=0.015, oxygenation=0.75, epidermis_mm=0.12,
                      eta=1.4, anisotropy=0.8, carotene_epidermis=0.5, dermis_scattering_500=4.6,
                      dermis_scattering_power=1.421)
SOURCE = ("Fitted to a measurement: melanin fraction, dermal blood fraction and epidermis thickness are those whose "
          "colour (default model, seen through the preset's rough surface, D65, the anchor's observer and specular "
          "mode) matches the anchor '{anchor}' "
          "(ΔE2000 {de:.2f}): {label}; {anchor_source} Shared physiology: eumelanin share 0.7 (Alaluf et al. 2002 "
          "measured ~74 % eumelanin in every group), epidermal beta-carotene 0.5 umol/L (the order of in-vivo skin "
          "carotenoid levels, ~0.1-1 nmol/g), dermal scattering 4.6 (lambda/500 nm)^-1.421 /mm (Jacques 2013, skin), oxygenation 0.75, "
          "eta 1.4, g 0.8. Refit with scripts/fit_skin_presets.py.")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--write", action="store_true", help="rewrite the preset files")
    args = ap.parse_args()
    for name, anchor_id in ANCHORS.items():
        anchor = get_anchor(anchor_id)
        preset = load_preset_file(BUILTIN_DIR / f"{name}.toml")
        result = match_anchor(anchor, BASE, FREE, roughness=preset.roughness)  # seen through its own surface
        skin = result.parameters.replace(**{k: round(getattr(result.parameters, k), 5) for k in FREE})
        de = delta_e_to_anchor(skin, anchor, roughness=preset.roughness)  # as written (rounded to 5 decimals)
        print(f"{name:<16} {anchor_id:<32} ΔE2000 {de:.3f} ({result.evaluations} evaluations) "
              + ", ".join(f"{k} {getattr(skin, k):.4g}" for k in FREE))
        if args.write:
            preset.skin = skin
            preset.anchor = anchor_id
            preset.source = SOURCE.format(anchor=anchor_id, de=de, label=anchor.label, anchor_source=anchor.source)
            save_preset(preset, BUILTIN_DIR)
    return 0


if __name__ == "__main__":
    sys.exit(main())
