"""The add-on in pip bpy, headless: register, presets, bake, re-bake, failure leaves the material untouched,
live updates, export, CLI command, unregister leaves nothing behind; and the extension package itself."""

import json
import subprocess
import sys
import time
import tomllib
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
        with open(Path(__file__).parents[1] / "presets" / "fitzpatrick_ii.toml", "rb") as f:
            want = tomllib.load(f)["skin"]["melanin"]  # the file's value, read without the add-on
        assert mat.multilayer_skin.melanin == pytest.approx(want, rel=1e-5)
        t0 = time.perf_counter()
        assert bpy.ops.multilayer_skin.bake() == {"FINISHED"}
        bake_s = time.perf_counter() - t0
        assert [g.name for g in bpy.data.node_groups] == ["Multilayer Skin (Skin)"]
        rec = json.loads(mat.multilayer_skin.bake_json)
        assert rec["lookups"] and rec["blender_version"] == "5.0"
        assert bpy.ops.multilayer_skin.bake(lookups=False) == {"FINISHED"}
        assert bpy.ops.multilayer_skin.bake() == {"FINISHED"}
        assert [g.name for g in bpy.data.node_groups] == ["Multilayer Skin (Skin)"]  # never a .001
        # the add-on's default: one material right in Cycles and in EEVEE (an output that targets EEVEE)
        rec = json.loads(mat.multilayer_skin.bake_json)
        assert rec["engine"] == "both" and len(rec["eevee"]["lobes"]) == 1
        eevee_outs = [n for n in mat.node_tree.nodes if n.bl_idname == "ShaderNodeOutputMaterial"
                      and n.target == "EEVEE"]
        assert len(eevee_outs) == 1 and eevee_outs[0].inputs["Surface"].is_linked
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
    from multilayer_skin.operators.render import job_command, job_environment

    mat = bpy.data.materials.new("Skin")
    with bpy.context.temp_override(material=mat):
        bpy.ops.multilayer_skin.preset_apply(name="fitzpatrick_iii")
        mat.multilayer_skin.dermis_semi_infinite = False
        mat.multilayer_skin.dermis_mm = 1.5
        mat.multilayer_skin.carotene_epidermis = 2.0
        mat.multilayer_skin.roughness = 0.3
        mat.multilayer_skin.model = "multipole"
    cmd = job_command(mat.multilayer_skin, str(tmp_path / "frames"), resolution=(24, 16), samples=1,
                      working_space="ACEScg")
    assert cmd[:3] == [sys.executable, "-m", "multilayer_skin"] and "--preset" in cmd
    assert cmd[cmd.index("--models") + 1].split(",")[-1] == "eevee"  # baked for both engines: both frames
    mat.multilayer_skin.engine = "CYCLES"
    assert "--models" not in job_command(mat.multilayer_skin, str(tmp_path / "x"))
    mat.multilayer_skin.engine = "BOTH"
    assert cmd[cmd.index("--dermis-mm") + 1] == "1.5" and cmd[cmd.index("--working-space") + 1] == "ACEScg"
    res = subprocess.run(cmd + ["--models", "brdf,multipole", "--no-edge"], capture_output=True, text=True, timeout=600,
                         env=job_environment())
    assert res.returncode == 0, res.stderr[-2000:]
    assert (tmp_path / "frames" / "multipole.png").is_file() and "[1/" in res.stderr
    metrics = json.loads((tmp_path / "frames" / "metrics.json").read_text())
    # every skin parameter of the material reaches the job, and its surface and bake model
    assert metrics["skin"]["dermis_mm"] == 1.5 and metrics["skin"]["carotene_epidermis"] == 2.0
    assert metrics["roughness"] == pytest.approx(0.3) and metrics["bake_model"] == "multipole"


