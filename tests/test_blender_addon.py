"""The add-on in pip bpy, headless: register, presets, bake, re-bake, failure leaves the material untouched,
live updates, export, CLI command, unregister leaves nothing behind; and the extension package itself."""

import json
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import pytest

bpy = pytest.importorskip("bpy")
ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture()
def addon():
    import multilayer_skin

    bpy.ops.wm.read_factory_settings(use_empty=True)
    multilayer_skin.register()
    yield multilayer_skin
    multilayer_skin.unregister()


def snapshot(mat):
    nt = mat.node_tree
    groups = {g.name: sorted((n.bl_idname, n.name) for n in g.nodes) for g in bpy.data.node_groups}
    return (sorted((n.bl_idname, n.name) for n in nt.nodes),
            sorted((l.from_node.name, l.from_socket.identifier, l.to_node.name, l.to_socket.identifier)
                   for l in nt.links),
            groups, {k: getattr(mat.multilayer_skin, k) for k in ("preset", "melanin", "hemoglobin", "bake_hash")})


def test_register_bake_rebake_unregister(addon, tmp_path):
    mat = bpy.data.materials.new("Skin")
    with bpy.context.temp_override(material=mat):
        assert bpy.ops.multilayer_skin.preset_apply(name="fitzpatrick_ii") == {"FINISHED"}
        assert mat.multilayer_skin.preset == "fitzpatrick_ii"
        assert mat.multilayer_skin.melanin == pytest.approx(0.006, rel=1e-5)
        t0 = time.perf_counter()
        assert bpy.ops.multilayer_skin.bake() == {"FINISHED"}
        bake_s = time.perf_counter() - t0
        assert [g.name for g in bpy.data.node_groups] == ["Multilayer Skin"]
        rec = json.loads(mat.multilayer_skin.bake_json)
        assert rec["lookups"] and rec["blender_version"] == "5.0"
        assert bpy.ops.multilayer_skin.bake(lookups=False) == {"FINISHED"}
        assert bpy.ops.multilayer_skin.bake() == {"FINISHED"}
        assert [g.name for g in bpy.data.node_groups] == ["Multilayer Skin"]  # never a .001
        # live update through the map inputs: fast, and the group node follows
        from multilayer_skin.addon.blender.props import LAST_UPDATE_MS
        from multilayer_skin.nodes.skin_group import find_group

        mat.multilayer_skin.melanin = 0.012
        assert LAST_UPDATE_MS["value"] < 50
        node = next(n for n in mat.node_tree.nodes if n.bl_idname == "ShaderNodeGroup")
        assert node.node_tree == find_group(mat) and node.inputs["Melanin Map"].default_value > 0.5
        # a failing operator leaves everything as it was
        before = snapshot(mat)
        with pytest.raises(RuntimeError, match="unknown preset"):  # ERROR reports raise in background mode
            bpy.ops.multilayer_skin.preset_apply(name="no_such_preset")
        assert snapshot(mat) == before
        # export (JSON + Gaussians), unwritable path reported
        out = tmp_path / "profile.json"
        assert bpy.ops.multilayer_skin.export_profile(filepath=str(out)) == {"FINISHED"}
        data = json.loads(out.read_text())
        assert set(data["sum_of_gaussians"]) == {"R", "G", "B"}
        with pytest.raises(RuntimeError, match="cannot write"):
            bpy.ops.multilayer_skin.export_profile(filepath=str(tmp_path / "no" / "dir" / "p.json"))
    print(f"bake with lookups: {bake_s:.1f} s")


