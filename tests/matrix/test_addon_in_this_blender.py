"""The add-on in whichever Blender this Python has as ``bpy``: the version-matrix check (issue #16).

Runs in the main suite (pip bpy 5.0) and, through ``tests/test_version_matrix.py``, in pip bpy 4.2 LTS and 4.5
LTS (Python 3.11) and bpy 5.2 LTS (Python 3.13 in the Debian root). Needs only pytest, bpy and the add-on's own
dependencies: register, apply a preset, bake for the running version, re-bake without a second group, render
the node group in Cycles with the radial-CDF recipe (its total and its CDF at 1 mm against what the bake states,
the closed loop), unregister leaving nothing behind.
"""

import json

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")


@pytest.fixture()
def addon():
    import multilayer_skin

    bpy.ops.wm.read_factory_settings(use_empty=True)
    multilayer_skin.register()
    yield multilayer_skin
    multilayer_skin.unregister()


def running() -> str:
    return f"{bpy.app.version[0]}.{bpy.app.version[1]}"


def test_register_bake_rebake_unregister(addon):
    mat = bpy.data.materials.new("Skin")
    with bpy.context.temp_override(material=mat):
        assert bpy.ops.multilayer_skin.preset_apply(name="fitzpatrick_iii") == {"FINISHED"}
        mat.multilayer_skin.model = "multipole"  # the closed loop checks the Cycles side, not the physics
        assert bpy.ops.multilayer_skin.bake(lookups=False) == {"FINISHED"}
        assert bpy.ops.multilayer_skin.bake(lookups=False) == {"FINISHED"}
    assert [g.name for g in bpy.data.node_groups] == ["Multilayer Skin (Skin)"]  # never a .001
    rec = json.loads(mat.multilayer_skin.bake_json)
    assert rec["blender_version"] == running()
    inner = [n for n in bpy.data.node_groups[0].nodes if n.bl_idname == "ShaderNodeBsdfPrincipled"
             and n.label.startswith("lobe")]  # the Cycles lobes (EEVEE's ignores the method)
    assert inner and all(n.subsurface_method == rec["method"] for n in inner)
    # one material for both engines in this Blender too: an output that targets EEVEE, fed by the group
    assert rec["engine"] == "both"
    outs = [n for n in mat.node_tree.nodes if n.bl_idname == "ShaderNodeOutputMaterial" and n.target == "EEVEE"]
    assert len(outs) == 1 and outs[0].inputs["Surface"].links[0].from_socket.name == "EEVEE"


@pytest.mark.parametrize("method", ["RANDOM_WALK", "RANDOM_WALK_SKIN"])
def test_closed_loop_in_this_blender(method):
    """What this Blender's Cycles renders of a bake for it (the node group as built, specular layer on and its
    highlight subtracted; radial-CDF recipe) is what the bake states: the total within 2 % and C(1 mm) within 3 % of the total, plus 4 × the render noise. In 5.2 the
    Random Walk is the new one (radius = mean free path, van de Hulst albedo)."""
    from multilayer_skin.addon.bake.bake import bake
    from multilayer_skin.addon.bake.fit import mixture_cdf
    from multilayer_skin.addon.blender.cycles_harness import measure_baked_cdf
    from multilayer_skin.addon.skin.presets import load_library

    res = bake(load_library("/nonexistent").get("fitzpatrick_iii").skin, "skin", model="multipole", max_lobes=1,
               blender_version=running(), method=method)
    measured, noise = measure_baked_cdf(res.to_json(), [1.0, None], seeds=(1, 2), samples=512)
    claim_total = np.array(res.cycles_R_total)
    assert np.all(np.abs(measured[:, 1] - claim_total) <= 0.02 * claim_total + 4 * noise[:, 1]), (
        measured[:, 1], claim_total, noise[:, 1])
    from multilayer_skin.addon.bake.cycles_model import calibration_for, semantics

    table, _ = calibration_for(semantics(running()))
    to_render = claim_total / res.fit.cycles_total  # table units → the group's surface (1 at the table's roughness)
    claim_1mm = mixture_cdf(table[method], res.fit.lobes, np.full((3, 1), 1.0))[:, 0] * to_render
    assert np.all(np.abs(measured[:, 0] - claim_1mm) <= 0.03 * claim_total + 4 * noise[:, 0]), (
        measured[:, 0], claim_1mm, noise[:, 0])


def test_unregister_leaves_nothing():
    import multilayer_skin

    for _ in range(2):
        multilayer_skin.register()
        multilayer_skin.unregister()
        assert not hasattr(bpy.types.Material, "multilayer_skin")
        for name in ("MLS_PT_material", "MLS_PT_shader_editor", "MLS_MT_presets", "MLS_SkinSettings"):
            assert not hasattr(bpy.types, name)