def test_render_comparison_sees_user_presets_and_refuses_stack_presets(addon, tmp_path, monkeypatch):
    """A preset saved in Blender (extension user directory) reaches the job's process; a measured-medium
    preset is refused before any process starts."""
    import multilayer_skin.addon.blender.material_bake as MB
    from multilayer_skin.operators.render import job_environment

    monkeypatch.setattr(MB, "user_preset_dir", lambda: str(tmp_path / "user"))
    assert job_environment()["MULTILAYER_SKIN_PRESET_DIR"] == str(tmp_path / "user")
    mat = bpy.data.materials.new("Milk")
    with bpy.context.temp_override(material=mat):
        bpy.ops.multilayer_skin.preset_apply(name="wholemilk")
        with pytest.raises(RuntimeError, match="measured medium, not skin"):  # an ERROR report, CANCELLED
            bpy.ops.multilayer_skin.render_comparison(directory=str(tmp_path / "out"))
    assert not (tmp_path / "out").exists()


def _baked(name: str, preset: str):
    mat = bpy.data.materials.new(name)
    with bpy.context.temp_override(material=mat):
        assert bpy.ops.multilayer_skin.preset_apply(name=preset) == {"FINISHED"}
        mat.multilayer_skin.live_update = False
        assert bpy.ops.multilayer_skin.bake(lookups=False) == {"FINISHED"}
    return mat


def _lobe_colours(mat):
    from multilayer_skin.nodes.skin_group import find_group

    return sorted(tuple(round(v, 6) for v in n.outputs[0].default_value) for n in find_group(mat).nodes
                  if n.bl_idname == "ShaderNodeRGB")


def test_duplicated_materials_get_their_own_group(addon):
    """Shift+D shares the group; baking the copy gives it its own and leaves the original's skin as it was."""
    from multilayer_skin.nodes.skin_group import find_group

    a = _baked("Skin_A", "fitzpatrick_ii")
    colours_a = _lobe_colours(a)
    b = a.copy()
    b.name = "Skin_B"
    assert find_group(b) == find_group(a)  # shared, as Blender copies it
    with bpy.context.temp_override(material=b):
        bpy.ops.multilayer_skin.preset_apply(name="fitzpatrick_vi")
        b.multilayer_skin.live_update = False
        assert bpy.ops.multilayer_skin.bake(lookups=False) == {"FINISHED"}
    assert find_group(a) != find_group(b)
    assert find_group(a).name == "Multilayer Skin (Skin_A)" and find_group(b).name == "Multilayer Skin (Skin_B)"
    assert _lobe_colours(a) == colours_a and _lobe_colours(b) != colours_a
    assert any("shared with Skin_A" in w for w in json.loads(b.multilayer_skin.bake_json)["warnings"])
    assert len(bpy.data.node_groups) == 2


def test_failed_bake_of_a_shared_group_touches_no_other_material(addon, monkeypatch):
    import multilayer_skin.nodes.skin_group as G

    a = _baked("Skin_A", "fitzpatrick_iii")
    b = a.copy()
    before_a, colours_a = snapshot(a), _lobe_colours(a)

    def broken(*args, **kw):
        raise ValueError("simulated failure while writing nodes")

    monkeypatch.setattr(G, "apply_to_material", broken)
    b.multilayer_skin.hemoglobin = 0.05
    with bpy.context.temp_override(material=b):
        with pytest.raises((RuntimeError, ValueError), match="simulated failure"):
            bpy.ops.multilayer_skin.bake(lookups=False)
    assert snapshot(a)[:3] == before_a[:3] and _lobe_colours(a) == colours_a
    assert G.find_group(b) == G.find_group(a) and len(bpy.data.node_groups) == 1


def test_operators_refuse_materials_whose_edits_would_not_persist(addon, tmp_path):
    from multilayer_skin.addon.blender.props import skin_material_problem

    gp = bpy.data.materials.new("Pencil")
    bpy.data.materials.create_gpencil_data(gp)
    assert "Grease Pencil" in skin_material_problem(gp)
    lib = tmp_path / "lib.blend"
    bpy.data.libraries.write(str(lib), {bpy.data.materials.new("Shared")})
    with bpy.data.libraries.load(str(lib), link=True) as (src, dst):
        dst.materials = ["Shared"]
    linked = next(m for m in bpy.data.materials if m.library is not None)
    assert "linked from" in skin_material_problem(linked)
    for mat in (gp, linked):
        with bpy.context.temp_override(material=mat):
            assert not bpy.ops.multilayer_skin.bake.poll()
    assert skin_material_problem(bpy.data.materials.new("Fine")) is None


