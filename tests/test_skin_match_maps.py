"""Skin colour against measurement (#15): chromophores, anchors, colour → parameters, albedo → maps.

Reference values are independent of the code under test: the PhotochemCAD peak extinctions as published
(139 500 cm⁻¹/M at 451 nm for β-carotene, 55 000 at 450.8 nm for bilirubin), the CIE white points of
D65 for both observers, the Fresnel closed form, the ITA° class limits of Del Bino et al. (2006), the
published CIELAB means of the anchors, and the forward model run directly (for the inversions).
"""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from multilayer_skin.addon.errors import InputError
from multilayer_skin.addon.skin import chromophores as chrom
from multilayer_skin.addon.skin.anchors import (
    ITA_CLASSES,
    delta_e_to_anchor,
    get_anchor,
    ita_class,
    ita_degrees,
    load_anchors,
    observed_spectrum,
    skin_lab,
)
from multilayer_skin.addon.skin.colour_pipeline import xyz_weights
from multilayer_skin.addon.skin.match import match_rgb, parse_free
from multilayer_skin.addon.skin.parameters import SkinParameters, dermis_absorption, epidermis_absorption, skin_stack
from multilayer_skin.addon.skin.presets import load_library
from multilayer_skin.addon.skin.spectral_profile import ColourSettings, skin_total_rgb

LN10 = math.log(10.0)


def cli(*args):
    import os

    env = dict(os.environ, MULTILAYER_SKIN_PRESET_DIR="/nonexistent-user-dir")
    return subprocess.run([sys.executable, "-m", "multilayer_skin", *args], capture_output=True, text=True, env=env,
                          timeout=300)


# ----------------------------------------------------------------------------- chromophores
def test_carotene_and_bilirubin_peaks_are_the_published_ones():
    # σa = ln(10) ε c: 1 µmol/L → ε · 1e-6 · ln 10 per cm, /10 per mm
    assert chrom.beta_carotene(450.99, 1.0)[0] == pytest.approx(LN10 * 139500 * 1e-7, rel=1e-6)
    assert chrom.bilirubin(450.75, 1.0)[0] == pytest.approx(LN10 * 55023 * 1e-7, rel=1e-6)
    lam = np.arange(380.0, 781.0, 1.0)
    assert lam[np.argmax(chrom.beta_carotene(lam))] in range(448, 455)  # the 451 nm band, not 425 or 478
    assert chrom.beta_carotene(600.0)[0] < 1e-2 * chrom.beta_carotene(451.0)[0]  # yellow-orange: no red absorption
    assert chrom.bilirubin(750.0)[0] == 0.0 and chrom.beta_carotene(900.0)[0] == 0.0  # beyond the tables


def test_new_chromophores_default_to_the_donner_jensen_model():
    lam = np.array([420.0, 480.0, 550.0, 650.0])
    p = SkinParameters(melanin=0.03, hemoglobin=0.02)
    mel = 0.7 * 6.6e10 * lam**-3.33 + 0.3 * 2.9e14 * lam**-4.75  # physics.md §4.1, written out
    base = 0.0244 + 8.53 * np.exp(-(lam - 154.0) / 66.2)
    assert epidermis_absorption(p, lam) == pytest.approx(0.03 * mel + 0.97 * base, rel=1e-12)
    with_c = p.replace(carotene_epidermis=2.0, carotene_blood=1.0, bilirubin_blood=50.0)
    extra_epi = epidermis_absorption(with_c, lam) - epidermis_absorption(p, lam)
    extra_derm = dermis_absorption(with_c, lam) - dermis_absorption(p, lam)
    assert extra_epi == pytest.approx(chrom.beta_carotene(lam, 2.0), rel=1e-12)
    assert extra_derm == pytest.approx(0.02 * (chrom.beta_carotene(lam, 1.0) + chrom.bilirubin(lam, 50.0)), rel=1e-12)


def test_jacques_dermis_scattering_law():
    p = SkinParameters(dermis_scattering_500=4.6, dermis_scattering_power=1.421, anisotropy=0.0)
    derm = skin_stack(p, [500.0, 1000.0]).layers[1]
    assert derm.sigma_s_reduced == pytest.approx([4.6, 4.6 * 2**-1.421], rel=1e-12)
    old = skin_stack(SkinParameters(anisotropy=0.0), [500.0]).layers
    assert old[1].sigma_s_reduced[0] == pytest.approx(0.5 * old[0].sigma_s_reduced[0], rel=1e-12)


