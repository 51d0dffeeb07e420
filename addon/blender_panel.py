"""Panels: Properties ▸ Material ▸ Multilayer Skin, and the same in the Shader Editor sidebar (Blender only).

Draw code only reads properties and the stored bake record (no physics on the redraw path).
"""

from __future__ import annotations

import json

import bpy

from .blender_props import active_material




def draw_skin(layout, context) -> None:
    mat = active_material(context)
    if mat is None or not hasattr(mat, "multilayer_skin"):
        layout.label(text="No material")
        return
    s = mat.multilayer_skin
    row = layout.row(align=True)
    row.menu("MLS_MT_presets", text=s.preset or "Presets")
    row.operator("multilayer_skin.preset_add", text="", icon="ADD")
    op = row.operator("multilayer_skin.preset_remove", text="", icon="REMOVE")
    op.name = s.preset
    box = layout.box()
    box.label(text="Epidermis", icon="OUTLINER_OB_SURFACE")
    col = box.column(align=True)
    col.prop(s, "melanin")
    col.prop(s, "melanin_blend")
    col.prop(s, "epidermis_mm")
    box = layout.box()
    box.label(text="Dermis", icon="MOD_THICKNESS")
    col = box.column(align=True)
    col.prop(s, "hemoglobin")
    col.prop(s, "oxygenation")
    col.prop(s, "dermis_semi_infinite")
    sub = col.row()
    sub.enabled = not s.dermis_semi_infinite
    sub.prop(s, "dermis_mm")
    box = layout.box()
    box.label(text="Surface", icon="MATERIAL")
    col = box.column(align=True)
    col.prop(s, "eta")
    col.prop(s, "anisotropy")
    col.prop(s, "roughness")
    box = layout.box()
    box.label(text="Bake", icon="NODETREE")
    col = box.column(align=True)
    col.prop(s, "model")
    col.prop(s, "method")
    col.prop(s, "target_version")
    col.prop(s, "max_lobes")
    col.prop(s, "tolerance")
    col.prop(s, "use_scene_units")
    sub = col.row()
    sub.enabled = not s.use_scene_units
    sub.prop(s, "mm_per_unit")
    col.prop(s, "live_update")
    row = box.row(align=True)
    row.scale_y = 1.3
    row.operator("multilayer_skin.bake", icon="SHADING_RENDERED")
    row.operator("multilayer_skin.render_comparison", icon="RENDER_STILL")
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