def test_first_bake_reports_the_replaced_surface_shader(addon):
    mat = bpy.data.materials.new("Skin")
    nt = mat.node_tree
    out = next(n for n in nt.nodes if n.bl_idname == "ShaderNodeOutputMaterial")
    mine = nt.nodes.new("ShaderNodeEmission")
    mine.name = "My Shader"
    nt.links.new(mine.outputs[0], out.inputs["Surface"])
    with bpy.context.temp_override(material=mat):
        bpy.ops.multilayer_skin.preset_apply(name="fitzpatrick_iii")
        mat.multilayer_skin.live_update = False
        assert bpy.ops.multilayer_skin.bake(lookups=False) == {"FINISHED"}
    warnings = json.loads(mat.multilayer_skin.bake_json)["warnings"]
    assert any("'My Shader'" in w and "kept" in w for w in warnings)
    assert "My Shader" in nt.nodes  # still reachable, only unlinked


def test_live_update_is_a_trailing_debounce(addon, monkeypatch):
    """A drag (several changes) bakes once, DEBOUNCE_S after the last change; a stack-preset material's
    sliders never raise."""
    from multilayer_skin.addon.blender import props
    from multilayer_skin.addon.blender.material_bake import parameter_hash

    timers = []
    monkeypatch.setattr(bpy.app.timers, "register", lambda fn, first_interval=0.0: timers.append(fn))
    mat = _baked("Skin", "fitzpatrick_iii")
    mat.multilayer_skin.live_update = True
    for eta in (1.38, 1.37, 1.36):  # not a map parameter: needs a re-bake
        mat.multilayer_skin.eta = eta
    assert len(timers) == 1 and props.LAST_UPDATE_MS["value"] < 50
    wait = timers[0]()
    assert wait is not None and 0 < wait <= props.DEBOUNCE_S  # still inside the quiet time: waits again
    assert mat.multilayer_skin.bake_hash != parameter_hash(mat.multilayer_skin)
    props._LAST_CHANGE[mat.name] -= 10 * props.DEBOUNCE_S  # the drag ended long ago
    t0 = time.perf_counter()
    assert timers[0]() is None  # hands the bake to the worker thread and returns at once
    assert time.perf_counter() - t0 < 0.5 and len(timers) == 2  # a poll timer writes it when it is done
    assert mat.multilayer_skin.bake_hash != parameter_hash(mat.multilayer_skin)  # not written yet
    _drain(timers[1])
    assert mat.multilayer_skin.bake_hash == parameter_hash(mat.multilayer_skin)
    assert json.loads(mat.multilayer_skin.bake_json)["params"]["eta"] == pytest.approx(1.36)
    stack = _baked("Milk", "wholemilk")
    stack.multilayer_skin.live_update = True
    stack.multilayer_skin.roughness = 0.3  # used to raise AttributeError (params is None for stack presets)


def _drain(timer, limit_s: float = 300.0) -> None:
    """Call a bpy.app.timers function the way Blender would until it unregisters itself."""
    deadline = time.monotonic() + limit_s
    while (wait := timer()) is not None:
        assert time.monotonic() < deadline, "the background bake never finished"
        time.sleep(wait)


