"""Colour operators: Match Colour (colour → skin parameters) and Skin Maps from Albedo (Blender only).

From the UI both run their computation in the add-on's worker thread (inputs read on the main thread
first) and write the result on the main thread when it is done, in one undo step; Esc cancels. ``execute``
(scripts, background mode) runs synchronously.
"""

from __future__ import annotations

import threading

import bpy

from ..addon.blender.background import run_in_background
from ..addon.blender.props import FREE_ITEMS, active_material, group_node, poll_skin_material
from ..addon.skin.match import DEFAULT_FREE
from ..addon.skin.presets import DEFAULT_ROUGHNESS
from .background import Background, interactive


def run_match(params, model: str, rgb, free: tuple[str, ...], working_space: str, roughness: float = DEFAULT_ROUGHNESS,
              cancel: threading.Event | None = None):
    """(MatchResult, RGB) from ``params`` as the starting point, the skin under the material's surface ``roughness``
    (pure Python: runs in the worker thread)."""
    from ..addon.skin.match import match_rgb
    from ..addon.skin.spectral_profile import ColourSettings

    return match_rgb(tuple(rgb), params, ColourSettings(working_space=working_space), free, model, cancel=cancel,
                     roughness=roughness)


def run_maps(params, model: str, albedo: str, out: str, working_space: str,
             roughness: float = DEFAULT_ROUGHNESS) -> dict:
    """The albedo inversion for ``params`` under the material's surface ``roughness`` (pure Python: runs in the
    worker thread)."""
    from ..addon.bake.texture_maps import albedo_to_maps
    from ..addon.skin.spectral_profile import ColourSettings

    return albedo_to_maps(albedo, out, params, ColourSettings(working_space=working_space), model,
                          roughness=roughness)


def apply_parameters(material, params) -> None:
    """Write fitted skin parameters into the material's settings (main thread)."""
    s = material.multilayer_skin
    live = s.live_update
    s.live_update = False
    try:
        for key, value in params.to_dict().items():
            if key != "dermis_mm":
                setattr(s, key, value)
    finally:
        s.live_update = live


def link_maps(material, report: dict) -> list[str]:
    """Load the two EXRs (Non-Color) and feed them to the skin group's map inputs; returns what it did."""
    done, images = [], {}
    for key, socket in (("melanin_map", "Melanin Map"), ("hemoglobin_map", "Hemoglobin Map")):
        img = bpy.data.images.load(report[key], check_existing=True)
        img.reload()
        img.colorspace_settings.name = "Non-Color"
        images[socket] = img
        done.append(img.name)
    node = group_node(material)
    if node is None:
        return done + ["no baked skin group: bake first, then link the images to Melanin Map / Hemoglobin Map"]
    tree = material.node_tree
    for i, (socket, img) in enumerate(images.items()):
        name = f"Multilayer Skin {socket}"
        tex = tree.nodes.get(name) or tree.nodes.new("ShaderNodeTexImage")
        tex.name = tex.label = name
        tex.image = img
        tex.location = (node.location.x - 320, node.location.y - 260 * i)
        tree.links.new(tex.outputs["Color"], node.inputs[socket])
    return done


class MLS_OT_match_colour(Background, bpy.types.Operator):
    """Find skin parameters whose total reflectance matches the Match Colour (linear, scene working space)"""

    bl_idname = "multilayer_skin.match_colour"
    bl_label = "Match Colour"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        return poll_skin_material(cls, context)

    def _inputs(self, context) -> tuple:
        """Everything the worker needs, read on the main thread (bpy data is not thread-safe)."""
        from ..addon.blender.material_bake import working_space

        mat = active_material(context)
        s = mat.multilayer_skin
        free = tuple(k for k, *_ in FREE_ITEMS if k in s.match_free) or DEFAULT_FREE
        self._material = mat.name
        return s.to_params(), s.model, tuple(s.match_colour), free, working_space(), float(s.roughness)

    def execute(self, context):  # synchronous: scripts and the redo panel
        try:
            result = run_match(*self._inputs(context))
        except Exception as exc:  # noqa: BLE001 - reported; nothing was written
            self.report({"ERROR"}, f"Match failed, material unchanged: {exc}")
            return {"CANCELLED"}
        self.finish(context, bpy.data.materials[self._material], result)
        return {"FINISHED"}

    def invoke(self, context, event):
        if not interactive(context):
            return self.execute(context)
        cancel = threading.Event()
        inputs = self._inputs(context)
        return self.begin(context, run_in_background(run_match, *inputs, cancel), "matching colour", self._material,
                          cancel)

    def finish(self, context, mat, result):
        match, _ = result
        apply_parameters(mat, match.parameters)
        mat.multilayer_skin.match_delta_e = match.delta_e
        self.report({"INFO"}, f"Matched: ΔE2000 {match.delta_e:.2f} after {match.evaluations} evaluations "
                              f"({', '.join(match.free)}); bake to update the shader")


class MLS_OT_albedo_maps(Background, bpy.types.Operator):
    """Invert a diffuse albedo texture into Melanin and Hemoglobin maps for the skin group (EXR, Non-Color)"""

    bl_idname = "multilayer_skin.albedo_maps"
    bl_label = "Skin Maps from Albedo"
    bl_options = {"REGISTER", "UNDO"}

    filepath: bpy.props.StringProperty(name="Albedo", subtype="FILE_PATH")
    directory_out: bpy.props.StringProperty(name="Output Folder", subtype="DIR_PATH", default="//skin_maps")
    filter_image: bpy.props.BoolProperty(default=True, options={"HIDDEN", "SKIP_SAVE"})

    @classmethod
    def poll(cls, context):
        return poll_skin_material(cls, context)

    def _inputs(self, context) -> tuple:
        from ..addon.blender.material_bake import working_space

        mat = active_material(context)
        s = mat.multilayer_skin
        self._material = mat.name
        return (s.to_params(), s.model, bpy.path.abspath(self.filepath), bpy.path.abspath(self.directory_out),
                working_space(), float(s.roughness))

    def invoke(self, context, event):
        if not self.filepath:  # choose the texture first; the file browser then calls execute
            context.window_manager.fileselect_add(self)
            return {"RUNNING_MODAL"}
        return self.execute(context)

    def execute(self, context):
        inputs = self._inputs(context)
        if interactive(context):
            return self.begin(context, run_in_background(run_maps, *inputs), "inverting the albedo texture",
                              self._material)
        try:  # synchronous: background mode and scripts
            report = run_maps(*inputs)
        except Exception as exc:  # noqa: BLE001 - reported; nothing was written
            self.report({"ERROR"}, f"Maps failed, material unchanged: {exc}")
            return {"CANCELLED"}
        self.finish(context, bpy.data.materials[self._material], report)
        return {"FINISHED"}

    def finish(self, context, mat, report):
        linked = link_maps(mat, report)
        self.report({"INFO"}, f"Maps: ΔE2000 median {report['delta_e_median']:.2f}, p95 {report['delta_e_p95']:.2f}, "
                              f"{100 * report['out_of_reach']:.1f} % out of reach; {', '.join(linked)}")


CLASSES = (MLS_OT_match_colour, MLS_OT_albedo_maps)
