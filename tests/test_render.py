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
    assert edge["models"]["brdf"]["worst"] > 0.15 and min(edge["monte_carlo"]["photons"]) >= 60_000  # per band
    # the reference's own noise beside every dE, region means, and the ranking they support
    assert (out / "reference_half_a.exr").is_file() and (out / "reference_half_b.exr").is_file()
    assert metrics["noise_floor"]["delta_e_mean"] >= 0
    assert set(metrics["regions"]) == {"lit skin", "terminator", "backlit ear"}
    assert "shadow edge" in metrics["ranking"] and metrics["reference_anisotropy"] == pytest.approx(0.8)
    for model in ("brdf", "multipole", "default"):
        assert set(metrics["models"][model]["regions"]) == set(metrics["regions"])
    for key, prefix in (("closeup", "closeup_"), ("closeup_terminator", "terminator_")):  # mean free path ~ pixels
        assert metrics[key]["mm_per_pixel"] < 0.5 and metrics[key]["skin_pixels"] > 0
        assert (out / f"{prefix}reference_half_a.exr").is_file() and (out / f"diff_{prefix}multipole.png").is_file()
    assert {"terminator", "backlit ear"} <= set(metrics["ranking"])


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


@pytest.mark.slow
def test_reference_volumes_behind_a_dielectric_match_the_monte_carlo():
    """The comparison's path-traced reference construction (render_scene.layered_reference: an epidermis shell over
    an inset dermis, the object itself a Glass boundary of the skin's index, the preset's g = 0.8) on a flat slab
    under a uniform white world, seen along the normal: by reciprocity its pixel is the normal-incidence albedo,
    the surface's Fresnel reflection plus the diffuse reflectance of the project's Monte Carlo (same three media,
    air above). Within 3 % per channel. Two faults this found: Cycles' Filter Glossy (default 1) roughened the glass
    after a volume bounce (27 % dark), and a shell with two shaders (glass outside, transparent inside) broke the
    volume stack (7–11 % dark)."""
    pytest.importorskip("numba")
    from multilayer_skin.addon.blender import cycles_harness as H
    from multilayer_skin.addon.blender import render_scene as S
    from multilayer_skin.addon.blender.edge_anchor import rgb_stack
    from multilayer_skin.addon.physics.montecarlo import simulate_stack
    from multilayer_skin.addon.skin.presets import load_library

    skin = load_library("/nonexistent").get("fitzpatrick_iii").skin
    stack = rgb_stack(skin, [614.0, 564.0, 449.0])
    mc = simulate_stack(stack, 60_000, np.array([0.0, 1.0]))
    want = mc.R_total * (1 - mc.R_specular) + mc.R_specular
    sc, slab = H.white_world_slab(256)

    def layer(lay):
        return {"sigma_a": lay.sigma_a.tolist(), "sigma_s": (lay.sigma_s_reduced / (1 - lay.g)).tolist()}

    S.layered_reference(layer(stack.layers[0]), layer(stack.layers[1]), skin.epidermis_mm, skin.anisotropy, [slab],
                        1.0, eta=skin.eta, roughness=0.0)
    H.albedo_camera(sc, slab)
    got = H.mean_over_seeds(sc)
    assert got == pytest.approx(want, rel=0.03), (got, want)


@pytest.mark.parametrize("sigma_a,sigma_s", [((0.05, 0.2, 0.9), (20.0, 25.0, 30.0)), ((0.0, 1.0, 5.0), (3.0, 0.0, 2.0)),
                                             ((2.0, 2.0, 2.0), (0.0, 0.0, 0.0))])