def test_live_update_keeps_the_map_lookups_and_tracks_every_parameter(addon, monkeypatch):
    """A material baked with lookups (a texture may drive Melanin Map / Hemoglobin Map) keeps them when live
    update re-bakes it; the new chromophores mark the bake stale like every other parameter."""
    from multilayer_skin.addon.blender import props
    from multilayer_skin.addon.blender.material_bake import parameter_hash

    timers = []
    monkeypatch.setattr(bpy.app.timers, "register", lambda fn, first_interval=0.0: timers.append(fn))
    mat = bpy.data.materials.new("Mapped")
    with bpy.context.temp_override(material=mat):
        bpy.ops.multilayer_skin.preset_apply(name="fitzpatrick_iii")
        s = mat.multilayer_skin
        s.live_update = False
        s.model = "multipole"  # the lookups' ten bakes in seconds; the path under test is the same
        assert bpy.ops.multilayer_skin.bake() == {"FINISHED"}
    assert json.loads(s.bake_json)["lookups"]
    s.live_update = True
    before = parameter_hash(s)
    s.carotene_epidermis = 2.0
    assert parameter_hash(s) != before and len(timers) == 1
    props._LAST_CHANGE[mat.name] -= 10 * props.DEBOUNCE_S
    assert timers[0]() is None
    _drain(timers[1])
    rec = json.loads(s.bake_json)
    assert rec["lookups"] and rec["params"]["carotene_epidermis"] == 2.0 and s.bake_hash == parameter_hash(s)
    s.roughness = 0.2  # the surface lets out what the bake counts: re-baked, not only the node's input set
    assert len(timers) == 3
    props._LAST_CHANGE[mat.name] -= 10 * props.DEBOUNCE_S
    assert timers[2]() is None
    _drain(timers[3])
    assert json.loads(s.bake_json)["surface"]["roughness"] == pytest.approx(0.2)


def test_preset_add_never_overwrites_silently_and_remove_needs_a_user_preset(addon, tmp_path, monkeypatch):
    import multilayer_skin.addon.blender.material_bake as MB

    monkeypatch.setattr(MB, "user_preset_dir", lambda: str(tmp_path / "user"))
    mat = bpy.data.materials.new("Skin")
    with bpy.context.temp_override(material=mat):
        assert not bpy.ops.multilayer_skin.preset_remove.poll()  # nothing of the user's to remove
        assert bpy.ops.multilayer_skin.preset_add(name="mine") == {"FINISHED"}
        first = (tmp_path / "user" / "mine.toml").read_text()
        mat.multilayer_skin.melanin = 0.2
        with pytest.raises(RuntimeError, match="tick Overwrite"):
            bpy.ops.multilayer_skin.preset_add(name="mine")
        assert (tmp_path / "user" / "mine.toml").read_text() == first
        with pytest.raises(RuntimeError, match="built-in preset"):
            bpy.ops.multilayer_skin.preset_add(name="fitzpatrick_iii")
        assert bpy.ops.multilayer_skin.preset_add(name="mine", overwrite=True) == {"FINISHED"}
        assert (tmp_path / "user" / "mine.toml").read_text() != first
        assert bpy.ops.multilayer_skin.preset_remove.poll()
        assert bpy.ops.multilayer_skin.preset_remove(name="mine") == {"FINISHED"}
        assert not (tmp_path / "user" / "mine.toml").exists()


