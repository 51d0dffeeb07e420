"""Spectral skin model, colour pipeline and preset library against published values."""

import json
import math
import subprocess
import sys

import numpy as np
import pytest
from multilayer_skin.addon.errors import InputError
from multilayer_skin.addon.physics.models import stack_spectra
from multilayer_skin.addon.skin.colour_pipeline import (
    WORKING_SPACES,
    colour_module,
    rgb_to_lab,
    sample_wavelengths,
    spectrum_to_rgb,
)
from multilayer_skin.addon.skin.parameters import SkinParameters, skin_stack
from multilayer_skin.addon.skin import chromophores as chrom
from multilayer_skin.addon.skin.presets import load_library, load_preset_file, save_preset
from multilayer_skin.addon.skin.spectral_profile import ColourSettings, skin_profile, skin_total_rgb


# ----------------------------------------------------------------------------- chromophores
@pytest.mark.parametrize("lam,eps_oxy,eps_deoxy", [(550, 43016, 53412), (650, 368, 3750.12), (450, 62816, 103292)])
def test_hemoglobin_matches_prahl_table(lam, eps_oxy, eps_deoxy):
    """Prahl's ε (cm⁻¹/M) → whole blood σa = ln10·ε·150/64500 cm⁻¹ (physics.md §4.2 spot values)."""
    to_mm = math.log(10) * 150 / 64500 / 10
    assert chrom.oxyhemoglobin_blood(lam)[0] == pytest.approx(eps_oxy * to_mm, rel=1e-9)
    assert chrom.deoxyhemoglobin_blood(lam)[0] == pytest.approx(eps_deoxy * to_mm, rel=1e-9)


# physics.md §4.3 (computed there independently), mm⁻¹
TABLE_43 = {
    400: (142.8, 126.7, 0.232, 142.6, 119.6, 12.54),
    550: (49.5, 27.9, 0.046, 23.0, 28.6, 6.08),
    650: (28.4, 12.6, 0.029, 0.197, 2.01, 4.78),
    700: (22.2, 8.88, 0.027, 0.155, 0.961, 4.40),
}


@pytest.mark.parametrize("lam", sorted(TABLE_43))
def test_chromophore_table(lam):
    fns = (chrom.eumelanin, chrom.pheomelanin, chrom.baseline, chrom.oxyhemoglobin_blood,
           chrom.deoxyhemoglobin_blood, chrom.epidermis_scattering)
    for fn, ref in zip(fns, TABLE_43[lam]):
        assert fn(lam)[0] == pytest.approx(ref, rel=6e-3, abs=5e-4), fn.__name__  # table printed to 3 digits


def test_hemoglobin_outside_table_is_an_error():
    with pytest.raises(ValueError, match="hemoglobin"):
        chrom.oxyhemoglobin_blood([1200.0])


# physics.md §4.3 two-layer totals (direction-aware, classic multipole, n = 1.4, dermis σs′ = ½ epi)
TOTALS_43 = [
    ((0.002, 0.7, 0.005), (0.415, 0.428, 0.561)),
    ((0.02, 0.7, 0.01), (0.213, 0.254, 0.379)),
    ((0.1, 0.7, 0.01), (0.075, 0.097, 0.140)),
    ((0.3, 0.7, 0.02), (0.029, 0.038, 0.053)),
    ((0.5, 0.9, 0.02), (0.017, 0.022, 0.030)),
]


@pytest.mark.parametrize("params,totals", TOTALS_43)
def test_two_layer_skin_totals(params, totals):
    p = SkinParameters(melanin=params[0], melanin_blend=params[1], hemoglobin=params[2])
    got = stack_spectra(skin_stack(p, [450, 550, 650]), np.array([0.0])).R_down[:, 0]
    # 650 nm: the 0.25 mm epidermis is < 1.25 ℓ there, so the thin-layer blend shifts it slightly
    assert got == pytest.approx(totals, rel=0.03, abs=1.5e-3)


