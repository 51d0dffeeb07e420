"""Bake: contract, version semantics, reachability, lookups; node group in pip bpy; closed loop in Cycles."""

import json
import math
import subprocess
import sys

import numpy as np
import pytest
from multilayer_skin.addon.bake.bake import bake
from multilayer_skin.addon.bake.cycles_model import (atan_fit_albedo, calibration, semantics, to_version,
                                                     van_de_hulst_color)
from multilayer_skin.addon.errors import InputError
from multilayer_skin.addon.skin.presets import load_library

LIB = load_library("/nonexistent")


@pytest.fixture(scope="module")
def baked():
    return bake(LIB.get("fitzpatrick_iii").skin, "skin", method="RANDOM_WALK_SKIN", max_lobes=1)


def test_contract(baked):
    out = baked.to_json()
    for key in ("blender_version", "method", "lobes", "cycles_R_total", "target_R_total", "fit_error", "warnings"):
        assert key in out
    assert sum(lobe["weight"] for lobe in out["lobes"]) == pytest.approx(1.0)
    for lobe in out["lobes"]:
        assert {"weight", "base_color", "radius_mm", "ior", "anisotropy"} <= set(lobe)
        assert all(0 <= c <= 1 for c in lobe["base_color"]) and all(r > 0 for r in lobe["radius_mm"])
    # what the group renders is the target (per entering flux) × the light the rough surface lets in
    assert out["cycles_R_total"] == pytest.approx(np.array(out["target_R_total"]) * out["light_entering"], rel=2e-3)
    assert all(e["max_cdf_error"] < 0.2 for e in out["fit_error"])


def test_totals_follow_measured_table(baked):
    """The Base Color chosen reproduces the target total through the *measured* Cycles response (measured on the
    group's Principled lobe with its specular layer at roughness 0.4, the bake's roughness here)."""
    resp = calibration()["RANDOM_WALK_SKIN"]
    lobe = baked.lobes[0]
    want = np.array(baked.target_R_total) * baked.light_entering
    assert resp.total_at(lobe["base_color"]) == pytest.approx(want, rel=2e-3)


def test_version_switch():
    params = LIB.get("fitzpatrick_ii").skin
    old = bake(params, "skin", blender_version="5.0", method="RANDOM_WALK", max_lobes=1)
    new = bake(params, "skin", blender_version="5.2", method="RANDOM_WALK", max_lobes=1)
    assert old.semantics == "legacy-4pi" and new.semantics == "mfp-vdh"
    assert old.calibration_measured_in.startswith("5.0") and new.calibration_measured_in.startswith("5.2")
    # the conversion for a 5.2 walk without a 5.2 table: same σt (radius / 4π) and the same single-scattering
    # albedo through each version's own inversion (van de Hulst forward form, physics.md §6.2)
    color, radius = to_version("RANDOM_WALK", np.array(old.lobes[0]["base_color"]),
                               np.array(old.lobes[0]["radius_mm"]), semantics("5.2"))
    assert radius == pytest.approx(np.array(old.lobes[0]["radius_mm"]) / (4 * math.pi))
    s = np.sqrt(1 - atan_fit_albedo(np.array(old.lobes[0]["base_color"])))
    assert color == pytest.approx((1 - s) * (1 - 0.139 * s) / (1 + 1.17 * s))
    # 5.2 is measured: its bake fits the 5.2 table and lands on the conversion within the tables' agreement
    assert np.array(new.lobes[0]["radius_mm"]) == pytest.approx(radius, rel=0.03)
    assert np.array(new.lobes[0]["base_color"]) == pytest.approx(color, abs=0.01)
    assert bake(params, "skin", blender_version="4.2", max_lobes=1).warnings
    assert any("quarter pixel" in w for w in semantics("4.2").notes)
    with pytest.raises(InputError, match="4.2"):
        semantics("4.1")


def test_atan_fit_matches_published_values():
    """blender.md §1.3: α(0.2) = 0.6134, α(0.5) = 0.9137, α(0.8) = 0.99175, α(0.9) = 0.99923 (g = 0)."""
    assert atan_fit_albedo(np.array([0.2, 0.5, 0.8, 0.9])) == pytest.approx([0.6134, 0.9137, 0.99175, 0.99923],
                                                                             abs=2e-4)
    # van de Hulst closed-form inverse (physics.md §6.2) round-trips with our forward form
    A = np.array([0.1, 0.5, 0.9])
    s = 4.09712 + 4.20863 * A - np.sqrt(9.59217 + 41.6808 * A + 17.7126 * A**2)
    assert van_de_hulst_color(1 - s**2) == pytest.approx(A, abs=2e-5)


def test_unreachable_target_is_reported():
    res = bake(LIB.get("spectralon").stack, "stack", method="RANDOM_WALK", max_lobes=1)
    assert any("outside what RANDOM_WALK can render" in w for w in res.warnings)
    assert max(res.cycles_R_total) < 0.96


