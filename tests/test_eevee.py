"""EEVEE (issue #17): the measured response table against published and closed-form facts, the EEVEE fit, the
bake's engines, one material with an output per engine, and the closed loop in EEVEE itself (slow, ≤ 64² px)."""

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from multilayer_skin.addon.bake.bake import bake
from multilayer_skin.addon.bake.eevee_model import measured_versions, response, response_for
from multilayer_skin.addon.errors import InputError
from multilayer_skin.addon.physics.edge_response import edge_exitance
from multilayer_skin.addon.physics.fresnel import rough_dielectric_reflectance
from multilayer_skin.addon.skin.presets import load_library

SKIN_PRESETS = [n for n, p in load_library(None).presets.items() if p.kind == "skin"]


def burley_edge(d_mm: float, x_mm: np.ndarray) -> np.ndarray:
    """Normalised edge of Christensen & Burley's (2015) diffusion profile R(r) = (e^{−r/d} + e^{−r/3d}) / (8π d r)
    (total 1), through the closed-form edge map of :mod:`edge_response`."""
    r = np.concatenate([[0.0], np.geomspace(1e-6, 60 * d_mm, 4000)])
    R = np.zeros_like(r)
    R[1:] = (np.exp(-r[1:] / d_mm) + np.exp(-r[1:] / (3 * d_mm))) / (8 * np.pi * d_mm * r[1:])
    return edge_exitance(r, R[None], np.array([1.0]), x_mm)[0]


#: Each shipped table and how its Radius reads: 5.0's as 4π × Burley's d·s, 5.2's as d·s itself (measured; Cycles'
#: 5.2 random walk dropped the same 4π).
TABLES = {v: p for v, p in measured_versions().items()}
RADIUS_READS = {(5, 0): 1 / (4 * math.pi), (5, 2): 1.0}


@pytest.mark.parametrize("version", sorted(TABLES))
def test_table_is_burley_with_the_published_albedo_shaping(version):
    """Every measured shape is Burley's profile with d = r·c / s(ρ), s(ρ) = 1.9 − ρ + 3.5 (ρ − 0.8)² (Christensen &
    Burley 2015's searchlight fit), one constant c for all ρ: the table measures one published kernel, not noise."""
    from scipy import optimize

    resp = response(str(TABLES[version]))
    pixel = resp.meta["pixel_mm"] / resp.meta.get("radius_mm", 1.0)  # in Radius
    far = resp.x_over_r < -1.6 * pixel  # a pixel and more from the edge
    cs = []
    for rho, row in zip(resp.rho, resp.shape):
        def sq(log_d, row=row):
            return float(np.sum((burley_edge(math.exp(log_d), resp.x_over_r[far]) - row[far]) ** 2))

        d = math.exp(optimize.minimize_scalar(sq, bounds=(math.log(1e-3), math.log(30.0)), method="bounded").x)
        assert np.max(np.abs(burley_edge(d, resp.x_over_r[far]) - row[far])) < 0.006, rho
        cs.append(d * (1.9 - rho + 3.5 * (rho - 0.8) ** 2))
    assert max(cs) / min(cs) < 1.05  # the published shaping explains a 3.6× range of d across ρ
    if version in RADIUS_READS:
        assert np.mean(cs) == pytest.approx(RADIUS_READS[version], rel=0.05)


@pytest.mark.parametrize("version", sorted(TABLES))
def test_table_obeys_symmetry_and_energy(version):
    """A radially symmetric blur puts half the light at the edge and S(x) + S(−x) = 1; S rises monotonically; the
    lit total is Base Color × (1 − the specular layer's directional albedo) from the GGX closed form."""
    resp = response(str(TABLES[version]))
    x = resp.x_over_r
    for row in resp.shape:
        assert 0.48 < float(np.interp(0.0, x, row)) < 0.52
        assert np.max(np.abs(row + np.interp(-x, x, row) - 1)) < 0.025
        assert np.all(np.diff(row) > -0.01)  # noise only (the darkest row, A = 0.015, is noisiest: 0.7 %)
        assert row[0] < 1e-3 and abs(float(row[-20:].mean()) - 1) < 0.003  # dark, then the lit plateau
    E = rough_dielectric_reflectance(resp.meta["ior"], resp.meta["roughness"])
    high = resp.albedo >= 0.1
    assert np.allclose(resp.total[high] / resp.albedo[high], 1 - E, rtol=0.01)
    assert resp.meta["instrument_edge_10_90_mm"] < 2 * resp.meta["pixel_mm"]  # the shadow itself is sharp


