"""Measure the shot plan's predicted ΔE against renders at three distances (README "Shot budget").

    .venv/bin/python scripts/shot_budget_check.py [--preset fitzpatrick_iii] [--resolution 240 160] [--samples 128]

Writes docs/shot_budget.json, docs/shot_budget.md (the table) and docs/shot_budget.png (per shot: the
chosen setting's render | the best model's), via :func:`addon.blender.shot_check.check_distances`.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

import numpy as np

from multilayer_skin.addon.blender.render_job import _read, _write_png
from multilayer_skin.addon.blender.shot_check import check_distances
from multilayer_skin.addon.skin.colour_pipeline import colour_module
from multilayer_skin.addon.skin.presets import load_library

DOCS = Path(__file__).resolve().parents[1] / "docs"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="fitzpatrick_iii")
    ap.add_argument("--resolution", type=int, nargs=2, default=(240, 160))
    ap.add_argument("--samples", type=int, default=128)
    args = ap.parse_args()
    skin = load_library(user_directory="/nonexistent-user-dir").get(args.preset).skin
    rows = check_distances(skin, tuple(args.resolution), args.samples, out_dir=tempfile.mkdtemp(prefix="mls_shot_"))
    colour = colour_module()
    tiles = []
    for r in rows:
        pair = [colour.models.eotf_inverse_sRGB(np.clip(_read(Path(r["images"][k]))[..., :3], 0, 1))
                for k in ("chosen", "best")]
        tiles.append(np.concatenate([pair[0], np.ones((pair[0].shape[0], 4, 3)), pair[1]], axis=1))
    sheet = np.concatenate([np.concatenate([t, np.ones((4, t.shape[1], 3))]) for t in tiles])
    _write_png(DOCS / "shot_budget.png", sheet)
    for r in rows:
        r.pop("images")
    (DOCS / "shot_budget.json").write_text(json.dumps({"preset": args.preset, "resolution": list(args.resolution),
                                                       "samples": args.samples, "rows": rows}, indent=1))
    lines = ["| shot | footprint (mm/px) | chosen | predicted ΔE2000 | measured ΔE2000 (max over regions) | "
             "noise floor | conservative | time saved (ms) | BRDF only: predicted / measured |",
             "|---|---|---|---|---|---|---|---|---|"]
    lines += [f"| {r['shot']} ({r['regions']} region{'s' if r['regions'] > 1 else ''}) | "
              f"{r['footprint_mm_per_px'][0]:.2g}–{r['footprint_mm_per_px'][1]:.2g} | {r['chosen']} | "
              f"{r['predicted_delta_e']:.2f} | {r['measured_delta_e']:.2f} | {r['noise_floor_delta_e']:.2f} | "
              f"{'yes' if r['conservative'] else 'NO'} | {r['time_saved_ms']:.0f} | "
              f"{r['brdf_predicted_delta_e']:.2f} / {r['brdf_measured_delta_e']:.2f}"
              f"{'' if r['brdf_conservative'] else ' (NOT conservative)'} |" for r in rows]
    (DOCS / "shot_budget.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
