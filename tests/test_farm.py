"""Farm jobs: manifest → tasks, idempotent task runs, merging (exactness of chunked Monte Carlo), Open Job
Description (validated with openjd-model, run with `openjd run`) and the Flamenco job type (node)."""

from __future__ import annotations

import json
import math
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from multilayer_skin.addon.cli import main
from multilayer_skin.addon.errors import InputError
from multilayer_skin.addon.farm.manifest import expand, load_manifest
from multilayer_skin.addon.farm.merge import merge_plan, merge_references
from multilayer_skin.addon.farm.tasks import run_task
from multilayer_skin.addon.physics.layers import Layer, Stack
from multilayer_skin.addon.physics.montecarlo import simulate_stack

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "batch.toml"
BIN = Path(sys.executable).parent
TINY = """
[batch]
name = "tiny"
[[materials]]
preset = "fitzpatrick_iii"
[[jobs]]
kind = "bake"
model = "multipole"
[[jobs]]
kind = "reference"
photons = 4000
chunks = 2
wavelengths_nm = [550]
r_mm = [0.5, 1.0]
seed = 3
"""


def plan(tmp_path, text=TINY, fmt="plan") -> Path:
    tmp_path.mkdir(parents=True, exist_ok=True)
    manifest = tmp_path / "m.toml"
    manifest.write_text(text)
    out = tmp_path / "plan"
    assert main(["batch", "plan", str(manifest), "--out", str(out), "--format", fmt,
                 "--command", str(BIN / "multilayer-skin")]) == 0
    return out


def test_example_manifest_expands_to_independent_seeded_tasks():
    _, tasks = load_manifest(EXAMPLE)
    kinds = sorted(t.kind for t in tasks)
    assert kinds == ["bake"] * 2 + ["reference"] * 4 + ["render"] * 2  # two presets: bake, render, 2 chunks
    refs = [t for t in tasks if t.kind == "reference"]
    for group in {t.group for t in refs}:  # every chunk of a reference its own stream
        seeds = [t.seed for t in refs if t.group == group]
        assert len(set(seeds)) == len(seeds) == 2
    assert len({t.id for t in tasks}) == len(tasks)
    assert sum(int(t.argv[t.argv.index("--photons") + 1]) for t in refs) == 2 * 20000
    for t in tasks:
        assert t.outputs and all(not Path(o).is_absolute() for o in t.outputs)


@pytest.mark.parametrize("bad,words", [
    ({"materials": [{"preset": "nope"}], "jobs": [{"kind": "bake"}]}, ["materials[0]", "unknown preset"]),
    ({"materials": [{"preset": "fitzpatrick_i"}], "jobs": [{"kind": "paint"}]}, ["jobs[0]", "kind"]),
    ({"materials": [{"preset": "fitzpatrick_i"}], "jobs": [{"kind": "reference", "photons": -5}]}, ["photons"]),
    ({"materials": [{"preset": "fitzpatrick_i"}], "jobs": [{"kind": "reference", "photons": 40, "chunks": 4}]},
     ["fewer than 16"]),
    ({"materials": [{"preset": "fitzpatrick_i"}], "jobs": [{"kind": "bake", "colour": 1}]}, ["unknown key"]),
    ({"materials": [{"preset": "fitzpatrick_i", "melanin": True}], "jobs": [{"kind": "bake"}]}, ["melanin"]),
    ({"jobs": [{"kind": "bake"}]}, ["missing 'materials'"]),
])
def test_bad_manifests_are_refused_naming_the_field(bad, words):
    with pytest.raises(InputError) as exc:
        expand(bad)
    assert all(w in str(exc.value) for w in words) and "\n" not in str(exc.value)


def test_accuracy_jobs_are_one_task_per_case(tmp_path):
    out = plan(tmp_path, TINY.split("[[jobs]]")[0] + '[[jobs]]\nkind = "accuracy"\nphotons = 2000\n')
    tasks = json.loads((out / "plan.json").read_text())["tasks"]
    assert len(tasks) == 6 and {t["group"] for t in tasks} == {"fitzpatrick_iii.accuracy0"}
    case = "fitzpatrick_iii.accuracy0.550nm_g0.8"
    assert run_task(out, case, main)["status"] == "done"
    rows = json.loads((out / "fitzpatrick_iii" / "accuracy_0" / "550nm_g0.8.json").read_text())["rows"]
    assert {(r["wavelength_nm"], r["g"]) for r in rows} == {(550.0, 0.8)} and len(rows) == 7  # one per model


def test_finished_task_is_skipped_and_a_failed_one_leaves_no_record(tmp_path):
    out = plan(tmp_path)
    tid = "fitzpatrick_iii.reference1.0000"
    first = run_task(out, tid, main)
    assert first["status"] == "done"
    chunk = out / "fitzpatrick_iii" / "reference_1" / "chunk_0000.json"
    stamp = chunk.stat().st_mtime_ns
    assert run_task(out, tid, main)["status"] == "skipped" and chunk.stat().st_mtime_ns == stamp
    chunk.unlink()  # an output lost: the task is not finished any more
    assert run_task(out, tid, main)["status"] == "done" and chunk.is_file()
    bad = plan(tmp_path / "b", TINY.replace('kind = "bake"\nmodel = "multipole"',
                                            'kind = "bake"\nmodel = "multipole"\nblender_version = "3.6"'))
    with pytest.raises(InputError, match="failed"):
        run_task(bad, "fitzpatrick_iii.bake0", main)
    assert not (bad / ".done" / "fitzpatrick_iii.bake0.json").exists()


