"""Plan This Shot: the active skin material's pixel footprint from the scene camera and its cheapest setting
within the ΔE budget (Blender only). The footprint is read on the main thread (milliseconds); the model
comparison runs in the add-on's worker thread; the readout (and, with Apply, the model) is written when done."""

from __future__ import annotations

import bpy

from ..addon.blender.background import run_in_background
from ..addon.blender.props import active_material, poll_skin_material
from .background import Background, interactive


class MLS_OT_plan_shot(Background, bpy.types.Operator):
    """Measure this material's mm per pixel in the scene camera and pick the cheapest model within budget"""

    bl_idname = "multilayer_skin.plan_shot"
    bl_label = "Plan This Shot"
    bl_options = {"REGISTER", "UNDO"}

    budget_de: bpy.props.FloatProperty(name="Budget ΔE2000", default=1.0, min=0.01, max=50.0)
    apply: bpy.props.BoolProperty(name="Apply the Model", default=False,
                                  description="set the material's model to the plan's choice")

    @classmethod
    def poll(cls, context):
        if not poll_skin_material(cls, context):
            return False
        if getattr(context.scene, "camera", None) is None:
            cls.poll_message_set("the scene has no camera")
            return False
        return True

    def _inputs(self, context):
        from ..addon.blender.material_bake import source_of, working_space
        from ..addon.blender.shot_plan import material_footprint
        from ..addon.physics.models import BEST_MODEL
        from ..addon.skin.spectral_profile import ColourSettings

        mat = active_material(context)
        self._material = mat.name
        self._footprint = material_footprint(context.scene, context.scene.camera, mat)
        self._kind, source = source_of(mat.multilayer_skin)
        return (source, self._footprint, self.budget_de, ColourSettings(working_space=working_space()), BEST_MODEL,
                float(mat.multilayer_skin.roughness))

    def execute(self, context):
        from ..addon.studies.shot_budget import plan_skin

        inputs = self._inputs(context)
        if self._footprint is None or self._kind != "skin":
            self.finish(context, bpy.data.materials[self._material], None)
            return {"FINISHED"}
        if interactive(context):
            return self.begin(context, run_in_background(plan_skin, *inputs), "planning the shot", self._material)
        self.finish(context, bpy.data.materials[self._material], plan_skin(*inputs))
        return {"FINISHED"}

    def invoke(self, context, event):
        return self.execute(context)

    def finish(self, context, mat, plan):
        from ..addon.blender.shot_plan import apply_plan, plan_row, readout

        row = plan_row(mat, self._footprint, plan, self._kind)
        if self.apply:
            apply_plan(mat, row)
        mat.multilayer_skin.shot_plan = readout(row)
        self.report({"INFO"}, mat.multilayer_skin.shot_plan + (f"; model set to {row['applied_model']}"
                                                               if "applied_model" in row else ""))


CLASSES = (MLS_OT_plan_shot,)
