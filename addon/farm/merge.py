"""Merging a finished plan: chunked Monte Carlo references combined, render and bake results collected.

Chunks of one reference are independent estimates of the same quantities with N_i photons each; the merged
estimate is the photon-weighted mean x = Σ N_i x_i / N and its standard error s = √(Σ (N_i/N)² s_i²), the
chunks' own (batch) standard errors propagated. That is the estimate of one run
of N photons statistically (``tests/test_farm.py`` checks it against a single run of N photons).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..errors import InputError
from .tasks import is_done, load_plan

#: Keys that must agree between chunks of one reference (they depend on the stack and the bins only).
SAME = ("channels", "r_mm", "bin_edges_mm", "T_collimated", "R_specular")
MEANS = ("R", "T", "R_total", "T_total")


def merge_references(chunks: list[dict], where: str) -> dict:
    """One Monte Carlo result from chunks of the same reference (InputError when they do not match)."""
    if not chunks:
        raise InputError("no chunks", where=where)
    first = chunks[0]
    for i, c in enumerate(chunks[1:], 1):
        for key in SAME:
            a, b = np.asarray(first[key], dtype=object if key == "channels" else float), \
                np.asarray(c[key], dtype=object if key == "channels" else float)
            if a.shape != b.shape or (key == "channels" and list(a) != list(b)) or \
                    (key != "channels" and not np.allclose(a, b, rtol=1e-12, atol=0)):
                raise InputError(f"chunk {i} does not match chunk 0 in '{key}': not the same reference", where=where)
    seeds = [c["seed"] for c in chunks]
    if len(set(seeds)) != len(seeds):
        raise InputError(f"chunks share seeds {seeds}: they are not independent", where=where)
    n = np.array([float(c["photons"]) for c in chunks])
    w = n / n.sum()
    out = {key: first[key] for key in SAME}
    for key in MEANS:
        vals = np.array([np.asarray(c[key], float) for c in chunks])
        ses = np.array([np.asarray(c[key + "_se"], float) for c in chunks])
        shape = (-1,) + (1,) * (vals.ndim - 1)
        out[key] = np.tensordot(w, vals, axes=1).tolist()
        out[key + "_se"] = np.sqrt(np.sum((w.reshape(shape) * ses) ** 2, axis=0)).tolist()
    out.update({"photons": int(n.sum()), "chunks": len(chunks), "seeds": seeds, "model": "monte-carlo",
                "combine": "exact", "timing_ms": float(sum(c.get("timing_ms", 0.0) for c in chunks)),
                "notes": sorted({note for c in chunks for note in c.get("notes", [])})})
    return out


def merge_plan(plan_dir: str | Path) -> dict:
    """Merge every finished group of a plan; refuses while any task is unfinished, naming them."""
    root = Path(plan_dir).resolve()
    plan, tasks = load_plan(root)
    pending = [t.id for t in tasks if not is_done(root, t)]
    if pending:
        more = f" and {len(pending) - 5} more" if len(pending) > 5 else ""
        raise InputError(f"{len(pending)} of {len(tasks)} task(s) not finished: {', '.join(pending[:5])}{more}",
                         where=str(root))
    report: dict = {"name": plan.get("name"), "tasks": len(tasks), "references": {}, "renders": {}, "bakes": {},
                    "accuracy": {}}
    groups: dict[str, list] = {}
    folders: dict[str, Path] = {}
    for t in tasks:
        data = json.loads((root / t.outputs[0]).read_text()) if t.outputs[0].endswith(".json") else None
        if t.kind == "reference":
            groups.setdefault(t.group, []).append(data)
            folders[t.group] = (root / t.outputs[0]).parent
        elif t.kind == "render":
            m = data
            report["renders"][t.id] = {"material": t.material, "shot": t.shot, "total_s": m.get("total_s"),
                                       "models": {k: {x: v.get(x) for x in ("label", "delta_e_mean", "delta_e_p95",
                                                                            "render_s") if x in v}
                                                  for k, v in m.get("models", {}).items()}}
        elif t.kind == "bake":
            report["bakes"][t.id] = {"material": t.material, **{k: data.get(k) for k in (
                "method", "n_lobes", "cycles_R_total", "target_R_total", "model", "blender_version", "warnings")}}
        else:  # accuracy cases: the rows of every case together, summarised like the whole table
            report["accuracy"].setdefault(t.group, []).extend(data["rows"])
    if report["accuracy"]:
        from ..studies.accuracy import summary

        report["accuracy"] = {g: {"rows": rows, "summary": summary(rows)} for g, rows in report["accuracy"].items()}
    for group, chunks in groups.items():
        merged = merge_references(chunks, where=f"{root}: {group}")
        path = folders[group] / "merged.json"
        path.write_text(json.dumps(merged))
        report["references"][group] = {"file": str(path.relative_to(root)), "photons": merged["photons"],
                                       "chunks": merged["chunks"], "R_total": merged["R_total"],
                                       "R_total_se": merged["R_total_se"]}
    (root / "report.json").write_text(json.dumps(report, indent=1))
    (root / "report.md").write_text(_markdown(report))
    return report


def _markdown(report: dict) -> str:
    lines = [f"# Batch {report.get('name') or ''}".rstrip(), "", f"{report['tasks']} tasks, all finished.", ""]
    if report["bakes"]:
        lines += ["## Bakes", "", "| task | method | lobes | target R_total | Cycles R_total |", "|---|---|---|---|---|"]
        lines += [f"| {k} | {b['method']} | {b['n_lobes']} | {_v(b['target_R_total'])} | {_v(b['cycles_R_total'])} |"
                  for k, b in report["bakes"].items()]
        lines.append("")
    if report["renders"]:
        lines += ["## Renders (ΔE2000 against the reference)", "", "| task | model | mean | p95 | time (s) |",
                  "|---|---|---|---|---|"]
        for k, r in report["renders"].items():
            for name, m in r["models"].items():
                de = m.get("delta_e_mean")
                lines.append(f"| {k} | {m.get('label', name)} | {'—' if de is None else f'{de:.2f}'} | "
                             f"{'—' if de is None else format(m.get('delta_e_p95'), '.2f')} | {m.get('render_s')} |")
        lines.append("")
    if report["accuracy"]:
        lines += ["## Model error against the Monte Carlo", "", "| group | model | g | max total error | "
                  "max R(r) error |", "|---|---|---|---|---|"]
        for g, acc in report["accuracy"].items():
            for s in acc["summary"]:
                pe = s["max_profile_error"]
                lines.append(f"| {g} | {s['model']} ({s['combine']}) | {s['g']:g} | {100 * s['max_total_error']:.1f} % | "
                             f"{'—' if pe is None else f'{100 * pe:.1f} %'} |")
        lines.append("")
    if report["references"]:
        lines += ["## Monte Carlo references (merged chunks)", "", "| group | photons | chunks | R_total ± s.e. |",
                  "|---|---|---|---|"]
        lines += [f"| {g} | {r['photons']} | {r['chunks']} | " + ", ".join(
            f"{v:.5f} ± {e:.5f}" for v, e in zip(r["R_total"], r["R_total_se"])) + " |"
            for g, r in report["references"].items()]
        lines.append("")
    return "\n".join(lines)


def _v(values) -> str:
    return "—" if values is None else " / ".join(f"{x:.4f}" for x in values)