def test_skin_parameter_validation():
    for bad in ({"melanin": 0.6}, {"melanin_blend": -0.1}, {"hemoglobin": float("nan")}, {"epidermis_mm": -0.1},
                {"oxygenation": 2}):
        with pytest.raises(InputError) as exc:
            SkinParameters(**bad)
        assert next(iter(bad)) in str(exc.value)


# ----------------------------------------------------------------------------- colour
@pytest.mark.parametrize("space", sorted(WORKING_SPACES))
@pytest.mark.parametrize("step", [1, 5, 20, 40])
def test_flat_spectrum_maps_to_grey(space, step):
    lam = sample_wavelengths(step)
    assert spectrum_to_rgb(np.full(lam.size, 0.5), lam, working_space=space) == pytest.approx([0.5] * 3, abs=1e-12)
    assert spectrum_to_rgb(np.ones(lam.size), lam, working_space=space) == pytest.approx([1.0] * 3, abs=1e-12)


@pytest.mark.parametrize("space", sorted(WORKING_SPACES))
def test_matches_colour_science_direct_pipeline(space):
    """Our weight matrix vs colour-science's own sd_to_XYZ → XYZ_to_RGB on a 1 nm skin-like spectrum."""
    colour = colour_module()
    lam = sample_wavelengths(1)
    refl = 0.1 + 0.5 / (1 + np.exp(-(lam - 580) / 20))  # smooth reddish spectrum
    sd = colour.SpectralDistribution(dict(zip(lam, refl)))
    cmfs = colour.MSDS_CMFS["CIE 1931 2 Degree Standard Observer"]
    ill = colour.SDS_ILLUMINANTS["D65"]
    xyz = colour.sd_to_XYZ(sd, cmfs, ill, method="Integration", shape=colour.SpectralShape(380, 780, 1)) / 100
    name = {"Linear Rec.709": "ITU-R BT.709", "Linear Rec.2020": "ITU-R BT.2020", "ACEScg": "ACEScg"}[space]
    xy = colour.CCS_ILLUMINANTS["CIE 1931 2 Degree Standard Observer"]["D65"]
    ref = colour.XYZ_to_RGB(xyz, name, illuminant=xy, chromatic_adaptation_transform="CAT02")
    got = spectrum_to_rgb(refl, lam, working_space=space)
    assert got == pytest.approx(ref, abs=3e-3)


def test_white_is_lab_white():
    assert rgb_to_lab([1.0, 1.0, 1.0]) == pytest.approx([100, 0, 0], abs=1e-6)


def test_rgb_profile_integrates_to_rgb_total():
    prof, spectral = skin_profile(SkinParameters(melanin=0.05))
    r = prof.r_mm
    for c in range(3):
        integral = np.sum(0.5 * (prof.R[c][1:] * r[1:] + prof.R[c][:-1] * r[:-1]) * np.diff(r)) * 2 * np.pi
        assert integral == pytest.approx(prof.R_total[c], rel=0.02)
    assert np.all(prof.R >= 0)
    assert prof.R_total == pytest.approx(skin_total_rgb(SkinParameters(melanin=0.05), model="multipole"), rel=1e-10)


# ----------------------------------------------------------------------------- presets
def lib():
    return load_library("/nonexistent-user-dir")


def test_skin_tones_darken_monotonically():
    names = [f"fitzpatrick_{x}" for x in ("i", "ii", "iii", "iv", "v", "vi")]
    presets = lib().presets
    lum = []
    for n in names:
        rgb = skin_total_rgb(presets[n].skin)
        lum.append(rgb_to_lab(rgb)[0])
    assert all(a > b for a, b in zip(lum, lum[1:])), lum
    assert all(presets[n].description and presets[n].source for n in names)


