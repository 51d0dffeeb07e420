"""Stack files and the `profile` CLI: contract keys, bad input → clear message, exit 2, no traceback."""

import json
import subprocess
import sys
from pathlib import Path

import pytest
from multilayer_skin.addon.errors import InputError
from multilayer_skin.addon.physics.stackfile import load_stack

ROOT = Path(__file__).resolve().parents[1]
GOOD = """
outside_eta = 1.0
channels = ["R", "G", "B"]
[[layers]]
name = "epidermis"
thickness_mm = 0.25
eta = 1.4
sigma_a = [0.1, 0.45, 0.9]
sigma_s_reduced = [4.5, 6.0, 8.0]
[[layers]]
name = "dermis"
thickness_mm = inf
eta = 1.4
sigma_a = [0.015, 0.05, 0.12]
sigma_s = [12.0, 15.0, 20.0]
g = [0.8, 0.8, 0.8]
"""


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "multilayer_skin", *args], capture_output=True, text=True, timeout=120)


def write(tmp_path, text, name="s.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_good_file_and_sigma_s_with_g(tmp_path):
    stack = load_stack(write(tmp_path, GOOD))
    assert [layer.name for layer in stack.layers] == ["epidermis", "dermis"]
    assert stack.layers[1].sigma_s_reduced.tolist() == pytest.approx([2.4, 3.0, 4.0])
    assert stack.channels == ("R", "G", "B")


BAD = {
    "negative sigma_a": (GOOD.replace("[0.1, 0.45, 0.9]", "[-0.1, 0.45, 0.9]"), ["layer 1", "epidermis", "sigma_a", ">= 0"]),
    "nan": (GOOD.replace("[4.5, 6.0, 8.0]", "[nan, 6.0, 8.0]"), ["layer 1", "sigma_s_reduced", "finite"]),
    "zero thickness": (GOOD.replace("thickness_mm = 0.25", "thickness_mm = 0.0"), ["layer 1", "thickness_mm", "> 0"]),
    "negative eta": (GOOD.replace("eta = 1.4\nsigma_a = [0.015", "eta = -1.4\nsigma_a = [0.015"), ["layer 2", "eta"]),
    "channel mismatch": (GOOD.replace("[0.015, 0.05, 0.12]", "[0.015, 0.05]"), ["layer 2", "sigma_a", "3 channels"]),
    "inf not last": (GOOD.replace("thickness_mm = 0.25", "thickness_mm = inf"), ["layer 1", "inf", "last layer"]),
    "unknown key": (GOOD.replace('name = "dermis"', 'name = "dermis"\ncolour = 3'), ["layer 2", "unknown key", "colour"]),
    "unknown top key": ("foo = 1\n" + GOOD, ["unknown key", "foo"]),
    "malformed": (GOOD + "\n[[layers]\n", ["malformed TOML"]),
    "missing field": (GOOD.replace("eta = 1.4\nsigma_a = [0.1", "sigma_a = [0.1"), ["layer 1", "missing 'eta'"]),
    "g out of range": (GOOD.replace("g = [0.8, 0.8, 0.8]", "g = [1.5, 0.8, 0.8]"), ["layer 2", "'g'"]),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_files_name_file_layer_field(tmp_path, case):
    text, needles = BAD[case]
    path = write(tmp_path, text)
    with pytest.raises(InputError) as exc:
        load_stack(path)
    msg = str(exc.value)
    assert str(path) in msg
    for n in needles:
        assert n in msg, (n, msg)


def test_cli_bad_input_exit_2_without_traceback(tmp_path):
    path = write(tmp_path, BAD["negative sigma_a"][0])
    res = run_cli("profile", "--stack", str(path), "--json")
    assert res.returncode == 2
    assert "Traceback" not in res.stderr and "sigma_a" in res.stderr and str(path) in res.stderr
    assert res.stdout == ""
    res = run_cli("profile", "--stack", str(tmp_path / "missing.toml"))
    assert res.returncode == 2 and "no such file" in res.stderr and "Traceback" not in res.stderr


def test_cli_json_contract(tmp_path):
    res = run_cli("profile", "--stack", str(write(tmp_path, GOOD)), "--r-mm", "0,0.1,1", "--json")
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    for key in ("channels", "r_mm", "R", "T", "R_total", "T_total", "model", "combine", "timing_ms"):
        assert key in out
    assert out["channels"] == ["R", "G", "B"] and out["r_mm"] == [0.0, 0.1, 1.0]
    assert len(out["R"]) == 3 and all(len(row) == 3 for row in out["R"])
    assert out["model"] == "transport" and out["combine"] == "aware"  # the default: the best measured model


def test_stack_file_roughness_round_trips_and_is_checked(tmp_path):
    from multilayer_skin.addon.physics.stackfile import stack_to_dict

    stack = load_stack(write(tmp_path, "roughness = 0.3\n" + GOOD))
    assert stack.roughness == 0.3 and stack_to_dict(stack)["roughness"] == 0.3
    for bad in ("1.5", '"rough"', "-0.2"):
        with pytest.raises(InputError, match="roughness"):
            load_stack(write(tmp_path, f"roughness = {bad}\n" + GOOD, "bad.toml"))


def test_cli_roughness(tmp_path):
    """--roughness: a stack's own smooth face by default, the rough face lets more light out (transport), the
    multipole says it ignores it, and a value outside 0–1 is refused naming the flag."""
    p = str(write(tmp_path, GOOD))
    smooth = json.loads(run_cli("profile", "--stack", p, "--r-mm", "0.5", "--json").stdout)
    rough = json.loads(run_cli("profile", "--stack", p, "--r-mm", "0.5", "--roughness", "0.4", "--json").stdout)
    assert smooth["roughness"] == 0.0 and rough["roughness"] == 0.4
    assert all(1.005 < r / s < 1.08 for r, s in zip(rough["R_total"], smooth["R_total"]))
    mp = json.loads(run_cli("profile", "--stack", p, "--model", "multipole", "--r-mm", "0.5", "--roughness", "0.4",
                            "--json").stdout)
    assert any("roughness 0.4 ignored" in w for w in mp["warnings"])
    for bad in ("1.5", "-0.1", "nan"):
        res = run_cli("profile", "--stack", p, "--roughness", bad)
        assert res.returncode == 2 and "--roughness" in res.stderr and "Traceback" not in res.stderr, bad
    preset = json.loads(run_cli("profile", "--preset", "fitzpatrick_iii", "--model", "multipole", "--r-mm", "0.5",
                                "--json").stdout)
    assert preset["roughness"] == 0.4  # a skin preset's own [surface] roughness


def test_cli_dipole_on_layers_is_error(tmp_path):
    res = run_cli("profile", "--stack", str(write(tmp_path, GOOD)), "--model", "dipole")
    assert res.returncode == 2 and "dipole" in res.stderr and "Traceback" not in res.stderr


def test_cli_bad_radii_and_tolerance(tmp_path):
    p = str(write(tmp_path, GOOD))
    for args in (["--r-mm", "0,abc"], ["--r-mm", "-1"], ["--tolerance", "5"], ["--combine", "sideways"]):
        res = run_cli("profile", "--stack", p, *args)
        assert res.returncode == 2 and "Traceback" not in res.stderr, args


def test_cli_table_output():
    res = run_cli("profile", "--stack", str(ROOT / "tests" / "data" / "two_layer_skin.toml"))
    assert res.returncode == 0 and "R_total" in res.stdout
