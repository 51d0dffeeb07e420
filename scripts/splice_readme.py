"""Write the measured tables of docs/ into README.md between <!-- NAME --> … <!-- /NAME --> markers."""

from __future__ import annotations

import json
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"


def fmt(v):
    return "—" if v is None else f"{v:.2e}"


def pct(v):
    return "—" if v is None else f"{100 * v:.1f} %"


def bench() -> str:
    rows = json.loads((DOCS / "bench.json").read_text())
    out = ["| method | setting | median time (ms) | error vs converged | error vs MC (totals) | R(r) vs MC |",
           "|---|---|---|---|---|---|"]
    out += [f"| {r['method']} | {r['setting']} | {fmt(r['time_ms'])} | {fmt(r['error_vs_converged'])} | "
            f"{fmt(r['error_vs_mc'])} | {fmt(r.get('profile_error_vs_mc'))} |" for r in rows]
    return "\n".join(out)


def accuracy() -> str:
    d = json.loads((DOCS / "accuracy.json").read_text())
    out = ["| model | stacking | MC anisotropy | max total error | mean total error | max R(r) error | median R(r) error |",
           "|---|---|---|---|---|---|---|"]
    out += [f"| {s['model']} | {s['combine']} | g = {s['g']:g} | {pct(s['max_total_error'])} | "
            f"{pct(s['mean_total_error'])} | {pct(s['max_profile_error'])} | {pct(s['median_profile_error'])} |"
            for s in d["summary"]]
    return "\n".join(out)


def render(preset: str) -> str:
    from multilayer_skin.addon.blender.render_job import metrics_table

    return metrics_table(json.loads((DOCS / f"render_{preset}" / "metrics.json").read_text()))


def shot_budget() -> str:
    d = json.loads((DOCS / "shot_budget.json").read_text())
    table = (DOCS / "shot_budget.md").read_text().strip()
    return (f"Measured (`scripts/shot_budget_check.py`, {d['preset']}, the default scene's head at three camera "
            f"distances, {d['resolution'][0]}×{d['resolution'][1]} px, {d['samples']} samples, specular off; "
            "measured = the largest ΔE2000 between the region means of the chosen setting's render and the best "
            "model's, same seed; noise floor = the same between two seeds of the best model; the last column renders "
            "BRDF only at every distance, chosen or not):\n\n" + table
            + "\n\n![Per shot: the chosen setting's render (left) and the best model's (right)](docs/shot_budget.png)")


def main() -> None:
    parts = {
        "SPECTRAL": (DOCS / "spectral_error.md").read_text().strip(),
        "BENCH": bench(),
        "ACCURACY": accuracy(),
        "CLOSEDLOOP": (DOCS / "closed_loop.md").read_text().strip(),
        "CLOSEDLOOP_EEVEE": (DOCS / "closed_loop_eevee.md").read_text().strip(),
        "RENDER_EEVEE": render("eevee_fitzpatrick_iii"),
        "RENDER_III": render("fitzpatrick_iii"),
        "RENDER_VI": render("fitzpatrick_vi"),
        "SHOT_BUDGET": shot_budget(),
        "SKIN_TONES": (DOCS / "skin_tones.md").read_text().strip(),
    }
    text = (ROOT / "README.md").read_text()
    for key, body in parts.items():
        text = re.sub(rf"<!-- {key} -->.*?<!-- /{key} -->", f"<!-- {key} -->\n{body}\n<!-- /{key} -->", text,
                      flags=re.S)
    (ROOT / "README.md").write_text(text)


if __name__ == "__main__":
    main()