def test_mixed_indices_fall_back_with_a_warning():
    """The default (transport) needs one index: a 1.4 over 1.44 stack is baked with pbd and says so."""
    from multilayer_skin.addon.physics.layers import Layer, Stack

    st = Stack((Layer.create([0.3, 0.5, 1.0], [5.0, 6.0, 8.0], 0.25, 1.4),
                Layer.create([0.05, 0.3, 0.6], [2.4, 3.0, 4.5], math.inf, 1.44)), 1.0, 1.44)
    res = bake(st, "stack", max_lobes=1)
    assert any("transport needs one refractive index" in w and "used pbd" in w for w in res.warnings)
    assert all(0 < t < 1 for t in res.target_R_total)


def test_bad_arguments():
    p = LIB.get("fitzpatrick_iii").skin
    for kw, field in (({"method": "BURLEY"}, "--method"), ({"max_lobes": 0}, "--max-lobes"),
                      ({"tolerance": 2.0}, "--tolerance"), ({"blender_version": "x"}, "--blender-version")):
        with pytest.raises(InputError) as exc:
            bake(p, "skin", **kw)
        assert field in str(exc.value)


def test_footprint_fits_only_what_pixels_resolve():
    """A pixel of F mm averages what lies inside F/2: the fit compares CDFs from there (its energy still counts). A
    fit over fewer radii is never worse than the whole-profile fit there, and a footprint wider than the profile
    leaves only the total (one lobe, no shape error)."""
    p = LIB.get("fitzpatrick_iii").skin
    whole = bake(p, "skin", model="multipole")
    assert whole.to_json()["footprint_mm"] is None
    prev = max(e["max_cdf_error"] for e in whole.fit_error)
    for F in (0.5, 2.0, 30.0):
        res = bake(p, "skin", model="multipole", footprint_mm=F)
        assert res.fit_radial_range_mm[0] == pytest.approx(F / 2) and res.to_json()["footprint_mm"] == F
        err = max(e["max_cdf_error"] for e in res.fit_error)
        assert err <= prev + 1e-3, (F, err, prev)
        prev = err
    assert res.n_lobes == 1 and err < 1e-3 and res.cycles_R_total == pytest.approx(whole.cycles_R_total, rel=1e-6)
    for bad in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(InputError, match="--footprint-mm"):
            bake(p, "skin", model="multipole", footprint_mm=bad)


def test_view_response_table_is_sane():
    """The measured view-angle table: ratio 1 along the normal, growing towards grazing views, more for darker
    channels (fewer scatterings, the start depth matters more); its area mean over a sphere lies between the
    normal's and the 85° value (∫₀¹ 2μ dμ = 1 weights)."""
    from multilayer_skin.addon.bake.cycles_model import METHODS, view_response

    table = view_response()
    for m in METHODS:
        rows = table.ratio[m]
        assert np.allclose(rows[:, 0], 1.0) and np.all(np.diff(rows, axis=1) >= -2e-3)
        assert np.all(np.diff(rows[:, -1]) < 0)  # darker skin, larger ratio
        for t in (0.1, 0.4, 0.8):
            mean = table.object_mean(m, t)
            assert 1.0 < mean < float(table.ratio_at(m, t, 85.0))


def test_lookup_error_at_off_sample_points():
    from multilayer_skin.addon.bake.lookup import build_lookup, lookup_error

    params = LIB.get("fitzpatrick_iii").skin
    base = bake(params, "skin", method="RANDOM_WALK_SKIN", max_lobes=1, model="multipole")
    lk = build_lookup(params, base, "melanin", points=5, model="multipole")
    assert lk.color_ratio[2] == pytest.approx(np.ones((1, 3)), rel=1e-6)  # x = 0.5 is the preset itself
    err = lookup_error(params, base, lk, model="multipole")
    assert err["max_color_error"] < 0.15 and err["max_radius_error"] < 0.15