def test_merge_refuses_incomplete_and_mismatched_chunks(tmp_path):
    out = plan(tmp_path)
    run_task(out, "fitzpatrick_iii.reference1.0000", main)
    with pytest.raises(InputError, match=r"2 of 3 task\(s\) not finished: fitzpatrick_iii.bake0"):
        merge_plan(out)
    a = json.loads((out / "fitzpatrick_iii" / "reference_1" / "chunk_0000.json").read_text())
    b = dict(a, r_mm=[0.5, 2.0], seed=a["seed"] + 1)
    with pytest.raises(InputError, match="'r_mm'"):
        merge_references([a, b], "test")
    with pytest.raises(InputError, match="share seeds"):
        merge_references([a, dict(a)], "test")


def test_merged_chunks_equal_one_run_of_all_photons():
    """k chunks of N photons merged ≈ one run of kN photons: same estimate within statistics, same standard error."""
    stack = Stack((Layer.create([0.05], sigma_s=[8.0], g=[0.8], thickness_mm=math.inf, eta=1.4),), 1.0, 1.0)
    r = np.array([0.3, 1.0, 3.0])
    chunks = [simulate_stack(stack, 20_000, r, seed=100 + 1_000_003 * i).to_json() for i in range(4)]
    merged = merge_references(chunks, "test")
    one = simulate_stack(stack, 80_000, r, seed=7).to_json()
    assert merged["photons"] == one["photons"] == 80_000
    for key in ("R_total", "R"):
        m, s = np.array(merged[key]), np.array(merged[key + "_se"])
        o, so = np.array(one[key]), np.array(one[key + "_se"])
        assert np.all(np.abs(m - o) <= 4 * np.hypot(s, so)), key
        assert np.all((0.6 < s / so) & (s / so < 1.6)), (key, s, so)  # the error shrinks like one run's


def test_openjd_template_validates_and_runs_end_to_end(tmp_path):
    from openjd.model import decode_job_template

    out = plan(tmp_path, fmt="openjd")
    template = json.loads((out / "template.json").read_text())
    decode_job_template(template=template)  # raises on any schema error
    assert [s["name"] for s in template["steps"]] == ["bake", "reference", "merge"]
    res = subprocess.run([str(BIN / "openjd"), "run", str(out / "template.json"), "--step", "merge",
                          "--run-dependencies", "-p", f"MlsCommand={BIN / 'multilayer-skin'}"],
                         capture_output=True, text=True, timeout=600, cwd=tmp_path)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-2000:]
    report = json.loads((out / "report.json").read_text())
    ref = report["references"]["fitzpatrick_iii.reference1"]
    assert ref["photons"] == 4000 and ref["chunks"] == 2
    assert report["bakes"]["fitzpatrick_iii.bake0"]["method"]
    # a rerun of the whole job is a no-op for the tasks (outputs checked) and merges again
    again = subprocess.run([str(BIN / "openjd"), "run", str(out / "template.json"), "--step", "merge",
                            "--run-dependencies", "-p", f"MlsCommand={BIN / 'multilayer-skin'}"],
                           capture_output=True, text=True, timeout=600, cwd=tmp_path)
    assert again.returncode == 0 and again.stdout.count(": skipped") + again.stderr.count(": skipped") == 3


def _node() -> str:
    node = shutil.which("node") or shutil.which("nodejs")
    if node is None:
        subprocess.run(["apt-get", "install", "-y", "nodejs"], capture_output=True, timeout=600)
        node = shutil.which("node") or shutil.which("nodejs")
    if node is None:
        pytest.skip("!!! Flamenco job type NOT checked: node is not installed and could not be installed !!!")
    return node


def test_flamenco_job_type_compiles_the_plan(tmp_path):
    """node checks the syntax and runs compileJob with a stand-in for Flamenco's `author` API: one task per plan
    task running `batch run-task`, and a merge task depending on all of them (Flamenco itself is not run here)."""
    node = _node()
    out = plan(tmp_path, fmt="flamenco")
    js = out / "multilayer_skin_batch.js"
    assert subprocess.run([node, "--check", str(js)], capture_output=True).returncode == 0
    job = json.loads((out / "flamenco_job.json").read_text())
    harness = tmp_path / "harness.js"
    harness.write_text(js.read_text() + """
const author = {
  Task: (name, type) => ({ name, type, commands: [], deps: [],
    addCommand(c) { this.commands.push(c); }, addDependency(t) { this.deps.push(t.name); } }),
  Command: (type, params) => ({ type, params }),
};
const job = { settings: JSON.parse(process.argv[2]).settings, tasks: [], addTask(t) { this.tasks.push(t); } };
compileJob(job);
console.log(JSON.stringify(job.tasks.map((t) => ({ name: t.name, deps: t.deps, args: t.commands[0].params.args,
                                                   exe: t.commands[0].params.exe }))));
""")
    res = subprocess.run([node, str(harness), json.dumps(job)], capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    tasks = json.loads(res.stdout)
    ids = [t["id"] for t in json.loads((out / "plan.json").read_text())["tasks"]]
    assert [t["args"][3] for t in tasks[:-1]] == ids
    assert all(t["args"][:2] == ["batch", "run-task"] and t["exe"] == str(BIN / "multilayer-skin") for t in tasks[:-1])
    assert tasks[-1]["args"][:2] == ["batch", "merge"] and sorted(tasks[-1]["deps"]) == sorted(t["name"] for t in tasks[:-1])