@pytest.mark.parametrize("key,value", [("carotene_epidermis", -1.0), ("bilirubin_blood", 1e4),
                                       ("dermis_scattering_power", float("nan")), ("carotene_blood", True)])
def test_new_parameters_are_validated(key, value):
    with pytest.raises(InputError, match=key):
        SkinParameters(**{key: value})


# ----------------------------------------------------------------------------- colorimetry
@pytest.mark.parametrize("observer,xy", [(2, (0.31270, 0.32900)), (10, (0.31382, 0.33100))])
def test_white_under_d65_has_the_cie_white_point(observer, xy):
    lam = np.arange(380.0, 781.0, 20.0)
    X, Y, Z = xyz_weights(lam, "D65", observer) @ np.ones(lam.size)
    assert Y == pytest.approx(1.0, abs=1e-12)
    assert (X / (X + Y + Z), Y / (X + Y + Z)) == pytest.approx(xy, abs=2e-4)


def test_observed_spectrum_adds_the_normal_incidence_fresnel_term():
    p, lam = SkinParameters(eta=1.5), np.array([550.0, 650.0])
    f0 = (0.5 / 2.5) ** 2
    sce, sci = observed_spectrum(p, lam, False, "multipole"), observed_spectrum(p, lam, True, "multipole")
    assert sci - sce == pytest.approx([f0, f0], abs=1e-12)


def test_ita_classes_follow_del_bino():
    assert ita_degrees(60.0, 10.0) == pytest.approx(45.0)
    for L, b, name in [(70, 10, "very light"), (60, 10, "light"), (58, 12, "intermediate"), (55, 15, "tan"),
                       (45, 15, "brown"), (35, 15, "dark")]:
        assert ita_class(ita_degrees(L, b)) == name
    assert [c[0] for c in ITA_CLASSES] == ["very light", "light", "intermediate", "tan", "brown", "dark"]


def test_anchor_file_spans_every_ita_class_and_cites_its_sources():
    anchors = load_anchors()
    assert {a.ita_class for a in anchors.values()} == {c[0] for c in ITA_CLASSES}
    assert all(len(a.source) > 40 and a.observer in (2, 10) for a in anchors.values())
    # the published means, as tabulated (Alaluf et al. 2002, D65 10°)
    assert get_anchor("alaluf2002_african_forearm").lab == (38.14, 12.66, 15.04)


# ----------------------------------------------------------------------------- presets against measurement
def test_every_skin_preset_is_within_two_de2000_of_its_measured_anchor():
    lib = load_library(user_directory="/nonexistent-user-dir")
    skins = [p for p in lib.presets.values() if p.kind == "skin"]
    assert len(skins) >= 6
    classes = set()
    for p in skins:
        assert p.anchor, f"{p.name} names no measured anchor"
        anchor = get_anchor(p.anchor)
        assert p.anchor in p.source
        assert delta_e_to_anchor(p.skin, anchor, roughness=p.roughness) <= 2.0, p.name  # under its own surface
        L, _, b = skin_lab(p.skin, anchor, roughness=p.roughness)
        classes.add(ita_class(ita_degrees(L, b)))
    assert {"very light", "dark"} <= classes and len(classes) == 6  # very light to dark, every class


def test_preset_anchor_must_exist(tmp_path):
    from multilayer_skin.addon.skin.presets import load_preset_file

    path = tmp_path / "x.toml"
    path.write_text('name = "x"\nkind = "skin"\ndescription = "d"\nanchor = "nowhere"\n[skin]\nmelanin = 0.01\n')
    with pytest.raises(InputError, match="unknown anchor 'nowhere'"):
        load_preset_file(path)


# ----------------------------------------------------------------------------- colour → parameters
def test_match_recovers_known_parameters():
    settings = ColourSettings()
    truth = SkinParameters(melanin=0.031, hemoglobin=0.012)
    rgb = skin_total_rgb(truth, settings)
    result, rgb_out = match_rgb(rgb, SkinParameters(), settings, ("melanin", "hemoglobin"))
    assert result.delta_e < 0.05
    assert result.parameters.melanin == pytest.approx(0.031, rel=0.02)
    assert result.parameters.hemoglobin == pytest.approx(0.012, rel=0.05)
    assert rgb_out == pytest.approx(rgb, abs=2e-3)


