"""Per-shot planning (#20): footprints against the camera's closed form, the budget's choice, the CLI contracts.

Closed forms: a surface facing a perspective camera at depth D (scene units) is D · sensor / (lens · pixels)
units per pixel (the sensor size applies to the larger image axis with AUTO fit); orthographic is
ortho_scale / pixels. The predicted errors are checked against their definition's limits: a footprint
far coarser than the SSS blur sees no blur (BRDF only within budget); a fine one sees the full profile.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from multilayer_skin.addon.errors import InputError
from multilayer_skin.addon.skin.presets import load_library
from multilayer_skin.addon.physics.models import BEST_MODEL
from multilayer_skin.addon.studies.shot_budget import MIN_SAVING, frequency_response, pattern_delta_e, plan_skin

SKIN = load_library("/nonexistent").get("fitzpatrick_iii").skin


def test_frequency_response_of_a_gaussian_is_its_closed_form():
    """R(r) = e^{−r²/2s²}/(2πs²) has R̂(k) = e^{−k²s²/2} (unit total)."""
    s = 0.7
    r = np.concatenate([[0.0], np.geomspace(1e-4, 12.0, 4000)])
    R = np.exp(-r**2 / (2 * s * s)) / (2 * math.pi * s * s)
    k = np.array([0.0, 0.5, 1.0, 2.0, 4.0])
    got = frequency_response(r, R[None, :], np.array([1.0]), k)[0]
    assert got == pytest.approx(np.exp(-k**2 * s * s / 2), abs=2e-4)


def test_identical_responses_have_no_error_and_brdf_sees_no_blur_at_coarse_footprints():
    k = np.array([0.0, 1.0, 3.0])
    hat = np.array([[0.5, 0.3, 0.1], [0.3, 0.2, 0.05], [0.2, 0.1, 0.02]])
    assert pattern_delta_e(hat, hat, k, 0.1, "Linear Rec.709") == 0.0
    far, near = plan_skin(SKIN, (20.0, 40.0)), plan_skin(SKIN, (0.05, 0.1))
    brdf = lambda p: next(c for c in p["candidates"] if c["model"] == "brdf")  # noqa: E731
    assert brdf(far)["blur_delta_e"] < 0.5  # no blur is resolved far away ...
    # ... but Cycles' random walk still brightens towards grazing views and a Lambertian stand-in does not
    assert brdf(far)["predicted_delta_e"] == pytest.approx(brdf(far)["blur_delta_e"] + brdf(far)["view_angle_delta_e"])
    assert brdf(far)["view_angle_delta_e"] == brdf(near)["view_angle_delta_e"] > 0.5  # the same at any distance
    assert far["chosen"] != "brdf" and far["max_lobes"] == 1 and far["radial_range_mm"][0] == pytest.approx(10.0)
    assert near["chosen"] != "brdf" and brdf(near)["blur_delta_e"] > 5.0  # a close-up resolves the blur
    assert near["predicted_delta_e"] <= 1.0 and near["time_saved_ms"] >= 0.0
    assert near["radial_range_mm"][0] < 0.05 and near["fit_error"] >= far["fit_error"]
    for bad in ((0.0, 1.0), (2.0, 1.0), (float("nan"), 1.0)):
        with pytest.raises(InputError, match="--footprint-mm"):
            plan_skin(SKIN, bad)
    with pytest.raises(InputError, match="--budget-de"):
        plan_skin(SKIN, (1.0, 1.0), budget_de=-1)


def _scene(path, *, ortho=False):
    """A 10 cm skin plane 2 units in front of a 50 mm camera (1 unit = 1 m), 400 × 200 px; saved to ``path``."""
    bpy = pytest.importorskip("bpy")
    import multilayer_skin

    bpy.ops.wm.read_factory_settings(use_empty=True)
    multilayer_skin.register()
    try:
        sc = bpy.context.scene
        sc.render.resolution_x, sc.render.resolution_y, sc.render.resolution_percentage = 400, 200, 100
        bpy.ops.mesh.primitive_plane_add(size=0.1, location=(0, 0, 0))
        plane = bpy.context.object
        mat = bpy.data.materials.new("Skin")
        plane.data.materials.append(mat)
        with bpy.context.temp_override(material=mat):
            bpy.ops.multilayer_skin.preset_apply(name="fitzpatrick_iii")
        cam_data = bpy.data.cameras.new("Cam")
        cam_data.lens, cam_data.sensor_width = 50.0, 36.0
        if ortho:
            cam_data.type, cam_data.ortho_scale = "ORTHO", 0.4
        cam = bpy.data.objects.new("Cam", cam_data)
        cam.location = (0, 0, 2.0)
        sc.collection.objects.link(cam)
        sc.camera = cam
        bpy.ops.wm.save_as_mainfile(filepath=str(path))
        from multilayer_skin.addon.blender.shot_plan import object_footprint

        return object_footprint(sc, cam, plane, 1000.0)
    finally:
        multilayer_skin.unregister()


def test_footprint_matches_the_camera_closed_form(tmp_path):
    lo, hi = _scene(tmp_path / "persp.blend")
    assert lo == pytest.approx(2.0 * 36.0 / (50.0 * 400) * 1000.0, rel=1e-6) and hi == pytest.approx(lo, rel=1e-6)
    lo, hi = _scene(tmp_path / "ortho.blend", ortho=True)
    assert lo == pytest.approx(0.4 / 400 * 1000.0, rel=1e-6) and hi == lo  # float32 ortho_scale


def _saved_model(path) -> str:
    bpy = pytest.importorskip("bpy")
    import multilayer_skin

    multilayer_skin.register()
    try:
        bpy.ops.wm.open_mainfile(filepath=str(path))
        return bpy.data.materials["Skin"].multilayer_skin.model
    finally:
        multilayer_skin.unregister()


def test_cli_plan_and_bake_footprint_contracts(tmp_path):
    _scene(tmp_path / "shot.blend")
    run = lambda *a: subprocess.run([sys.executable, "-m", "multilayer_skin", *a], capture_output=True, text=True,  # noqa: E731
                                    timeout=600)
    res = run("plan", "--scene", str(tmp_path / "shot.blend"), "--json")
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    assert out["camera"] == "Cam" and len(out["materials"]) == 1
    row = out["materials"][0]
    for key in ("material", "footprint_mm_per_px", "chosen", "model", "predicted_delta_e", "time_ms",
                "full_time_ms", "time_saved_ms", "candidates"):
        assert key in row, key
    assert row["footprint_mm_per_px"][0] == pytest.approx(3.6, rel=1e-6)
    assert row["predicted_delta_e"] <= 1.0
    res = run("plan", "--scene", str(tmp_path / "shot.blend"), "--apply", "--json")
    assert res.returncode == 0, res.stderr
    applied = json.loads(res.stdout)["materials"][0]
    assert applied["applied_model"] == applied["model"]
    # the fastest setting within budget, or the best model where nothing saves MIN_SAVING of its time
    within = [c for c in applied["candidates"] if c["predicted_delta_e"] <= applied["budget_delta_e"]]
    fastest = min(within, key=lambda c: c["time_ms"])
    if fastest["time_ms"] <= (1.0 - MIN_SAVING) * applied["full_time_ms"]:
        assert applied["chosen"] == fastest["setting"] and applied["time_saved_ms"] > 0
    else:
        assert applied["chosen"] == BEST_MODEL and applied["time_saved_ms"] == 0
    assert _saved_model(tmp_path / "shot.blend") == applied["applied_model"]  # --apply saved the file
    res = run("plan", "--scene", str(tmp_path / "shot.blend"), "--camera", "Nope")
    assert res.returncode == 2 and "--camera" in res.stderr and "Traceback" not in res.stderr
    res = run("bake", "--preset", "fitzpatrick_iii", "--footprint-mm", "30", "--json")
    assert res.returncode == 0, res.stderr
    bake = json.loads(res.stdout)
    assert bake["plan"]["footprint_mm_per_px"] == [30.0, 30.0] and bake["model"] == bake["plan"]["model"]
    assert bake["footprint_mm"] == 30.0 and bake["fit_radial_range_mm"][0] == pytest.approx(15.0)
    assert bake["n_lobes"] <= bake["plan"]["max_lobes"] and bake["plan"]["radial_range_mm"][0] == pytest.approx(15.0)
    for bad in (["--footprint-mm", "-1"], ["--footprint-mm", "1", "--model", "multipole"]):
        res = run("bake", "--preset", "fitzpatrick_iii", *bad)
        assert res.returncode == 2 and "Traceback" not in res.stderr, res.stderr


def test_blender_command_plans_the_open_file(tmp_path, capsys):
    """``blender -b FILE.blend -c multilayer_skin plan --json``: Blender opens the file, then runs the add-on's
    command handler with the arguments after the command name; the same handler here, with the file open."""
    bpy = pytest.importorskip("bpy")
    import multilayer_skin

    _scene(tmp_path / "shot.blend")
    multilayer_skin.register()
    try:
        bpy.ops.wm.open_mainfile(filepath=str(tmp_path / "shot.blend"))
        capsys.readouterr()
        assert multilayer_skin._cli_handler(["plan", "--json"]) == 0
        out = json.loads(capsys.readouterr().out)
        assert out["file"] == str(tmp_path / "shot.blend") and out["camera"] == "Cam"
        row = out["materials"][0]
        assert row["footprint_mm_per_px"][0] == pytest.approx(3.6, rel=1e-6) and row["predicted_delta_e"] <= 1.0
        assert multilayer_skin._cli_handler(["plan", "--camera", "Nope"]) == 2
    finally:
        multilayer_skin.unregister()


def test_plan_shot_operator_writes_the_readout_and_applies(tmp_path):
    bpy = pytest.importorskip("bpy")
    import multilayer_skin

    _scene(tmp_path / "shot.blend")
    multilayer_skin.register()
    try:
        bpy.ops.wm.open_mainfile(filepath=str(tmp_path / "shot.blend"))
        mat = bpy.data.materials["Skin"]
        with bpy.context.temp_override(material=mat):
            assert bpy.ops.multilayer_skin.plan_shot(apply=True) == {"FINISHED"}
        s = mat.multilayer_skin
        assert s.shot_plan.startswith("this shot: 3.6–3.6 mm/px;") and "ΔE" in s.shot_plan
        assert s.model in ("multipole", "multipole-ad", "pbd-ad", "transport")
        assert s.footprint_mm == pytest.approx(3.6, rel=1e-5) and s.max_lobes >= 1  # the bake fits what pixels see
    finally:
        multilayer_skin.unregister()


@pytest.mark.slow
def test_predicted_error_is_conservative_against_renders(tmp_path):
    """A close-up and a far shot of the default scene's head (tiny frames): the plan's choice rendered against the
    best model, same seed, differs by no more than predicted plus the renders' noise floor, and so does BRDF only
    (its blur error plus the view-angle term) at both distances."""
    pytest.importorskip("bpy")
    from multilayer_skin.addon.blender.shot_check import check_distances

    rows = check_distances(SKIN, resolution=(64, 48), samples=32, distances={"close-up": 1.3, "far": 40.0},
                           out_dir=tmp_path)
    close, far = rows
    assert close["footprint_mm_per_px"][0] < far["footprint_mm_per_px"][0]
    for row in (close, far):
        assert row["chosen"] != "brdf" and row["conservative"] and row["brdf_conservative"], row
    assert far["brdf_measured_delta_e"] > far["measured_delta_e"]  # the view-angle term is real, not noise
