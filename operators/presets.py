"""Preset operators and menu: apply, add (user directory), remove (user presets only). Blender only."""

from __future__ import annotations

import bpy

from ..addon.blender.props import SKIN_KEYS, active_material, poll_skin_material
from ..addon.errors import InputError



def _library():
    from ..addon.blender.material_bake import user_preset_dir
    from ..addon.skin.presets import load_library

    return load_library(user_preset_dir())




def apply_preset(material, name: str) -> None:
    """Validate first, then set: an unknown or broken preset leaves the material untouched."""
    lib = _library()
    preset = lib.get(name)
    s = material.multilayer_skin
    values = {}
    if preset.kind == "skin":
        values = {k: getattr(preset.skin, k) for k in SKIN_KEYS}
        values["dermis_semi_infinite"] = preset.skin.dermis_mm == float("inf")
        if not values["dermis_semi_infinite"]:
            values["dermis_mm"] = preset.skin.dermis_mm
    else:
        preset.stack  # validates
    live = s.live_update
    s.live_update = False
    try:
        for k, v in values.items():
            setattr(s, k, v)
        if "roughness" in preset.surface:
            s.roughness = preset.surface["roughness"]
        s.preset = preset.name
    finally:
        s.live_update = live


class MLS_OT_preset_apply(bpy.types.Operator):
    """Apply a skin preset to the active material's Multilayer Skin settings"""

    bl_idname = "multilayer_skin.preset_apply"
    bl_label = "Apply Skin Preset"
    bl_options = {"REGISTER", "UNDO"}

    name: bpy.props.StringProperty(name="Preset")

    @classmethod
    def poll(cls, context):
        return poll_skin_material(cls, context)

    def execute(self, context):
        try:
            apply_preset(active_material(context), self.name)
        except InputError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        self.report({"INFO"}, f"Applied preset '{self.name}'")
        return {"FINISHED"}


class MLS_OT_preset_add(bpy.types.Operator):
    """Save the current skin settings as a user preset (in the extension's user directory)"""

    bl_idname = "multilayer_skin.preset_add"
    bl_label = "Add Skin Preset"
    bl_options = {"REGISTER"}

    name: bpy.props.StringProperty(name="Name", default="my_skin")
    description: bpy.props.StringProperty(name="Description", default="User skin preset")
    overwrite: bpy.props.BoolProperty(name="Overwrite", default=False,
                                      description="replace a user preset of the same name")

    @classmethod
    def poll(cls, context):
        return poll_skin_material(cls, context)

    def invoke(self, context, event):
        return context.window_manager.invoke_props_dialog(self)

    def execute(self, context):
        from ..addon.blender.material_bake import user_preset_dir
        from ..addon.skin.presets import Preset, preset_from_dict, save_preset

        s = active_material(context).multilayer_skin
        name = self.name.strip().lower().replace(" ", "_")
        try:
            preset = Preset(name, "skin", self.name, self.description, "saved from Blender", s.to_params(), None,
                            {"roughness": s.roughness}, "user")
            preset_from_dict(preset.to_dict(), f"preset '{name}'", "user")  # validate name and values
            lib = _library()
            if name in lib.presets and lib.presets[name].origin != "user":
                raise InputError(f"'{name}' is a built-in preset: choose another name", where="Name")
            if name in lib.presets and not self.overwrite:
                raise InputError(f"a user preset '{name}' exists: tick Overwrite to replace it", where="Name")
            path = save_preset(preset, user_preset_dir())
        except (InputError, ValueError) as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        self.report({"INFO"}, f"Saved preset to {path}")
        return {"FINISHED"}


class MLS_OT_preset_remove(bpy.types.Operator):
    """Remove a user preset (built-in presets cannot be removed)"""

    bl_idname = "multilayer_skin.preset_remove"
    bl_label = "Remove Skin Preset"
    bl_options = {"REGISTER"}

    name: bpy.props.StringProperty(name="Preset")

    @classmethod
    def poll(cls, context):
        try:
            has_user = any(p.origin == "user" for p in _library().presets.values())
        except InputError:
            has_user = False
        if not has_user and hasattr(cls, "poll_message_set"):
            cls.poll_message_set("there are no user presets to remove")
        return has_user

    def invoke(self, context, event):
        return context.window_manager.invoke_confirm(self, event)

    def execute(self, context):
        lib = _library()
        try:
            preset = lib.get(self.name)
        except InputError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        if preset.origin != "user" or preset.path is None:
            self.report({"ERROR"}, f"'{self.name}' is a built-in preset and cannot be removed")
            return {"CANCELLED"}
        preset.path.unlink()
        self.report({"INFO"}, f"Removed user preset '{self.name}'")
        return {"FINISHED"}


class MLS_MT_presets(bpy.types.Menu):
    bl_idname = "MLS_MT_presets"
    bl_label = "Skin Presets"

    def draw(self, context):
        layout = self.layout
        try:
            lib = _library()
        except InputError as exc:
            layout.label(text=str(exc), icon="ERROR")
            return
        for kind, title in (("skin", "Skin tones"), ("stack", "Measured media (Jensen 2001)")):
            layout.label(text=title)
            for p in lib.presets.values():
                if p.kind == kind:
                    op = layout.operator(MLS_OT_preset_apply.bl_idname, text=p.label + (" (user)" if p.origin == "user"
                                                                                          else ""))
                    op.name = p.name
        for note in lib.notices:
            layout.label(text=note, icon="INFO")


CLASSES = (MLS_OT_preset_apply, MLS_OT_preset_add, MLS_OT_preset_remove, MLS_MT_presets)