def test_match_colour_and_albedo_maps_operators(addon, tmp_path):
    """Match Colour fits the material's skin to a colour made by the forward model; Skin Maps from Albedo writes
    the EXRs and feeds them (Non-Color) to the baked group's map inputs; failures change nothing."""
    import numpy as np
    import OpenImageIO as oiio
    from multilayer_skin.addon.skin.spectral_profile import skin_total_rgb

    mat = bpy.data.materials.new("Skin")
    with bpy.context.temp_override(material=mat):
        bpy.ops.multilayer_skin.preset_apply(name="fitzpatrick_iii")
        s = mat.multilayer_skin
        s.live_update = False
        s.model = "multipole-ad"  # exact totals in milliseconds: the operator path is under test here
        truth = s.to_params().replace(melanin=0.03, hemoglobin=0.02)
        s.match_colour = tuple(skin_total_rgb(truth, model="multipole-ad"))
        assert bpy.ops.multilayer_skin.match_colour() == {"FINISHED"}
        assert s.melanin == pytest.approx(0.03, rel=0.03) and s.hemoglobin == pytest.approx(0.02, rel=0.05)
        assert 0 <= s.match_delta_e < 0.1
        before = (s.melanin, s.hemoglobin)
        s.match_colour = (0.05, 0.1, 0.8)
        with pytest.raises(RuntimeError, match="not a skin colour"):
            bpy.ops.multilayer_skin.match_colour()
        assert (s.melanin, s.hemoglobin) == before
        assert bpy.ops.multilayer_skin.bake(lookups=False) == {"FINISHED"}
        rgb = np.array([[skin_total_rgb(s.to_params(), model="multipole-ad")] * 2] * 2, dtype=np.float32)
        buf = oiio.ImageBuf(oiio.ImageSpec(2, 2, 3, "float"))
        buf.set_pixels(oiio.ROI(0, 2, 0, 2, 0, 1, 0, 3), rgb)
        assert buf.write(str(tmp_path / "albedo.exr"))
        with pytest.raises(RuntimeError, match="no such file"):
            bpy.ops.multilayer_skin.albedo_maps(filepath=str(tmp_path / "none.exr"), directory_out=str(tmp_path))
        assert bpy.ops.multilayer_skin.albedo_maps(filepath=str(tmp_path / "albedo.exr"),
                                                   directory_out=str(tmp_path / "maps")) == {"FINISHED"}
    node = next(n for n in mat.node_tree.nodes if n.bl_idname == "ShaderNodeGroup")
    for socket in ("Melanin Map", "Hemoglobin Map"):
        link = node.inputs[socket].links[0]
        assert link.from_node.image.colorspace_settings.name == "Non-Color"
        assert Path(link.from_node.image.filepath).parent == tmp_path / "maps"


def test_map_inputs_are_factor_sockets_documented_non_color(addon):
    mat = _baked("Skin", "fitzpatrick_iii")
    from multilayer_skin.nodes.skin_group import find_group

    items = {i.name: i for i in find_group(mat).interface.items_tree if i.item_type == "SOCKET"}
    for name in ("Melanin Map", "Hemoglobin Map"):
        assert items[name].subtype == "FACTOR" and (items[name].min_value, items[name].max_value) == (0.0, 1.0)
        assert "Non-Color" in items[name].description and "4×" in items[name].description


def test_panels_are_subpanels_for_the_engines_that_use_them(addon):
    """One subpanel per section under each parent (Properties and Shader Editor), the parents shown for Cycles and
    EEVEE only, "Baked Result" only once there is a bake; the worker's progress is what the parent shows."""
    from types import SimpleNamespace

    from multilayer_skin.addon.blender import background, panel

    subs = [c for c in panel.CLASSES if getattr(c, "bl_parent_id", "")]
    assert {c.bl_parent_id for c in subs} == {"MLS_PT_material", "MLS_PT_shader_editor"}
    assert [c.bl_label for c in subs if c.bl_parent_id == "MLS_PT_material"] == [t for t, _ in panel.SECTIONS]
    assert all(hasattr(bpy.types, c.__name__) for c in subs)  # registered
    mat = bpy.data.materials.new("Skin")
    ctx = SimpleNamespace(scene=bpy.context.scene, material=mat)
    result = next(c for c in subs if c.bl_label == "Baked Result" and c.bl_parent_id == "MLS_PT_material")
    for engine, shown in (("CYCLES", True), ("BLENDER_WORKBENCH", False)):
        bpy.context.scene.render.engine = engine
        assert panel.MLS_PT_material.poll(ctx) is shown
    bpy.context.scene.render.engine = "CYCLES"
    assert not result.poll(ctx)
    with bpy.context.temp_override(material=mat):
        bpy.ops.multilayer_skin.preset_apply(name="fitzpatrick_iii")
        bpy.ops.multilayer_skin.bake(lookups=False)
    assert result.poll(ctx)
    progress = [0.4]
    background.mark_busy(mat.name, "live re-bake", progress)
    assert background.BUSY[mat.name]["progress"][0] == 0.4 and not background.BUSY[mat.name]["cancellable"]
    assert background.progress_moved(mat.name) and not background.progress_moved(mat.name)  # redraw once
    progress[0] = 0.7
    assert background.progress_moved(mat.name)
    background.mark_done(mat.name)
    assert not background.progress_moved(mat.name)
    assert mat.name not in background.BUSY
