"""Panels: Properties ▸ Material ▸ Multilayer Skin, and the same in the Shader Editor sidebar (Blender only).

Draw code only reads properties and the stored bake record (no physics on the redraw path).
"""

from __future__ import annotations

import json

import bpy

from .props import active_material


def _section(layout, settings, title: str, icon: str, props) -> tuple:
    """A labelled box with one aligned column of properties; returns (box, column)."""
    box = layout.box()
    box.label(text=title, icon=icon)
    col = box.column(align=True)
    col.use_property_split = True  # label left, value right (Blender's layout convention)
    col.use_property_decorate = False
    for name in props:
        col.prop(settings, name)
    return box, col


def _prop_unless(col, settings, name: str, disabled: bool) -> None:
    """A property on its own row, greyed out while ``disabled``."""
    sub = col.row()
    sub.enabled = not disabled
    sub.prop(settings, name)


def _draw_colour(layout, s) -> None:
    """Match Colour (an eyedropper-friendly colour field) and the albedo → maps operator."""
    box = layout.box()
    box.label(text="Colour", icon="EYEDROPPER")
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


def draw_skin(layout, context) -> None:
    mat = active_material(context)
    if mat is None or not hasattr(mat, "multilayer_skin"):
        layout.label(text="No material")
        return
    s = mat.multilayer_skin
    engine = getattr(getattr(context, "scene", None), "render", None)
    if engine is not None and engine.engine != "CYCLES":
        layout.label(text="The bake targets Cycles; this engine renders its own approximation", icon="INFO")
    row = layout.row(align=True)
    row.menu("MLS_MT_presets", text=s.preset or "Presets")
    row.operator("multilayer_skin.preset_add", text="", icon="ADD")
    op = row.operator("multilayer_skin.preset_remove", text="", icon="REMOVE")
    op.name = s.preset
    _section(layout, s, "Epidermis", "OUTLINER_OB_SURFACE", ("melanin", "melanin_blend", "epidermis_mm"))
    _, col = _section(layout, s, "Dermis", "MOD_THICKNESS", ("hemoglobin", "oxygenation", "dermis_semi_infinite"))
    _prop_unless(col, s, "dermis_mm", s.dermis_semi_infinite)
    col.prop(s, "dermis_scattering_500")
    _prop_unless(col, s, "dermis_scattering_power", s.dermis_scattering_500 <= 0)
    _prop_unless(col, s, "dermis_scattering_scale", s.dermis_scattering_500 > 0)
    _section(layout, s, "Chromophores", "COLOR", ("carotene_epidermis", "carotene_blood", "bilirubin_blood"))
    _draw_colour(layout, s)
    _section(layout, s, "Surface", "MATERIAL", ("eta", "anisotropy", "roughness"))
    box, col = _section(layout, s, "Bake", "NODETREE",
                        ("model", "method", "target_version", "max_lobes", "tolerance", "footprint_mm",
                         "use_scene_units"))
    _prop_unless(col, s, "mm_per_unit", s.use_scene_units)
    col.prop(s, "live_update")
    row = box.row(align=True)
    row.scale_y = 1.3
    row.operator("multilayer_skin.bake", icon="SHADING_RENDERED")
    row.operator("multilayer_skin.render_comparison", icon="RENDER_STILL")
    plan = box.row(align=True)
    plan.operator("multilayer_skin.plan_shot", icon="CAMERA_DATA")
    if s.shot_plan:
        box.label(text=s.shot_plan, icon="INFO")
    box.operator("multilayer_skin.export_profile", icon="EXPORT")
    if s.last_error:
        box.label(text=s.last_error, icon="ERROR")
    if s.bake_json:
        try:
            rec = json.loads(s.bake_json)
        except ValueError:
            return
        info = layout.box()
        info.label(text=f"Baked: {rec['method']}, {len(rec['lobes'])} lobe(s), Blender {rec['blender_version']}")
        info.prop(s, "swatch", text="Total reflectance")
        mmpu = rec.get("mm_per_unit", 1000.0)
        for i, lobe in enumerate(rec["lobes"]):
            r = lobe["radius_mm"]
            info.label(text=f"Lobe {i + 1} (w {lobe['weight']:.2f}): radius " + " / ".join(f"{x:.3g}" for x in r)
                       + " mm = " + " / ".join(f"{x / mmpu:.3g}" for x in r) + " units")
        info.label(text="Fit error (max CDF): " + "  ".join(f"{e['channel']} {e['max_cdf_error']:.3f}"
                                                            for e in rec["fit_error"]))
        for w in rec.get("warnings", [])[:3]:
            info.label(text=w, icon="INFO")


class MLS_PT_material(bpy.types.Panel):
    bl_label = "Multilayer Skin"
    bl_idname = "MLS_PT_material"
    bl_space_type = "PROPERTIES"
    bl_region_type = "WINDOW"
    bl_context = "material"

    @classmethod
    def poll(cls, context):
        return active_material(context) is not None

    def draw(self, context):
        draw_skin(self.layout, context)


class MLS_PT_shader_editor(bpy.types.Panel):
    bl_label = "Multilayer Skin"
    bl_idname = "MLS_PT_shader_editor"
    bl_space_type = "NODE_EDITOR"
    bl_region_type = "UI"
    bl_category = "Skin"

    @classmethod
    def poll(cls, context):
        space = context.space_data
        return getattr(space, "tree_type", "") == "ShaderNodeTree" and active_material(context) is not None

    def draw(self, context):
        draw_skin(self.layout, context)


CLASSES = (MLS_PT_material, MLS_PT_shader_editor)