# physics.md §1.8 (Jensen 2001 via pbrt-v3): σs′ RGB, σa RGB, η, R_d
JENSEN = {
    "apple": ((2.29, 2.39, 1.97), (0.0030, 0.0034, 0.046), 1.3, (0.846, 0.841, 0.528)),
    "chicken1": ((0.15, 0.21, 0.38), (0.015, 0.077, 0.19), 1.3, (0.314, 0.156, 0.126)),
    "chicken2": ((0.19, 0.25, 0.32), (0.018, 0.088, 0.20), 1.3, (0.321, 0.160, 0.108)),
    "cream": ((7.38, 5.47, 3.15), (0.0002, 0.0028, 0.0163), 1.3, (0.976, 0.900, 0.725)),
    "ketchup": ((0.18, 0.07, 0.03), (0.061, 0.97, 1.45), 1.3, (0.164, 0.006, 0.002)),
    "marble": ((2.19, 2.62, 3.00), (0.0021, 0.0041, 0.0071), 1.5, (0.830, 0.791, 0.753)),
    "potato": ((0.68, 0.70, 0.55), (0.0024, 0.0090, 0.12), 1.3, (0.764, 0.613, 0.213)),
    "skimmilk": ((0.70, 1.22, 1.90), (0.0014, 0.0025, 0.0142), 1.3, (0.815, 0.813, 0.682)),
    "skin1": ((0.74, 0.88, 1.01), (0.032, 0.17, 0.48), 1.3, (0.436, 0.227, 0.131)),
    "skin2": ((1.09, 1.59, 1.79), (0.013, 0.070, 0.145), 1.3, (0.623, 0.433, 0.343)),
    "spectralon": ((11.6, 20.4, 14.9), (0.0, 0.0, 0.0), 1.3, (1.0, 1.0, 1.0)),
    "wholemilk": ((2.55, 3.21, 3.77), (0.0011, 0.0024, 0.014), 1.3, (0.908, 0.881, 0.759)),
}


@pytest.mark.parametrize("name", sorted(JENSEN))
def test_jensen_presets_reproduce_table(name):
    ssr, sa, eta, rd = JENSEN[name]
    stack = lib().get(name).stack
    layer = stack.layers[0]
    assert layer.sigma_s_reduced.tolist() == list(ssr)
    assert layer.sigma_a.tolist() == list(sa)
    assert layer.eta == eta and layer.is_semi_infinite
    got = stack_spectra(stack, np.array([0.0])).R_down[:, 0]
    assert got == pytest.approx(rd, abs=6e-4)


def test_round_trip(tmp_path):
    for preset in lib().presets.values():
        path = save_preset(preset, tmp_path)
        again = load_preset_file(path, "user")
        assert again.to_dict() == preset.to_dict()


GOOD = """name = "mine"
kind = "skin"
description = "test"
[skin]
melanin = 0.1
"""


@pytest.mark.parametrize(
    "text,needle",
    [
        (GOOD.replace('kind = "skin"', 'kind = "skin"\ncolor = 1'), "color"),
        (GOOD.replace("melanin = 0.1", "melanin = 0.9"), "melanin"),
        (GOOD.replace("melanin = 0.1", 'melanin = "lots"'), "melanin"),
        (GOOD.replace("melanin = 0.1", "melanine = 0.1"), "melanine"),
        (GOOD.replace('kind = "skin"', 'kind = "paint"'), "kind"),
        (GOOD.replace('description = "test"', ""), "description"),
        (GOOD.replace('name = "mine"', 'name = "other"'), "name"),
        (GOOD + "[surface]\nroughness = 3\n", "roughness"),
        (GOOD + "[[broken", "malformed TOML"),
        ('name = "mine"\nkind = "stack"\ndescription = "x"\n[stack]\n[[stack.layers]]\neta = 1.4\nsigma_a = [1]\n'
         "sigma_s_reduced = [1]\n", "thickness_mm"),
    ],
)
def test_malformed_presets_name_file_and_key(tmp_path, text, needle):
    path = tmp_path / "mine.toml"
    path.write_text(text)
    with pytest.raises(InputError) as exc:
        load_preset_file(path)
    assert str(path) in str(exc.value) and needle in str(exc.value)