def test_principled_volume_inputs_give_the_coefficients(sigma_a, sigma_s):
    """Cycles' Principled Volume (svm_node_principled_volume) scatters Color·Density and absorbs
    max(1 − Color, 0)·max(1 − √AbsorptionColor, 0)·Density: the inputs chosen for the reference's media give back σa
    and σs exactly, all within the sockets' [0, 1]."""
    from multilayer_skin.addon.blender.render_scene import principled_volume_inputs

    density, color, absorption = principled_volume_inputs(sigma_a, sigma_s)
    color, absorption = np.array(color), np.array(absorption)
    assert np.all((0 <= color) & (color <= 1)) and np.all((0 <= absorption) & (absorption <= 1))
    scatter = color * density
    absorb = np.maximum(1 - color, 0) * np.maximum(1 - np.sqrt(absorption), 0) * density
    assert scatter == pytest.approx(sigma_s, abs=1e-12) and absorb == pytest.approx(sigma_a, abs=1e-12)


def test_reference_media_fit_cycles_closure_budget():
    """Cycles sizes a shader's closures statically (ShaderGraph::get_num_closures: 32 per volume closure node, 2 per
    glass, 8 per Principled BSDF, 1 otherwise) and warned "Maximum number of closures exceeded: 65 > 64" for the
    reference's media (Volume Absorption + Volume Scatter + a transparent surface). Every material the reference
    builds now fits in 64."""
    bpy = pytest.importorskip("bpy")
    from multilayer_skin.addon.blender import cycles_harness as H
    from multilayer_skin.addon.blender import render_scene as S

    H.reset_scene(4, 1)
    slab = H._box("slab", 400.0, 100.0, H.AXIS_OFFSET)
    layer = {"sigma_a": [0.05, 0.2, 0.9], "sigma_s": [20.0, 25.0, 30.0]}
    S.layered_reference(layer, layer, 0.1, 0.8, [slab], 1.0, eta=1.4, roughness=0.4)
    cost = {"PRINCIPLED_VOLUME": 32, "VOLUME_SCATTER": 32, "VOLUME_ABSORPTION": 32, "BSDF_GLASS": 2,
            "BSDF_PRINCIPLED": 8, "SUBSURFACE_SCATTERING": 3}
    counted = 0
    for mat in bpy.data.materials:
        if mat.node_tree is None:
            continue
        closures = [n for n in mat.node_tree.nodes if n.outputs and n.outputs[0].type == "SHADER"
                    and n.type not in ("ADD_SHADER", "MIX_SHADER")]
        total = sum(cost.get(n.type, 1) for n in closures)
        assert total <= 64, (mat.name, [n.type for n in closures])
        counted += bool(closures)
    assert counted >= 2  # the media and the surface


def test_edge_strip_adds_rows_where_bins_hold_one_column():
    """render_edge's strip: the middle columns are re-rendered with rows of their own and joined to the frame's.
    Outside the strip the columns are the plain frame's, bit for bit (same seed); inside, the noise (the rows'
    spread over √rows) falls as √(rows / (rows + strip rows)) (4 + 16 rows: 0.45×; accepted below 0.7×) and the
    means agree with the plain frame's within four joint standard errors."""
    from multilayer_skin.addon.blender import cycles_harness as H

    def lobe():
        return H.principled_lobe_material("lobe", "RANDOM_WALK", (0.8, 0.6, 0.4), (1.0, 0.5, 0.25))

    kw = dict(half_width_mm=3.0, columns=48, rows=4, samples=16, seed=3)
    x0, E0, n0 = H.render_edge(lobe, **kw)
    x1, E1, n1 = H.render_edge(lobe, strip=(12, 16), **kw)
    assert np.array_equal(x0, x1)
    mid = np.zeros(48, dtype=bool)
    mid[18:30] = True
    assert np.array_equal(E0[:, ~mid], E1[:, ~mid]) and np.array_equal(n0[:, ~mid], n1[:, ~mid])
    assert np.all(n1[:, mid].sum(axis=1) < 0.7 * n0[:, mid].sum(axis=1)), (n1[:, mid], n0[:, mid])
    assert np.all(np.abs(E1[:, mid] - E0[:, mid]) <= 4 * np.hypot(n0[:, mid], n1[:, mid]) + 1e-6)
    with pytest.raises(ValueError, match="strip"):
        H.render_edge(lobe, strip=(11, 16), **kw)