def test_lookup_samples_on_threads_equal_one_by_one():
    """The lookups' samples run on threads sharing the transport's caches: each map's ratios equal a bake of each
    sample alone, in order, with the caches cleared (exact to the bake's own run-to-run rounding); progress counts
    every sample; a cancel set before the start runs none."""
    import threading

    from multilayer_skin.addon.bake.lookup import _bake_like, build_lookups, map_to_value
    from multilayer_skin.addon.physics.models import get_model

    params = LIB.get("fitzpatrick_iii").skin
    base = bake(params, "skin", engine="both")
    calls = []
    lookups = build_lookups(params, base, ("melanin", "hemoglobin"), points=3,
                            progress=lambda done, total: calls.append((done, total)))
    assert sorted(calls) == [(1, 4), (2, 4), (3, 4), (4, 4)]
    c0 = np.array([lobe["base_color"] for lobe in base.lobes + base.eevee["lobes"]])
    for key, lk in lookups.items():
        for j, x in enumerate((0.0, 1.0)):
            skin = params.replace(**{key: float(map_to_value(getattr(params, key), x, 2.0, key))})
            get_model("transport").clear_caches()
            alone = _bake_like(skin, base)  # the same bake, in this thread
            c = np.array([lobe["base_color"] for lobe in alone.lobes + alone.eevee["lobes"]])
            assert lk.color_ratio[2 * j] == pytest.approx(c / c0, rel=1e-9, abs=1e-12), (key, x)
        assert lk.color_ratio[1] == pytest.approx(np.ones_like(c0), rel=1e-12)  # x = ½: the preset itself
    stop = threading.Event()
    stop.set()
    ran = []
    with pytest.raises(InputError, match="cancelled"):
        build_lookups(params, base, ("melanin",), points=3, progress=lambda d, t: ran.append(d), cancel=stop)
    assert ran == []