def test_match_refuses_a_colour_that_is_not_skin():
    with pytest.raises(InputError, match=r"not a skin colour.*ΔE2000 \d+"):
        match_rgb([0.05, 0.1, 0.8], SkinParameters())


def test_parse_free_names_the_field():
    assert parse_free("melanin, carotene_epidermis") == ("melanin", "carotene_epidermis")
    for bad in ("melanin,dermis_mm", "colour", ","):
        with pytest.raises(InputError, match="--free"):
            parse_free(bad)


def test_cli_match_contract():
    base = load_library(user_directory="/nonexistent-user-dir").get("fitzpatrick_iii").skin
    truth = base.replace(melanin=0.025, hemoglobin=0.015, epidermis_mm=0.15)
    rgb = skin_total_rgb(truth, roughness=0.4)  # under the preset's surface, as the CLI matches it
    res = cli("match", "--rgb", ",".join(f"{x:.6f}" for x in rgb), "--preset", "fitzpatrick_iii", "--json")
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    assert {"parameters", "rgb", "delta_e", "iterations"} <= set(out)
    assert out["delta_e"] < 0.05 and out["rgb"] == pytest.approx(list(rgb), abs=1e-3) and out["iterations"] >= 1
    assert out["free"] == ["melanin", "hemoglobin", "epidermis_mm"]
    assert out["parameters"]["melanin"] == pytest.approx(0.025, rel=0.03)
    assert out["parameters"]["epidermis_mm"] == pytest.approx(0.15, rel=0.05)
    assert out["parameters"]["melanin_blend"] == base.melanin_blend  # not free: the preset's
    for bad in (["--rgb", "0.3,0.2"], ["--rgb", "nan,0.2,0.1"], ["--rgb", "0.3,0.2,0.1", "--free", "eta,x"],
                ["--rgb", "0.9,0.05,0.9"], ["--anchor", "nowhere"]):
        res = cli("match", *bad)
        assert res.returncode == 2 and "Traceback" not in res.stderr and res.stderr.count("\n") == 1, (bad, res.stderr)


# ----------------------------------------------------------------------------- albedo → maps
def _write(path, rgb, fmt):
    import OpenImageIO as oiio

    h, w, _ = rgb.shape
    buf = oiio.ImageBuf(oiio.ImageSpec(w, h, 3, fmt))
    buf.set_pixels(oiio.ROI(0, w, 0, h, 0, 1, 0, 3), rgb.astype(np.float32))
    assert buf.write(str(path))


def _read(path):
    import OpenImageIO as oiio

    inp = oiio.ImageInput.open(str(path))
    px = np.asarray(inp.read_image(format="float"))
    inp.close()
    return px[..., 0]


def test_maps_recover_the_parameters_of_a_synthetic_texture(tmp_path):
    from multilayer_skin.addon.bake.texture_maps import params_at

    base = load_library(user_directory="/nonexistent-user-dir").get("fitzpatrick_iii").skin
    m_true = np.array([[0.2, 0.5, 0.8], [0.35, 0.65, 0.9]])
    h_true = np.array([[0.3, 0.5, 0.7], [0.8, 0.15, 0.45]])
    rgb = np.array([[skin_total_rgb(params_at(base, m, h), roughness=0.4) for m, h in zip(mr, hr)]
                    for mr, hr in zip(m_true, h_true)])  # the forward model under the preset's surface, per texel
    _write(tmp_path / "albedo.exr", rgb, "float")
    res = cli("maps", "--albedo", str(tmp_path / "albedo.exr"), "--out", str(tmp_path / "maps"), "--preset",
              "fitzpatrick_iii", "--json")
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    assert out["input_linear"] and out["out_of_reach"] == 0.0 and out["delta_e_p95"] < 0.3
    m, h = _read(out["melanin_map"]), _read(out["hemoglobin_map"])
    assert m.shape == (2, 3)
    assert m == pytest.approx(m_true, abs=0.012) and h == pytest.approx(h_true, abs=0.03)


