"""Runs inside the real Blender application (under Xvfb): show the panel, screenshot, apply a preset, bake.

Started by tests/test_blender_app.py as ``blender --python blender_app_check.py -- OUT_DIR``. Writes
OUT_DIR/result.json and OUT_DIR/panel.png, then quits.
"""

import json
import os
import subprocess
import sys
import traceback

import bpy

OUT = sys.argv[sys.argv.index("--") + 1]
result = {"version": bpy.app.version_string, "steps": []}


def areas():
    for window in bpy.context.window_manager.windows:
        for area in window.screen.areas:
            yield area


def finish(code=0):
    with open(os.path.join(OUT, "result.json"), "w") as f:
        json.dump(result, f, indent=1)
    bpy.ops.wm.quit_blender()


def step3():
    try:
        path = os.path.join(OUT, "panel.png")
        subprocess.run(["import", "-window", "root", path], check=True, timeout=60)
        result["screenshot"] = path
        mat = bpy.data.objects.get("Cube").active_material
        rec = json.loads(mat.multilayer_skin.bake_json)
        result["bake"] = {"method": rec["method"], "blender_version": rec["blender_version"], "lobes": rec["lobes"],
                          "fit_error": rec["fit_error"]}
        result["node_groups"] = [g.name for g in bpy.data.node_groups]
        result["material"] = mat.name
        result["ok"] = True
    except Exception:
        result["error"] = traceback.format_exc()
    finish()
    return None


def step2():
    try:
        obj = bpy.data.objects.get("Cube")
        mat = obj.active_material
        with bpy.context.temp_override(object=obj, material=mat):
            result["steps"].append(["preset_apply", sorted(bpy.ops.multilayer_skin.preset_apply(name="fitzpatrick_v"))])
            result["steps"].append(["bake", sorted(bpy.ops.multilayer_skin.bake(lookups=False))])
        # show the result: the big area becomes the Properties editor on the Material tab (our panel),
        # the small one the Shader Editor with the baked group
        for area in list(areas()):
            if area.type == "VIEW_3D":
                area.type = "PROPERTIES"
            elif area.type == "PROPERTIES":
                area.type = "NODE_EDITOR"
                area.spaces[0].tree_type = "ShaderNodeTree"
    except Exception:
        result["error"] = traceback.format_exc()
        finish()
        return None
    bpy.app.timers.register(step2b, first_interval=1.0)
    return None


def step2b():
    try:
        for area in areas():
            if area.type == "PROPERTIES":
                area.spaces[0].context = "MATERIAL"
                # the material tab lists the built-in panels first; the editor's own search shows ours
                area.spaces[0].search_filter = "Epidermis"
                area.tag_redraw()
    except Exception:
        result["error"] = traceback.format_exc()
        finish()
        return None
    bpy.app.timers.register(step3, first_interval=2.0)
    return None


def step1():
    try:
        result["addon_enabled"] = any("multilayer_skin" in m for m in bpy.context.preferences.addons.keys())
        obj = bpy.data.objects.get("Cube")
        bpy.context.view_layer.objects.active = obj
        obj.select_set(True)
        for area in areas():
            if area.type == "PROPERTIES":
                area.spaces[0].context = "MATERIAL"
                # the material tab lists the built-in panels first; the editor's own search shows ours
                area.spaces[0].search_filter = "Epidermis"
                area.tag_redraw()
        with bpy.context.temp_override(object=obj, material=obj.active_material):
            bpy.ops.multilayer_skin.preset_apply(name="fitzpatrick_iii")
    except Exception:
        result["error"] = traceback.format_exc()
        finish()
        return None
    bpy.app.timers.register(step2, first_interval=1.0)
    return None


bpy.app.timers.register(step1, first_interval=2.0)
