"""The render job (main job) with tiny frames: outputs, metrics keys, determinism, errors before rendering."""

import json
import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip("bpy")


def cli(*args, timeout=600):
    return subprocess.run([sys.executable, "-m", "multilayer_skin", *args], capture_output=True, text=True,
                          timeout=timeout)


@pytest.mark.slow
def test_tiny_render_job(tmp_path):
    out = tmp_path / "frames"
    res = cli("render", "--preset", "fitzpatrick_v", "--out", str(out), "--resolution", "48", "32", "--samples", "4",
              "--json")
    assert res.returncode == 0, res.stderr[-3000:]
    metrics = json.loads(res.stdout)
    for model in ("brdf", "dipole", "multipole", "reference", "default"):
        assert (out / f"{model}.exr").is_file() and (out / f"{model}.png").is_file()
        m = metrics["models"][model]
        assert m["render_s"] > 0 and m["samples"] >= 4
        if model != "reference":
            assert m["delta_e_mean"] >= 0 and m["delta_e_p95"] >= m["delta_e_mean"] * 0.5
            assert (out / f"diff_{model}.png").is_file()
    for name in ("contact_sheet.png", "metrics.json", "report.md", "profile.png"):
        assert (out / name).is_file()
    assert "ETA" in res.stderr
    assert "ΔE2000" in (out / "report.md").read_text()
    # the shadow-edge anchor: a figure and a number per model, the render's noise floor beside it
    assert (out / "edge.png").is_file() and "Shadow-edge anchor" in (out / "report.md").read_text()
    edge = metrics["edge"]
    assert set(edge["models"]) == {"brdf", "dipole", "multipole", "default"}
    assert all(0 <= v < 2 for d in edge["models"].values() for v in d["max_difference"] + d["noise_fraction"])
    assert edge["models"]["brdf"]["worst"] > 0.15 and edge["monte_carlo"]["photons"] >= 100_000


@pytest.mark.slow
def test_deterministic_for_a_seed(tmp_path):
    from multilayer_skin.addon.blender.render_job import _read

    for name in ("a", "b"):
        res = cli("render", "--preset", "fitzpatrick_iii", "--out", str(tmp_path / name), "--models", "multipole",
                  "--resolution", "32", "24", "--samples", "2", "--seed", "3", "--no-edge")
        assert res.returncode == 0, res.stderr[-2000:]
    assert np.array_equal(_read(tmp_path / "a" / "multipole.exr"), _read(tmp_path / "b" / "multipole.exr"))


def test_errors_before_rendering(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    for args, needle in ((["--out", str(blocker / "sub")], "not writable"), (["--preset", "nope"], "unknown preset"),
                         (["--models", "brdf,fancy"], "unknown model"),
                         (["--roughness", "1.5", "--out", str(tmp_path / "r")], "--roughness"),
                         (["--bake-model", "fancy", "--out", str(tmp_path / "b")], "--bake-model"),
                         (["--scene", str(tmp_path / "none.blend"), "--object", "Head"], "no such file")):
        res = cli("render", *args, "--resolution", "16", "16", "--samples", "1")
        assert res.returncode == 2, (args, res.stderr[-500:])
        assert needle in res.stderr and "Traceback" not in res.stderr
        assert "rendered" not in res.stderr
    assert not (tmp_path / "r").exists() and not (tmp_path / "b").exists()  # refused before --out was made


def test_unknown_object_in_scene(tmp_path):
    import bpy

    bpy.ops.wm.read_factory_settings(use_empty=True)
    path = tmp_path / "scene.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    res = cli("render", "--scene", str(path), "--object", "Nobody", "--out", str(tmp_path / "o"))
    assert res.returncode == 2 and "no object named 'Nobody'" in res.stderr
