"""Runs inside the real Blender application (under Xvfb): show the panel, screenshot, apply a preset, bake, then
drag Melanin through the UI path (timer-driven changes, as a slider drag makes them) and screenshot the panel
while the live re-bake shows its progress; records the longest main-thread stall meanwhile.

Started by tests/test_blender_app.py as ``blender --python blender_app_check.py -- OUT_DIR``. Writes
OUT_DIR/result.json and OUT_DIR/panel.png, then quits.
"""

import json
import os
import subprocess
import sys
import time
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
                area.spaces[0].search_filter = "Eumelanin"
                area.tag_redraw()
    except Exception:
        result["error"] = traceback.format_exc()
        finish()
        return None
    bpy.app.timers.register(idle, first_interval=1.5)
    return None


def idle():
    """3 s of heartbeat with nothing to do: Blender's own main-thread stalls (the baseline of the drag's)."""
    if "idle_t0" not in LIVE:
        LIVE["idle_t0"] = time.perf_counter()
        bpy.app.timers.register(heartbeat, first_interval=0.02)
        return 3.0
    ticks = LIVE["ticks"]
    LIVE["idle_max_gap_ms"] = 1e3 * max(b - a for a, b in zip(ticks, ticks[1:]))
    LIVE["ticks"] = []
    bpy.app.timers.register(drag, first_interval=0.05)
    return None


#: A slider drag as the UI makes it: Melanin set from timers, 50 ms apart (each set runs the update callback).
DRAG = [0.030, 0.032, 0.034, 0.036, 0.038, 0.040]
LIVE = {"i": 0, "ticks": [], "seen_busy": False, "t0": 0.0}


def _trace(module: str, name: str) -> None:
    """Record when the add-on's ``module.name`` runs (start, seconds) relative to the drag's start."""
    from importlib import import_module

    mod = import_module(next(m for m in sys.modules if m.endswith(f"multilayer_skin.addon.blender.{module}")))
    fn = getattr(mod, name)

    def traced(*a, **k):
        t = time.perf_counter()
        try:
            return fn(*a, **k)
        finally:
            LIVE.setdefault("trace", []).append([name, round(t - LIVE["t0"], 3), round(time.perf_counter() - t, 3)])

    setattr(mod, name, traced)


def heartbeat():
    """Every 20 ms while the drag and the live re-bake run: the gaps between ticks are main-thread stalls."""
    LIVE["ticks"].append(time.perf_counter())
    return None if LIVE.get("stop") else 0.02


def drag():
    try:
        mat = bpy.data.objects.get("Cube").active_material
        if LIVE["i"] == 0:
            # Cycles, the engine the bake targets: with EEVEE as the scene engine every material property change
            # makes Blender recompile the material's shader on the main thread (4 s here, software OpenGL),
            # whatever the add-on does; that is Blender's stall, measured once in the README
            t_switch = time.perf_counter()
            bpy.context.scene.render.engine = "CYCLES"
            LIVE["engine_switch_ms"] = 1e3 * (time.perf_counter() - t_switch)
            # Blender's own stalls before the drag (a 1.2 s one ended here in two runs once the material had an EEVEE
            # output; 0.02-0.17 s otherwise) are reported apart from the drag's: the ticks restart at t0
            ticks = LIVE["ticks"]
            LIVE["pre_drag_max_gap_ms"] = 1e3 * max((b - a for a, b in zip(ticks, ticks[1:])), default=0.0)
            LIVE["ticks"] = []
            LIVE["t0"] = time.perf_counter()
            _trace("material_bake", "bake_inputs")
            _trace("material_bake", "compute_bake")
            _trace("material_bake", "write_bake")
        mat.multilayer_skin.melanin = DRAG[LIVE["i"]]
        LIVE["i"] += 1
        if LIVE["i"] < len(DRAG):
            return 0.05
        bpy.app.timers.register(watch, first_interval=0.05)
    except Exception:
        result["error"] = traceback.format_exc()
        finish()
    return None


def watch():
    """Screenshot the panel while the live re-bake shows its progress; then wait for it to land."""
    try:
        from importlib import import_module

        pkg = next(m for m in sys.modules if m.endswith("multilayer_skin.addon.blender.background"))
        busy = import_module(pkg).BUSY
        mat = bpy.data.objects.get("Cube").active_material
        if mat.name in busy and not LIVE["seen_busy"]:
            LIVE["seen_busy"] = True
            LIVE["busy_what"] = busy[mat.name]["what"]
            LIVE["busy_at"] = round(time.perf_counter() - LIVE["t0"], 2)
            bpy.app.timers.register(shoot_progress, first_interval=0.3)  # after a redraw
        done = LIVE["seen_busy"] and mat.name not in busy and "progress_png" in result
        if done or time.perf_counter() - LIVE["t0"] > 120:
            LIVE["stop"] = True
            gaps = [b - a for a, b in zip(LIVE["ticks"], LIVE["ticks"][1:])]
            rec = json.loads(mat.multilayer_skin.bake_json)
            top = sorted(((b - a, a - LIVE["t0"]) for a, b in zip(LIVE["ticks"], LIVE["ticks"][1:])), reverse=True)[:3]
            result["live"] = {"seen_busy": LIVE["seen_busy"], "what": LIVE.get("busy_what"),
                              "longest_gaps": [[round(1e3 * g, 1), round(t, 2)] for g, t in top],
                              "busy_at_s": LIVE.get("busy_at"), "trace": LIVE.get("trace"),
                              "idle_max_gap_ms": LIVE.get("idle_max_gap_ms"),
                              "pre_drag_max_gap_ms": LIVE.get("pre_drag_max_gap_ms"),
                              "engine_switch_ms": LIVE.get("engine_switch_ms"),
                              "baked_melanin": rec.get("params", {}).get("melanin"),
                              "max_gap_ms": 1e3 * max(gaps) if gaps else None, "ticks": len(LIVE["ticks"]),
                              "seconds": time.perf_counter() - LIVE["t0"]}
            bpy.app.timers.register(step3, first_interval=0.5)
            return None
    except Exception:
        result["error"] = traceback.format_exc()
        finish()
        return None
    return 0.05


def shoot_progress():
    path = os.path.join(OUT, "panel_progress.png")
    subprocess.run(["import", "-window", "root", path], check=True, timeout=60)
    result["progress_png"] = path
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
                area.spaces[0].search_filter = "Eumelanin"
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