def test_response_per_version_and_inversion():
    assert (5, 0) in measured_versions()
    resp, exact = response_for("5.0")
    assert exact and resp.meta["blender_version"].startswith("5.0")
    newest = max(v for v in measured_versions() if v <= (5, 2))
    later, exact_later = response_for("5.2")
    assert later.meta["blender_version"].startswith(f"{newest[0]}.{newest[1]}") and exact_later == (newest == (5, 2))
    p = load_library(None).get("fitzpatrick_iii").skin
    if (4, 2) not in measured_versions():  # a version nobody measured says so
        res = bake(p, "skin", model="multipole", engine="eevee", blender_version="4.2")
        assert any("not measured in Blender 4.2" in w for w in res.warnings)
    for t in (0.01, 0.2, 0.6, 0.9):
        A, ok = resp.albedo_for_total(t)
        assert ok and float(resp.total_at(A)) == pytest.approx(t, rel=1e-6)
    assert resp.albedo_for_total(1.5) == (1.0, False)


def test_eevee_fit_recovers_an_eevee_lobe():
    """A target that is itself EEVEE's Burley kernel (d = r / (4π s(ρ))) is fitted back to its own Radius (to the
    table's own spread of d·s, ±2 %, and its pixel: within 8 %) and edge."""
    resp = response()
    r = np.concatenate([[0.0], np.geomspace(1e-5, 80.0, 2000)])
    A, radius = np.array([0.5, 0.3, 0.2]), np.array([3.0, 1.5, 0.8])
    rho = A / A.max()
    d = radius / (4 * math.pi * (1.9 - rho + 3.5 * (rho - 0.8) ** 2))
    R = np.zeros((3, r.size))
    R[:, 1:] = (np.exp(-r[1:] / d[:, None]) + np.exp(-r[1:] / (3 * d[:, None]))) / (8 * np.pi * d[:, None] * r[1:])
    totals = resp.total_at(A)
    from multilayer_skin.addon.bake.eevee_fit import fit_eevee

    fit = fit_eevee(resp, r, R * totals[:, None], totals)
    assert np.allclose(fit.albedo, A, rtol=1e-3)
    assert np.allclose(fit.radius_mm, radius, rtol=0.08)
    assert np.all(fit.max_edge_error < 0.01), fit.max_edge_error


@pytest.mark.parametrize("name", SKIN_PRESETS)
def test_skin_presets_fit_eevee_within_3_percent(name):
    p = load_library(None).get(name)
    res = bake(p.skin, "skin", engine="both", model="multipole", roughness=float(p.surface.get("roughness", 0.4)))
    e = res.to_json()["eevee"]
    assert all(f["max_edge_error"] < 0.03 and abs(f["total_error"]) < 1e-3 for f in e["fit_error"]), e["fit_error"]
    # what the fit claims is what the table says the lobe renders, and the totals are the Cycles bake's
    lobe = e["lobes"][0]
    fit = res.eevee_fit
    claim = response().edge(lobe["base_color"], lobe["radius_mm"], fit.x_mm[0])[0]
    assert np.allclose(claim, fit.fitted_edge[0], atol=1e-9)
    assert np.allclose(e["eevee_R_total"], res.cycles_R_total, rtol=0.01)
    assert lobe["radius_mm"][0] > lobe["radius_mm"][1] > lobe["radius_mm"][2] > 0