def test_maps_of_an_srgb_texture_and_bad_input(tmp_path):
    from multilayer_skin.addon.bake.texture_maps import srgb_to_linear

    rng = np.random.default_rng(3)
    preset = load_library(user_directory="/nonexistent-user-dir").get("fitzpatrick_ii")
    skin = skin_total_rgb(preset.skin, roughness=preset.roughness)
    encoded = 1.055 * skin ** (1 / 2.4) - 0.055  # IEC 61966-2-1 encoding, written out
    srgb = np.clip(encoded + rng.normal(0, 0.004, (8, 8, 3)), 0, 1)
    srgb[0, 0] = (0.1, 0.9, 0.1)  # green: no skin
    assert srgb_to_linear(encoded) == pytest.approx(skin, rel=1e-6)
    _write(tmp_path / "albedo.png", srgb, "uint8")
    res = cli("maps", "--albedo", str(tmp_path / "albedo.png"), "--out", str(tmp_path / "m"), "--preset",
              "fitzpatrick_ii", "--json")
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    assert not out["input_linear"] and out["texels"] == 64
    assert out["out_of_reach"] == pytest.approx(1 / 64)  # the green texel: flagged, not fatal
    assert out["delta_e_median"] < 1.0  # 8-bit steps and the noise; the table's own error is far below
    blocker = tmp_path / "file"
    blocker.write_text("x")
    for bad, needle in ((["--albedo", str(tmp_path / "none.png"), "--out", str(tmp_path)], "no such file"),
                        (["--albedo", str(tmp_path / "albedo.png"), "--out", str(blocker / "sub")], "cannot write"),
                        (["--albedo", str(tmp_path / "albedo.png"), "--out", str(tmp_path), "--colorspace", "p3"],
                         "--colorspace")):
        res = cli("maps", *bad)
        assert res.returncode == 2 and needle in res.stderr and "Traceback" not in res.stderr, res.stderr


# ----------------------------------------------------------------------------- rendered check
@pytest.mark.slow
def test_group_fed_the_maps_renders_the_texture_colour():
    """Two texels of a synthetic albedo (skins at known map values) → maps → the baked group with its lookups,
    fed those map values, rendered in Cycles (total at 20 mm, specular off): the texel's colour comes back
    within the bake's closed-loop 1.5 %, 4 % for the separable, piecewise-linear lookups and 4 × the render
    noise. The chain is model-independent, so the fast multipole model keeps the ten lookup bakes short."""
    pytest.importorskip("bpy")
    from multilayer_skin.addon.bake.bake import bake
    from multilayer_skin.addon.bake.lookup import build_lookup
    from multilayer_skin.addon.bake.texture_maps import invert_texels, params_at, skin_table
    from multilayer_skin.addon.blender.cycles_harness import measure_baked_cdf

    model = "multipole"
    base = load_library(user_directory="/nonexistent-user-dir").get("fitzpatrick_iii").skin
    texels = [(0.3, 0.7), (0.75, 0.35)]
    rgb = np.array([[skin_total_rgb(params_at(base, m, h), model=model) for m, h in texels]])
    result = invert_texels(rgb, skin_table(base, model=model))
    recovered = list(zip(result.melanin_map[0], result.hemoglobin_map[0]))
    assert np.allclose(recovered, texels, atol=0.03) and result.out_of_reach == 0.0
    res = bake(base, "skin", method="RANDOM_WALK_SKIN", max_lobes=1, model=model)
    lookups = {}
    for key in ("melanin", "hemoglobin"):
        lk = build_lookup(base, res, key, model=model)
        lookups[key] = {"x": lk.x.tolist(), "color_ratio": lk.color_ratio.tolist(),
                        "radius_ratio": lk.radius_ratio.tolist()}
    for (m, h), target in zip(recovered, rgb[0]):
        measured, noise = measure_baked_cdf(res.to_json(), [20.0], seeds=(5, 6), samples=256, lookups=lookups,
                                            maps=(float(m), float(h)))
        tol = 0.055 * target + 4 * noise[:, 0]
        print("texel", m, h, "rendered", measured[:, 0], "target", target, "noise", noise[:, 0])
        assert np.all(np.abs(measured[:, 0] - target) <= tol), (m, h, measured[:, 0], target, noise[:, 0])
