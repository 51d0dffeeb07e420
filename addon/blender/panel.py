"""Panels: Properties ▸ Material ▸ Multilayer Skin, and the same in the Shader Editor sidebar (Blender only).

Each has one subpanel per section (Epidermis, Dermis, Chromophores, Colour, Surface, Bake, Baked Result), property
split layout, and shows for Cycles and EEVEE only (EEVEE with a note: the bake targets Cycles). The parent shows
the worker thread's progress while this material bakes. Draw code only reads properties, the stored bake record
and the worker's progress (no physics on the redraw path).
"""

from __future__ import annotations

import json

import bpy

from .props import active_material


def _prop_unless(col, settings, name: str, disabled: bool) -> None:
    """A property on its own row, greyed out while ``disabled``."""
    sub = col.row()
    sub.enabled = not disabled
    sub.prop(settings, name)


def _draw_colour(box, s) -> None:
    """Match Colour (an eyedropper-friendly colour field) and the albedo → maps operator."""
    row = box.row(align=True)
    row.prop(s, "match_colour", text="")
    row.operator("multilayer_skin.match_colour", icon="EYEDROPPER")
    box.row(align=True).prop(s, "match_free", expand=True)
    if s.match_delta_e >= 0:
        box.label(text=f"Last match: ΔE2000 {s.match_delta_e:.2f}")
    box.operator("multilayer_skin.albedo_maps", icon="IMAGE_DATA")
    col = box.column(align=True)
    col.scale_y = 0.8
    col.label(text="Melanin / Hemoglobin Map inputs: Non-Color, 0–1", icon="INFO")
    col.label(text="0.5 = this preset, 0 = ¼×, 1 = 4× (×2 per 0.25)")


#: Render engines whose materials the panels apply to (the bake fits Cycles, EEVEE or both, and the panel says which
#: the material is right in). Workbench gets no panel.
COMPAT_ENGINES = {"CYCLES", "BLENDER_EEVEE", "BLENDER_EEVEE_NEXT"}


def _settings(context):
    mat = active_material(context)
    return None if mat is None or not hasattr(mat, "multilayer_skin") else mat.multilayer_skin


def _busy_row(layout, material) -> bool:
    """A progress bar while the worker thread bakes this material (Bake Skin, live update); True if busy."""
    from .background import BUSY

    busy = BUSY.get(material.name)
    if busy is None:
        return False
    frac = float(busy["progress"][0])
    what = busy["what"][:1].upper() + busy["what"][1:]
    text = (f"{what}: {100 * frac:.0f} %" if frac > 0 else f"{what} in the background…") \
        + (" (Esc cancels)" if busy.get("cancellable") else "")
    if hasattr(layout, "progress"):  # Blender 4.0+
        layout.progress(factor=frac, type="BAR", text=text)
    else:
        layout.label(text=text, icon="SORTTIME")
    return True


def engine_note(targets: str, scene_engine: str) -> str:
    """What the panel says when the scene's engine is not one the material is baked for ("" when it is)."""
    eevee = scene_engine.startswith("BLENDER_EEVEE")
    if targets == "CYCLES" and eevee:
        return "Baked for Cycles only: EEVEE reads these values its own way (set Render Engines to Cycles + EEVEE)"
    if targets == "EEVEE" and scene_engine == "CYCLES":
        return "Baked for EEVEE only: Cycles renders the EEVEE lobe (set Render Engines to Cycles + EEVEE)"
    return ""


def draw_header(layout, context) -> None:
    """The parent panel: engine note, presets, the worker's progress, the main buttons."""
    mat = active_material(context)
    s = _settings(context)
    if s is None:
        layout.label(text="No material")
        return
    note = engine_note(s.engine, context.scene.render.engine)
    if note:
        layout.label(text=note, icon="INFO")
    row = layout.row(align=True)
    row.menu("MLS_MT_presets", text=s.preset or "Presets")
    row.operator("multilayer_skin.preset_add", text="", icon="ADD")
    op = row.operator("multilayer_skin.preset_remove", text="", icon="REMOVE")
    op.name = s.preset
    busy = _busy_row(layout, mat)
    row = layout.row(align=True)
    row.scale_y = 1.3
    row.enabled = not busy
    row.operator("multilayer_skin.bake", icon="SHADING_RENDERED")
    row.operator("multilayer_skin.render_comparison", icon="RENDER_STILL")
    if s.last_error:
        layout.label(text=s.last_error, icon="ERROR")


def _column(layout, settings, props):
    col = layout.column(align=True)
    col.use_property_split = True  # label left, value right (Blender's layout convention)
    col.use_property_decorate = False
    for name in props:
        col.prop(settings, name)
    return col


def draw_epidermis(layout, s) -> None:
    _column(layout, s, ("melanin", "melanin_blend", "epidermis_mm"))


def draw_dermis(layout, s) -> None:
    col = _column(layout, s, ("hemoglobin", "oxygenation", "dermis_semi_infinite"))
    _prop_unless(col, s, "dermis_mm", s.dermis_semi_infinite)
    col.prop(s, "dermis_scattering_500")
    _prop_unless(col, s, "dermis_scattering_power", s.dermis_scattering_500 <= 0)
    _prop_unless(col, s, "dermis_scattering_scale", s.dermis_scattering_500 > 0)


