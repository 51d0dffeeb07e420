"""Colour operators: Match Colour (colour → skin parameters) and Skin Maps from Albedo (Blender only).

From the UI both run their computation in a worker thread (inputs read on the main thread first) and
poll it from a modal timer, so Blender stays responsive (Esc cancels); the result is applied on the
main thread in one undo step. ``execute`` (scripts, background mode) runs synchronously.
"""

from __future__ import annotations

import threading
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path

import bpy

from ..addon.blender.props import FREE_ITEMS, active_material, poll_skin_material
from ..addon.skin.match import DEFAULT_FREE

_POOL = ThreadPoolExecutor(max_workers=1, thread_name_prefix="multilayer_skin")


def run_match(params, model: str, rgb, free: tuple[str, ...], working_space: str,
              cancel: threading.Event | None = None):
    """(MatchResult, RGB) from ``params`` as the starting point (pure Python: runs in the worker thread)."""
    from ..addon.skin.match import match_rgb
    from ..addon.skin.spectral_profile import ColourSettings

    return match_rgb(tuple(rgb), params, ColourSettings(working_space=working_space), free, model, cancel=cancel)


def run_maps(params, model: str, albedo: str, out: str, working_space: str) -> dict:
    """The albedo inversion for ``params`` (pure Python: runs in the worker thread)."""
    from ..addon.bake.texture_maps import albedo_to_maps
    from ..addon.skin.spectral_profile import ColourSettings

    return albedo_to_maps(albedo, out, params, ColourSettings(working_space=working_space), model)


def apply_parameters(material, params) -> None:
    """Write fitted skin parameters into the material's settings (main thread)."""
    s = material.multilayer_skin
    live = s.live_update
    s.live_update = False
    try:
        for key, value in params.to_dict().items():
            if key == "dermis_mm":
                continue
            setattr(s, key, value)
    finally:
        s.live_update = live


def link_maps(material, report: dict) -> list[str]:
    """Load the two EXRs (Non-Color) and feed them to the skin group's map inputs; returns what it did."""
    from ..addon.blender.props import group_node

    done = []
    images = {}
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


class _Background:
    """Modal polling of one future; subclasses start it in ``_start`` and apply it in ``_done``."""

    _future: Future | None = None
    _timer = None

    def _begin(self, context, future: Future, what: str):
        self._future = future
        self._cancel_event = getattr(self, "_cancel_event", None)
        wm = context.window_manager
        self._timer = wm.event_timer_add(0.2, window=context.window)
        wm.modal_handler_add(self)
        context.workspace.status_text_set(f"Multilayer Skin: {what} (Esc cancels)")
        return {"RUNNING_MODAL"}

    def _end(self, context):
        if self._timer is not None:
            context.window_manager.event_timer_remove(self._timer)
            self._timer = None
        context.workspace.status_text_set(None)

    def cancel(self, context):
        if self._cancel_event is not None:
            self._cancel_event.set()
        self._end(context)

    def modal(self, context, event):
        if event.type == "ESC":
            self.cancel(context)
            self.report({"WARNING"}, f"{self.bl_label} cancelled; nothing changed")
            return {"CANCELLED"}
        if event.type != "TIMER" or not self._future.done():
            return {"PASS_THROUGH"}
        self._end(context)
        try:
            result = self._future.result()
        except Exception as exc:  # noqa: BLE001 - reported; nothing was written
            self.report({"ERROR"}, f"{self.bl_label} failed, material unchanged: {exc}")
            return {"CANCELLED"}
        mat = bpy.data.materials.get(self._material)
        if mat is None:
            self.report({"ERROR"}, f"material '{self._material}' is gone")
            return {"CANCELLED"}
        self._done(context, mat, result)
        return {"FINISHED"}


class MLS_OT_match_colour(_Background, bpy.types.Operator):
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
        return s.to_params(), s.model, tuple(s.match_colour), free, working_space()

    def execute(self, context):  # synchronous: scripts and the redo panel
        try:
            result = run_match(*self._inputs(context))
        except Exception as exc:  # noqa: BLE001 - reported; nothing was written
            self.report({"ERROR"}, f"Match failed, material unchanged: {exc}")
            return {"CANCELLED"}
        self._done(context, bpy.data.materials[self._material], result)
        return {"FINISHED"}

    def invoke(self, context, event):
        if bpy.app.background or context.window is None:
            return self.execute(context)
        self._cancel_event = threading.Event()
        return self._begin(context, _POOL.submit(run_match, *self._inputs(context), self._cancel_event),
                           "matching colour")

    def _done(self, context, mat, result):
        match, _ = result
        apply_parameters(mat, match.parameters)
        mat.multilayer_skin.match_delta_e = match.delta_e
        self.report({"INFO"}, f"Matched: ΔE2000 {match.delta_e:.2f} after {match.evaluations} evaluations "
                              f"({', '.join(match.free)}); bake to update the shader")


class MLS_OT_albedo_maps(_Background, bpy.types.Operator):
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
        return s.to_params(), s.model, bpy.path.abspath(self.filepath), bpy.path.abspath(self.directory_out), \
            working_space()

    def invoke(self, context, event):
        if not self.filepath:  # choose the texture first; the file browser then calls execute
            context.window_manager.fileselect_add(self)
            return {"RUNNING_MODAL"}
        return self.execute(context)

    def execute(self, context):
        inputs = self._inputs(context)
        if not bpy.app.background and context.window is not None:
            self._cancel_event = None
            return self._begin(context, _POOL.submit(run_maps, *inputs), "inverting the albedo texture")
        try:  # synchronous: background mode and scripts
            report = run_maps(*inputs)
        except Exception as exc:  # noqa: BLE001 - reported; nothing was written
            self.report({"ERROR"}, f"Maps failed, material unchanged: {exc}")
            return {"CANCELLED"}
        self._done(context, bpy.data.materials[self._material], report)
        return {"FINISHED"}

    def _done(self, context, mat, report):
        linked = link_maps(mat, report)
        self.report({"INFO"}, f"Maps: ΔE2000 median {report['delta_e_median']:.2f}, p95 {report['delta_e_p95']:.2f}, "
                              f"{100 * report['out_of_reach']:.1f} % out of reach; {', '.join(linked)}")


CLASSES = (MLS_OT_match_colour, MLS_OT_albedo_maps)
