"""Bake operator: skin settings of the active material → the Multilayer Skin node group (Blender only).

From the UI the physics runs in the add-on's worker thread (progress in the status bar, Esc cancels) and
the group is written on the main thread when it is done: one undo step, Blender responsive meanwhile.
From scripts and in background mode ``execute`` bakes synchronously.
"""

from __future__ import annotations

import threading

import bpy

from ..addon.blender.background import submit
from ..addon.blender.material_bake import bake_inputs, bake_material, write_bake
from ..addon.blender.props import active_material, poll_skin_material
from .background import Background, interactive


class MLS_OT_bake(Background, bpy.types.Operator):
    """Fit Cycles random-walk lobes to the layered skin profile and write the Multilayer Skin node group"""

    bl_idname = "multilayer_skin.bake"
    bl_label = "Bake Skin"
    bl_options = {"REGISTER", "UNDO"}

    lookups: bpy.props.BoolProperty(name="Melanin/Hemoglobin Maps", default=True,
                                    description="also bake the lookup curves for the map inputs")

    @classmethod
    def poll(cls, context):
        return poll_skin_material(cls, context)

    def execute(self, context):
        mat = active_material(context)
        wm = context.window_manager
        wm.progress_begin(0, 1)
        try:
            rec = bake_material(mat, self.lookups, context.scene, progress=wm.progress_update)
        except Exception as exc:  # noqa: BLE001 - every failure is reported; the material was restored
            mat.multilayer_skin.last_error = str(exc)
            self.report({"ERROR"}, f"Bake failed, material unchanged: {exc}")
            return {"CANCELLED"}
        finally:
            wm.progress_end()
        self._report(rec)
        return {"FINISHED"}

    def invoke(self, context, event):
        if not interactive(context):
            return self.execute(context)
        mat = active_material(context)
        try:
            self._inputs = bake_inputs(mat, self.lookups, context.scene)
        except Exception as exc:  # noqa: BLE001 - e.g. a broken preset: nothing started
            self.report({"ERROR"}, f"Bake failed, material unchanged: {exc}")
            return {"CANCELLED"}
        progress = [0.0]
        cancel = threading.Event()
        future = submit(self._inputs, lambda f: progress.__setitem__(0, f), cancel)
        return self.begin(context, future, f"baking '{mat.name}'", mat.name, cancel, progress)

    def finish(self, context, mat, result):
        try:
            rec = write_bake(mat, self._inputs, result)
        except Exception as exc:
            mat.multilayer_skin.last_error = str(exc)
            raise
        self._report(rec)

    def _report(self, rec: dict) -> None:
        err = max(e["max_cdf_error"] for e in rec["fit_error"])
        self.report({"INFO"}, f"Baked {len(rec['lobes'])} lobe(s), {rec['method']}, max CDF error {err:.3f}")
        for w in rec["warnings"]:
            self.report({"WARNING"}, w)


CLASSES = (MLS_OT_bake,)