def test_failed_bake_restores_group(addon, monkeypatch):
    mat = bpy.data.materials.new("Skin")
    with bpy.context.temp_override(material=mat):
        bpy.ops.multilayer_skin.preset_apply(name="fitzpatrick_iv")
        bpy.ops.multilayer_skin.bake(lookups=False)
        before = snapshot(mat)
        import multilayer_skin.nodes.skin_group as G

        def broken(*a, **k):
            raise ValueError("simulated failure while writing nodes")

        monkeypatch.setattr(G, "apply_to_material", broken)
        mat.multilayer_skin.live_update = False
        mat.multilayer_skin.hemoglobin = 0.05
        with pytest.raises((RuntimeError, ValueError), match="simulated failure"):
            bpy.ops.multilayer_skin.bake(lookups=False)
        after = snapshot(mat)
        assert after[:3] == before[:3]  # nodes, links and groups unchanged


def test_unregister_leaves_nothing():
    import multilayer_skin

    multilayer_skin.register()
    multilayer_skin.unregister()
    assert not hasattr(bpy.types.Material, "multilayer_skin")
    for name in ("MLS_PT_material", "MLS_PT_shader_editor", "MLS_MT_presets", "MLS_SkinSettings"):
        assert not hasattr(bpy.types, name)
    multilayer_skin.register()  # and again
    multilayer_skin.unregister()


def test_cli_command_handler(addon, capsys):
    import multilayer_skin as R

    assert R._CLI["handle"] is not None
    assert R._cli_handler(["presets", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert any(r["name"] == "fitzpatrick_iii" for r in rows)
    assert R._cli_handler(["bake", "--preset", "nope"]) == 2


def test_import_time():
    res = subprocess.run([sys.executable, "-X", "importtime", "-c", "import multilayer_skin"], capture_output=True,
                         text=True, timeout=60)
    total_us = sum(int(line.split("|")[1]) for line in res.stderr.splitlines()
                   if line.startswith("import time:") and "multilayer_skin" in line and line.split("|")[1].strip().isdigit())
    assert total_us < 200_000  # the root package imports nothing heavy


def test_manifest_validates_with_blenders_validator():
    base = Path(bpy.__file__).resolve().parents[2]
    tool = base / "addons_core" / "bl_pkg" / "cli" / "blender_ext.py"
    tags = base / "modules" / "_bpy_internal" / "extensions" / "tags.py"
    res = subprocess.run([sys.executable, str(tool), "validate", f"--valid-tags={tags}", str(ROOT)],
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 0 and "Success" in res.stdout, res.stdout + res.stderr


@pytest.mark.slow
def test_build_extension_zip(tmp_path):
    res = subprocess.run([sys.executable, str(ROOT / "scripts" / "build_extension.py"), "--platforms", "linux-x64",
                          "--out", str(tmp_path)], capture_output=True, text=True, timeout=900)
    assert res.returncode == 0, res.stderr[-2000:]
    (zpath,) = tmp_path.glob("multilayer_skin-*-linux_x64.zip")
    names = zipfile.ZipFile(zpath).namelist()
    assert "blender_manifest.toml" in names and "__init__.py" in names and "presets/fitzpatrick_iii.toml" in names
    assert not any(n.startswith(("tests/", ".venv/", "scripts/")) for n in names)
    assert any(n.startswith("wheels/scipy") and "cp313" in n for n in names)
    assert any(n.startswith("wheels/colour_science") for n in names)


@pytest.mark.slow
def test_render_comparison_job_command(addon, tmp_path):
    """The Render Comparison button runs the job in a separate process; its command line works."""
    from multilayer_skin.operators.render import job_command

    mat = bpy.data.materials.new("Skin")
    with bpy.context.temp_override(material=mat):
        bpy.ops.multilayer_skin.preset_apply(name="fitzpatrick_iii")
    cmd = job_command(mat.multilayer_skin, str(tmp_path / "frames"), resolution=(24, 16), samples=1)
    assert cmd[:3] == [sys.executable, "-m", "multilayer_skin"] and "--preset" in cmd
    res = subprocess.run(cmd + ["--models", "brdf,multipole"], capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-2000:]
    assert (tmp_path / "frames" / "multipole.png").is_file() and "[1/" in res.stderr
