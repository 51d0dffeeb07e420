"""Export the material's layered profile (JSON or CSV) and a sum-of-Gaussians fit (Blender only)."""

from __future__ import annotations

import csv
import json

import bpy
from bpy_extras.io_utils import ExportHelper

from ..addon.blender.background import run_in_background
from ..addon.blender.props import active_material, poll_skin_material
from ..addon.skin.presets import DEFAULT_ROUGHNESS
from .background import Background, interactive


def profile_export(settings, path: str, fmt: str) -> dict:
    """Synchronous export of a material's settings (main thread)."""
    from ..addon.blender.material_bake import working_space

    return write_profile(settings.to_params(), working_space(), path, fmt, float(settings.roughness))


def write_profile(params, space: str, path: str, fmt: str, roughness: float = DEFAULT_ROUGHNESS) -> dict:
    """Compute the profile (the skin under a surface of GGX ``roughness``) and its Gaussian fit and write them (pure
    Python: runs in the worker thread)."""
    from ..addon.bake.gaussians import fit_gaussians
    from ..addon.physics.models import BEST_MODEL
    from ..addon.skin.spectral_profile import ColourSettings, skin_profile

    prof, _ = skin_profile(params, settings=ColourSettings(working_space=space), model=BEST_MODEL,
                           roughness=roughness)
    fits = {ch: fit_gaussians(prof.r_mm, prof.R[c]) for c, ch in enumerate("RGB")}
    data = {"r_mm": prof.r_mm.tolist(), "R": {ch: prof.R[c].tolist() for c, ch in enumerate("RGB")},
            "R_total": prof.R_total.tolist(), "model": BEST_MODEL, "working_space": space, "roughness": roughness,
            "units": "R in 1/mm², per unit entering flux", "sum_of_gaussians": fits}
    with open(path, "w", newline="", encoding="utf-8") as f:
        if fmt == "CSV":
            w = csv.writer(f)
            w.writerow(["r_mm", "R_red", "R_green", "R_blue"])
            for i, r in enumerate(prof.r_mm):
                w.writerow([f"{r:.6g}"] + [f"{prof.R[c, i]:.6g}" for c in range(3)])
            with open(path.rsplit(".", 1)[0] + "_gaussians.json", "w", encoding="utf-8") as g:
                json.dump(fits, g, indent=1)
        else:
            json.dump(data, f, indent=1)
    return data


class MLS_OT_export_profile(Background, bpy.types.Operator, ExportHelper):
    """Export the skin's radial profile and a sum-of-Gaussians fit for real-time engines"""

    bl_idname = "multilayer_skin.export_profile"
    bl_label = "Export Skin Profile"
    bl_options = {"REGISTER"}

    filename_ext = ".json"
    filter_glob: bpy.props.StringProperty(default="*.json;*.csv", options={"HIDDEN"})
    format: bpy.props.EnumProperty(name="Format", items=[("JSON", "JSON", ""), ("CSV", "CSV", "")], default="JSON")

    @classmethod
    def poll(cls, context):
        return poll_skin_material(cls, context)

    def execute(self, context):
        mat = active_material(context)
        path = self.filepath
        if self.format == "CSV" and path.endswith(".json"):
            path = path[:-5] + ".csv"
        self._path = path
        if interactive(context):  # the transport profile takes seconds: compute and write in the worker
            from ..addon.blender.material_bake import working_space

            future = run_in_background(write_profile, mat.multilayer_skin.to_params(), working_space(), path,
                                       self.format)
            return self.begin(context, future, f"exporting the profile to {path}", mat.name)
        try:
            profile_export(mat.multilayer_skin, path, self.format)
        except OSError as exc:
            self.report({"ERROR"}, f"cannot write {path}: {exc.strerror}")
            return {"CANCELLED"}
        self.report({"INFO"}, f"Wrote {path}")
        return {"FINISHED"}

    def finish(self, context, mat, result):
        self.report({"INFO"}, f"Wrote {self._path}")


CLASSES = (MLS_OT_export_profile,)