def draw_chromophores(layout, s) -> None:
    _column(layout, s, ("carotene_epidermis", "carotene_blood", "bilirubin_blood"))


def draw_surface(layout, s) -> None:
    _column(layout, s, ("eta", "anisotropy", "roughness"))


def draw_bake(layout, s) -> None:
    col = _column(layout, s, ("engine", "model", "method", "target_version", "max_lobes", "tolerance",
                              "footprint_mm", "use_scene_units"))
    _prop_unless(col, s, "mm_per_unit", s.use_scene_units)
    col.prop(s, "live_update")
    layout.operator("multilayer_skin.plan_shot", icon="CAMERA_DATA")
    if s.shot_plan:
        layout.label(text=s.shot_plan, icon="INFO")
    layout.operator("multilayer_skin.export_profile", icon="EXPORT")


def draw_result(layout, s) -> None:
    try:
        rec = json.loads(s.bake_json)
    except ValueError:
        layout.label(text="unreadable bake record", icon="ERROR")
        return
    engines = {"cycles": "Cycles", "eevee": "EEVEE", "both": "Cycles + EEVEE"}.get(rec.get("engine", "cycles"))
    if rec["lobes"]:
        layout.label(text=f"Cycles: {rec['method']}, {len(rec['lobes'])} lobe(s), Blender {rec['blender_version']}")
    else:
        layout.label(text=f"{engines}, Blender {rec['blender_version']}")
    layout.prop(s, "swatch", text="Total reflectance")
    mmpu = rec.get("mm_per_unit", 1000.0)
    eevee = rec.get("eevee")
    named = [(f"Lobe {i + 1} (w {lobe['weight']:.2f})", lobe) for i, lobe in enumerate(rec["lobes"])]
    for name, lobe in named + ([("EEVEE lobe", eevee["lobes"][0])] if eevee else []):
        r = lobe["radius_mm"]
        layout.label(text=f"{name}: radius " + " / ".join(f"{x:.3g}" for x in r)
                     + " mm = " + " / ".join(f"{x / mmpu:.3g}" for x in r) + " units")
    if rec["lobes"]:
        layout.label(text="Cycles fit (max CDF error): " + "  ".join(f"{e['channel']} {e['max_cdf_error']:.3f}"
                                                                     for e in rec["fit_error"]))
    if eevee:
        layout.label(text="EEVEE fit (max edge error): " + "  ".join(f"{e['channel']} {e['max_edge_error']:.3f}"
                                                                     for e in eevee["fit_error"]))
    for w in rec.get("warnings", [])[:3]:
        layout.label(text=w, icon="INFO")


#: (label, draw) of the subpanels, in order; "Colour" and "Chromophores" start closed.
SECTIONS = (("Epidermis", draw_epidermis), ("Dermis", draw_dermis), ("Chromophores", draw_chromophores),
            ("Colour", _draw_colour), ("Surface", draw_surface), ("Bake", draw_bake), ("Baked Result", draw_result))
CLOSED = {"Chromophores", "Colour"}


class _SkinPanel:
    @classmethod
    def poll(cls, context):
        return active_material(context) is not None and context.scene.render.engine in COMPAT_ENGINES


class MLS_PT_material(_SkinPanel, bpy.types.Panel):
    bl_label = "Multilayer Skin"
    bl_idname = "MLS_PT_material"
    bl_space_type = "PROPERTIES"
    bl_region_type = "WINDOW"
    bl_context = "material"

    def draw(self, context):
        draw_header(self.layout, context)


class MLS_PT_shader_editor(_SkinPanel, bpy.types.Panel):
    bl_label = "Multilayer Skin"
    bl_idname = "MLS_PT_shader_editor"
    bl_space_type = "NODE_EDITOR"
    bl_region_type = "UI"
    bl_category = "Skin"

    @classmethod
    def poll(cls, context):
        space = context.space_data
        return getattr(space, "tree_type", "") == "ShaderNodeTree" and super().poll(context)

    def draw(self, context):
        draw_header(self.layout, context)


def _subpanel(parent, title: str, draw) -> type:
    """A child panel of ``parent`` drawing one section (the same sections in both editors)."""
    def draw_fn(self, context):
        draw(self.layout, _settings(context))

    def poll(cls, context):
        s = _settings(context)
        return parent.poll(context) and s is not None and (title != "Baked Result" or bool(s.bake_json))

    attrs = {"bl_label": title, "bl_idname": f"{parent.bl_idname}_{title.lower().replace(' ', '_')}",
             "bl_space_type": parent.bl_space_type, "bl_region_type": parent.bl_region_type,
             "bl_parent_id": parent.bl_idname, "bl_options": {"DEFAULT_CLOSED"} if title in CLOSED else set(),
             "draw": draw_fn, "poll": classmethod(poll)}
    for key in ("bl_context", "bl_category"):
        if hasattr(parent, key):
            attrs[key] = getattr(parent, key)
    return type(attrs["bl_idname"], (bpy.types.Panel,), attrs)


CLASSES = (MLS_PT_material, MLS_PT_shader_editor,
           *(_subpanel(parent, title, draw) for parent in (MLS_PT_material, MLS_PT_shader_editor)
             for title, draw in SECTIONS))