def test_cli_bake_json():
    res = subprocess.run([sys.executable, "-m", "multilayer_skin", "bake", "--preset", "fitzpatrick_v", "--max-lobes",
                          "1", "--json"], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    assert out["blender_version"] == "5.0" and len(out["lobes"]) == 1 and len(out["fit_error"]) == 3
    bad = subprocess.run([sys.executable, "-m", "multilayer_skin", "bake", "--preset", "nope"], capture_output=True,
                         text=True, timeout=120)
    assert bad.returncode == 2 and "unknown preset" in bad.stderr


# ----------------------------------------------------------------------------- Blender (pip bpy)
bpy = pytest.importorskip("bpy")


def test_node_group_idempotent(baked):
    from multilayer_skin.nodes.skin_group import apply_to_material

    bpy.ops.wm.read_factory_settings(use_empty=True)
    mat = bpy.data.materials.new("Skin")
    user = mat.node_tree.nodes.new("ShaderNodeValue")  # a node of the user's, outside the group
    node = apply_to_material(mat, baked.to_json(), None, 0.4, 1000.0)
    mix = mat.node_tree.nodes.new("ShaderNodeMath")
    mat.node_tree.links.new(user.outputs[0], node.inputs["Melanin Map"])
    again = apply_to_material(mat, baked.to_json(), None, 0.35, 1000.0)
    groups = [g.name for g in bpy.data.node_groups]
    assert groups == ["Multilayer Skin (Skin)"] and again == node  # named after its material, never a .001
    assert node.inputs["Melanin Map"].is_linked and user.name in mat.node_tree.nodes and mix.name in mat.node_tree.nodes
    out = next(n for n in mat.node_tree.nodes if n.bl_idname == "ShaderNodeOutputMaterial")
    assert out.inputs["Surface"].links[0].from_node == node


@pytest.mark.slow
def test_closed_loop_cycles_cdf(baked):
    """Render the baked SSS with the radial-CDF recipe and compare with the target layered profile's CDF.

    Bound per point: the bake's own reported fit error for that channel + 4 × the measured render noise
    (seed-to-seed spread of two renders) + the calibration table's noise (±0.001 per value, blender.md §2,
    taken as 0.003 for interpolation).
    """
    from multilayer_skin.addon.bake.fit import profile_cdf
    from multilayer_skin.addon.blender.cycles_harness import measure_baked_cdf

    target = baked.target
    cdf = profile_cdf(target)
    radii = [0.1, 0.3, 1.0, 3.0]
    measured, noise = measure_baked_cdf(baked.to_json(), radii)
    for c in range(3):
        want = np.interp(radii, target.r_mm, cdf[c]) * baked.light_entering[c]  # per incident flux, as rendered
        bound = baked.fit_error[c]["max_cdf_error"] * target.R_total[c] + 4 * noise[c] + 0.003
        assert np.all(np.abs(measured[c] - want) <= bound), (c, measured[c], want, bound)


SKIN_PRESETS = [p.name for p in LIB.presets.values() if p.kind == "skin"]


@pytest.mark.slow
@pytest.mark.parametrize("name", SKIN_PRESETS)
def test_closed_loop_cycles_total(name):
    """Issue #14: what Cycles renders with the node group as built (specular layer on, the preset's roughness; the
    highlight rendered alone and subtracted) is the bake's stated ``cycles_R_total`` within 1 % per channel
    (4096 samples, two seeds), and that statement is the physically right one: the target (per unit flux
    entering) × the light the surface lets in, 1 − E with E the rough dielectric's albedo at normal incidence
    (checked here against the smooth Fresnel closed form it must stay close to at skin roughness).
    A world that lit the slab (the Background node's 0.05 grey default) had read 5 % high."""
    from multilayer_skin.addon.blender.cycles_harness import measure_baked_cdf

    preset = LIB.get(name)
    roughness = float(preset.surface.get("roughness", 0.4))
    res = bake(preset.skin, "skin", roughness=roughness)
    measured, noise = measure_baked_cdf(res.to_json(), [None], seeds=(3, 4), samples=4096, roughness=roughness)
    claim = np.array(res.cycles_R_total)
    assert np.all(np.abs(measured[:, 0] - claim) <= 0.01 * claim), (measured[:, 0], claim, noise[:, 0])
    f0 = ((preset.skin.eta - 1) / (preset.skin.eta + 1)) ** 2
    assert res.light_entering[0] == pytest.approx(1 - f0, abs=2e-3)
    reachable = [e["total_error"] for e in res.fit_error]
    assert claim == pytest.approx(np.array(res.target_R_total) * res.light_entering, rel=2e-3), reachable


@pytest.mark.slow
def test_view_angle_response_of_a_baked_skin(baked):
    """Closed loop of the view-angle table with another material: the baked group (its own lobe albedos, specular
    off) renders at 60° from the normal what the table predicts for its normal-view totals, within 1 % + noise."""
    pytest.importorskip("bpy")
    import bpy
    from multilayer_skin.addon.bake.cycles_model import view_response
    from multilayer_skin.addon.blender import cycles_harness as H
    from multilayer_skin.nodes.skin_group import apply_to_material

    def make():
        mat = bpy.data.materials.new("baked")
        node = apply_to_material(mat, baked.to_json(), None, 0.4, 1.0)
        for inner in node.node_tree.nodes:
            if inner.bl_idname == "ShaderNodeBsdfPrincipled":
                inner.inputs["Specular IOR Level"].default_value = 0.0
        return mat

    vals = H.view_response(make, [0.0, 60.0], samples=512)
    got = vals[1] / vals[0]
    want = np.array([view_response().ratio_at(baked.method, t, 60.0) for t in vals[0]])
    assert got == pytest.approx(want, abs=0.01 + 0.005), (got, want)


@pytest.mark.slow
def test_measurement_world_emits_nothing(tmp_path):
    """The measurement scene's world adds no light: a white diffuse plane with no lamp renders black."""
    bpy = pytest.importorskip("bpy")
    from multilayer_skin.addon.blender import cycles_harness as H

    sc = H.reset_scene(samples=16)
    bpy.ops.mesh.primitive_plane_add(size=10.0)
    mat, out = H.empty_material("white")
    bsdf = mat.node_tree.nodes.new("ShaderNodeBsdfDiffuse")
    bsdf.inputs["Color"].default_value = (1, 1, 1, 1)
    mat.node_tree.links.new(bsdf.outputs[0], out.inputs["Surface"])
    bpy.context.object.data.materials.append(mat)
    cam = bpy.data.objects.new("cam", bpy.data.cameras.new("cam"))
    cam.location = (0, 0, 5)
    sc.collection.objects.link(cam)
    sc.camera = cam
    sc.render.resolution_x = sc.render.resolution_y = 8
    sc.render.filepath = str(tmp_path / "black.exr")
    bpy.ops.render.render(write_still=True)
    assert float(np.max(H.read_exr_mean(str(tmp_path / "black.exr")))) < 1e-6


def test_cdf_slopes_match_finite_differences():
    """The fit's analytic Jacobian rests on ∂C/∂A and ∂C/∂ln(a/r) of the measured response's interpolant and on
    ∂T/∂A: a central difference (away from the grid's nodes, where the interpolant is smooth) must agree."""
    resp = calibration()["RANDOM_WALK"]
    rng = np.random.default_rng(3)
    A = rng.uniform(resp.albedo[1], resp.albedo[-2], 40)
    x = rng.uniform(np.log(resp.a_over_r[1]), np.log(resp.a_over_r[-2]), (40, 5))
    val, d_a, d_x = resp.cdf_with_slopes(A, np.exp(x))
    h = 1e-7
    num_a = (resp.cdf_many(A + h, np.exp(x)) - resp.cdf_many(A - h, np.exp(x))) / (2 * h)
    num_x = (resp.cdf_many(A, np.exp(x + h)) - resp.cdf_many(A, np.exp(x - h))) / (2 * h)
    assert np.allclose(val, resp.cdf_many(A, np.exp(x)))
    assert np.allclose(d_a, num_a, rtol=1e-5, atol=1e-6) and np.allclose(d_x, num_x, rtol=1e-5, atol=1e-6)
    num_t = (resp.total_at(A + h) - resp.total_at(A - h)) / (2 * h)
    assert np.allclose(resp.total_slope(A), num_t, rtol=1e-5, atol=1e-6)
    # and cdf_at (the scalar form the rest of the code uses) is the same interpolant
    assert np.allclose(resp.cdf_at(float(A[0]), np.exp(x[0])), val[0])