def test_user_preset_shadows_builtin_with_notice(tmp_path):
    (tmp_path / "fitzpatrick_iii.toml").write_text(GOOD.replace("mine", "fitzpatrick_iii"))
    library = load_library(tmp_path)
    assert library.get("fitzpatrick_iii").origin == "user"
    assert library.get("fitzpatrick_iii").skin.melanin == 0.1
    assert any("shadows" in n and "fitzpatrick_iii" in n for n in library.notices)


def test_broken_user_preset_is_skipped_with_a_notice(tmp_path):
    (tmp_path / "mine.toml").write_text(GOOD)
    (tmp_path / "bad.toml").write_text(GOOD.replace("mine", "bad").replace("melanin = 0.1", "melanin = 9"))
    library = load_library(tmp_path)
    assert library.get("mine").origin == "user" and "bad" not in library.presets
    assert "fitzpatrick_iii" in library.presets  # every built-in still there
    assert any("bad.toml" in n and "melanin" in n for n in library.notices)


def test_unknown_preset_lists_available():
    with pytest.raises(InputError, match="unknown preset 'nope'.*fitzpatrick_iii"):
        lib().get("nope")


def test_unwritable_preset_dir(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(InputError, match="cannot write"):
        save_preset(lib().get("marble"), blocker / "sub")


# ----------------------------------------------------------------------------- CLI
def cli(*args, env_dir=None):
    import os

    env = dict(os.environ, MULTILAYER_SKIN_PRESET_DIR=str(env_dir or "/nonexistent-user-dir"))
    return subprocess.run([sys.executable, "-m", "multilayer_skin", *args], capture_output=True, text=True, env=env,
                          timeout=120)


def test_cli_coefficients_contract():
    res = cli("coefficients", "--melanin", "0.05", "--melanin-blend", "0.7", "--hemoglobin", "0.02",
              "--wavelengths-nm", "450,550,650", "--json")
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    assert out["wavelengths_nm"] == [450, 550, 650]
    assert [L["name"] for L in out["layers"]] == ["epidermis", "dermis"]
    for L in out["layers"]:
        assert {"name", "thickness_mm", "eta", "sigma_a", "sigma_s_reduced"} <= set(L)
        assert len(L["sigma_a"]) == 3
    # eumelanin 0.05·0.7·49.5 + pheomelanin 0.05·0.3·27.9 + 0.95 baseline at 550 nm (physics.md §4.3)
    assert out["layers"][0]["sigma_a"][1] == pytest.approx(0.05 * (0.7 * 49.5 + 0.3 * 27.9) + 0.95 * 0.046, rel=5e-3)


def test_cli_presets_and_profile(tmp_path):
    res = cli("presets", "--json")
    rows = json.loads(res.stdout)
    assert len([r for r in rows if r["kind"] == "skin"]) >= 6
    assert all({"name", "kind", "description", "rgb"} <= set(r) for r in rows)
    res = cli("profile", "--preset", "fitzpatrick_ii", "--spectral", "--r-mm", "0,0.5", "--json")
    out = json.loads(res.stdout)
    assert out["channels"] == ["R", "G", "B"] and len(out["spectral"]["wavelengths_nm"]) == 21
    assert out["model"] == "transport" and 0 < out["grid"]["angular_error_estimate"] < 0.02
    assert 0.005 < out["grid"]["near_field_resolved_from_mm"] < 0.05
    res = cli("profile", "--melanin", "0.2", "--hemoglobin", "0.05", "--json", "--working-space", "ACEScg")
    assert res.returncode == 0 and json.loads(res.stdout)["working_space"] == "ACEScg"
    for bad in (["--preset", "nope"], ["--melanin", "0.9"], ["--working-space", "XYZ"]):
        res = cli("profile", *bad)
        assert res.returncode == 2 and "Traceback" not in res.stderr, bad
    (tmp_path / "marble.toml").write_text(GOOD.replace("mine", "marble"))
    res = cli("presets", env_dir=tmp_path)
    assert "shadows" in res.stderr and res.returncode == 0
