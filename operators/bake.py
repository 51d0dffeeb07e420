"""Bake operator: skin settings of the active material → the Multilayer Skin node group (Blender only)."""

from __future__ import annotations

import bpy

from ..addon.blender.material_bake import bake_material
from ..addon.blender.props import active_material, poll_skin_material


class MLS_OT_bake(bpy.types.Operator):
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
        err = max(e["max_cdf_error"] for e in rec["fit_error"])
        self.report({"INFO"}, f"Baked {len(rec['lobes'])} lobe(s), {rec['method']}, max CDF error {err:.3f}")
        for w in rec["warnings"]:
            self.report({"WARNING"}, w)
        return {"FINISHED"}


CLASSES = (MLS_OT_bake,)