def test_engines_and_their_json():
    p = load_library(None).get("fitzpatrick_iii").skin
    cyc = bake(p, "skin", model="multipole").to_json()
    assert cyc["engine"] == "cycles" and "eevee" not in cyc and cyc["lobes"]
    only = bake(p, "skin", model="multipole", engine="eevee").to_json()
    assert only["engine"] == "eevee" and only["lobes"] == [] and len(only["eevee"]["lobes"]) == 1
    both = bake(p, "skin", model="multipole", engine="both").to_json()
    assert both["lobes"] == cyc["lobes"] and both["eevee"] == only["eevee"]
    with pytest.raises(InputError) as exc:
        bake(p, "skin", model="multipole", engine="workbench")
    assert exc.value.where == "--engine"


def test_cli_engine_option():
    run = [sys.executable, "-m", "multilayer_skin", "bake", "--preset", "fitzpatrick_ii", "--model", "multipole"]
    res = subprocess.run([*run, "--json"], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    assert out["engine"] == "both" and out["eevee"]["fit_error"][0]["channel"] == "R"
    text = subprocess.run([*run, "--engine", "eevee"], capture_output=True, text=True, timeout=300)
    assert text.returncode == 0 and "EEVEE lobe" in text.stdout and "max edge error" in text.stdout
    bad = subprocess.run([*run, "--engine", "opengl"], capture_output=True, text=True, timeout=300)
    assert bad.returncode == 2 and "--engine" in bad.stderr and "Traceback" not in bad.stderr


def test_lookups_carry_the_eevee_lobe():
    from multilayer_skin.addon.bake.lookup import build_lookup

    p = load_library(None).get("fitzpatrick_iv").skin
    base = bake(p, "skin", model="multipole", engine="both", max_lobes=1)
    lk = build_lookup(p, base, "melanin", points=3, model="multipole")
    assert lk.color_ratio.shape == (3, 2, 3)  # (points, Cycles lobe + EEVEE lobe, RGB)
    assert np.allclose(lk.color_ratio[1], 1.0) and np.allclose(lk.radius_ratio[1], 1.0)  # the preset itself
    assert np.all(lk.color_ratio[0, 1] > lk.color_ratio[2, 1])  # less melanin: a brighter EEVEE lobe


# ----------------------------------------------------------------------------- in Blender
def _bpy():
    return pytest.importorskip("bpy")


def test_one_material_an_output_per_engine():
    bpy = _bpy()
    from multilayer_skin.addon.blender.cycles_harness import new_material
    from multilayer_skin.nodes.skin_group import EEVEE_OUTPUT, apply_to_material, find_group

    p = load_library(None).get("fitzpatrick_iii").skin
    both = bake(p, "skin", model="multipole", engine="both").to_json()
    mat = new_material("skin_both")
    node = apply_to_material(mat, both)
    nt = mat.node_tree
    outs = [n for n in nt.nodes if n.bl_idname == "ShaderNodeOutputMaterial"]
    eevee = [n for n in outs if n.target == "EEVEE"]
    main = [n for n in outs if n.target == "ALL"]
    assert len(eevee) == 1 and eevee[0].name == EEVEE_OUTPUT and len(main) == 1
    assert eevee[0].inputs["Surface"].links[0].from_socket == node.outputs["EEVEE"]
    assert main[0].inputs["Surface"].links[0].from_socket == node.outputs["Shader"]
    ng = find_group(mat)
    lobes = [n for n in ng.nodes if n.bl_idname == "ShaderNodeBsdfPrincipled"]
    assert sorted(n.label.split(" ")[0] for n in lobes) == ["EEVEE", "lobe"]
    groups, nodes = len(bpy.data.node_groups), len(nt.nodes)
    apply_to_material(mat, both)  # re-bake: nothing duplicated
    assert len(bpy.data.node_groups) == groups and len(nt.nodes) == nodes
    cycles_only = bake(p, "skin", model="multipole").to_json()
    apply_to_material(mat, cycles_only)  # the EEVEE output keeps a shader (the Cycles lobes), never black
    gout = next(n for n in ng.nodes if n.bl_idname == "NodeGroupOutput")
    assert gout.inputs["EEVEE"].is_linked and gout.inputs["Shader"].is_linked


@pytest.mark.slow
def test_closed_loop_in_eevee():
    """The artist's material rendered in EEVEE (64 × 64 px, its EEVEE output) across a shadow edge: the lit total
    and the edge are what the bake claims, and within the fit's error of the layered target."""
    _bpy()
    from multilayer_skin.addon.blender.cycles_harness import measure_baked_edge
    from multilayer_skin.addon.physics.edge_response import edge_bins

    p = load_library(None).get("fitzpatrick_iii")
    rough = float(p.surface.get("roughness", 0.4))
    res = bake(p.skin, "skin", model="multipole", engine="both", roughness=rough)
    bj = res.to_json()
    x, E, noise = measure_baked_edge(bj, "EEVEE", 4.0, 64, 64, 32, roughness=rough)
    T = np.array(bj["eevee"]["eevee_R_total"])
    claim, target = res.eevee_edges(x)
    lit = E[:, x > 3.0].mean(axis=1)
    assert np.allclose(lit, T, rtol=0.015)  # a Cycles-only bake's Base Color would render R 5 % brighter
    bins = edge_bins(x, 0.2, 3.0, 6)  # from 1.5 px: the first pixel is averaged by the pixel itself
    binned = [np.array([a[:, b].mean(axis=1) for b in bins]) for a in (E, claim, target)]
    assert np.max(np.abs(binned[0] - binned[1]) / T) < 0.025
    fit_err = max(f["max_edge_error"] for f in bj["eevee"]["fit_error"])
    assert np.max(np.abs(binned[0] - binned[2]) / T) < fit_err + 0.025


def test_panel_says_when_the_engine_is_not_baked_for():
    _bpy()
    from multilayer_skin.addon.blender.panel import engine_note

    assert engine_note("BOTH", "BLENDER_EEVEE") == "" and engine_note("BOTH", "CYCLES") == ""
    assert "Cycles only" in engine_note("CYCLES", "BLENDER_EEVEE_NEXT")
    assert "EEVEE only" in engine_note("EEVEE", "CYCLES") and engine_note("EEVEE", "BLENDER_EEVEE") == ""


@pytest.mark.slow
def test_render_job_renders_the_eevee_bake(tmp_path):
    """`render --models …,eevee`: the product's material in EEVEE (frames ≤ 64² px), with ΔE2000 against the
    reference and against the Cycles bake, in the frame's regions and in both close-ups."""
    _bpy()
    out = tmp_path / "frames"
    res = subprocess.run([sys.executable, "-m", "multilayer_skin", "render", "--preset", "fitzpatrick_iii", "--out",
                          str(out), "--models", "reference,multipole,eevee", "--resolution", "32", "24", "--samples",
                          "2", "--no-edge", "--json"], capture_output=True, text=True, timeout=900)
    assert res.returncode == 0, res.stderr[-3000:]
    metrics = json.loads(res.stdout)
    e = metrics["models"]["eevee"]
    assert (out / "eevee.exr").is_file() and (out / "diff_eevee.png").is_file()
    assert e["delta_e_mean"] >= 0 and set(e["regions"]) == {"lit skin", "terminator", "backlit ear"}
    vs = e["vs_cycles_bake"]
    assert vs["delta_e_mean"] >= 0 and set(vs["regions"]) == set(e["regions"])
    for key in ("closeup", "closeup_terminator"):
        assert metrics[key]["models"]["eevee"]["vs_cycles_bake"]["skin_mean"] >= 0
    assert metrics["bakes"]["eevee"]["engine"] == "both"
    assert "(6) against (3)" in (out / "report.md").read_text()
