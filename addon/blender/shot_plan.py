"""Per-shot plan (Blender only): each skin material's pixel footprint from the camera, and its cheapest setting.

Footprint: surface distance per pixel along the view, in mm, at the depths where the object's (evaluated)
vertices are inside the frame — perspective: depth × sensor / (focal length × pixels across the fitted
sensor axis); orthographic: ortho scale / pixels; scene units via the material's mm per unit (the bake's).
Grazing views stretch the footprint further along the surface; the range reported is the along-view one,
whose finest end the plan budgets for (the conservative side).
"""

from __future__ import annotations

import numpy as np

from ..errors import InputError
from ..studies.shot_budget import DEFAULT_BUDGET_DE, plan_skin

#: Vertices sampled per object (evenly) for the footprint range.
MAX_VERTICES = 20000


def _bpy():
    import bpy

    return bpy


def pixels_across(scene, cam_data) -> tuple[float, str]:
    """(pixels along the axis the sensor size applies to, that axis)."""
    r = scene.render
    w = r.resolution_x * r.resolution_percentage / 100.0 * r.pixel_aspect_x
    h = r.resolution_y * r.resolution_percentage / 100.0 * r.pixel_aspect_y
    fit = cam_data.sensor_fit
    if fit == "HORIZONTAL" or (fit == "AUTO" and w >= h):
        return r.resolution_x * r.resolution_percentage / 100.0, "x"
    return r.resolution_y * r.resolution_percentage / 100.0, "y"


def mm_per_pixel_at(scene, camera, depth_units: np.ndarray, mm_per_unit: float) -> np.ndarray:
    """Footprint (mm per pixel) at camera-space depths (scene units)."""
    cam = camera.data
    n_px, _ = pixels_across(scene, cam)
    if cam.type == "ORTHO":
        return np.full(np.shape(depth_units), cam.ortho_scale / n_px * mm_per_unit)
    if cam.type != "PERSP":
        raise InputError(f"camera '{camera.name}' is {cam.type}; footprints need a perspective or orthographic "
                         "camera", where="--camera")
    sensor = cam.sensor_height if cam.sensor_fit == "VERTICAL" else cam.sensor_width  # AUTO: the larger axis
    return np.asarray(depth_units) * sensor / (cam.lens * n_px) * mm_per_unit


def object_footprint(scene, camera, obj, mm_per_unit: float, depsgraph=None) -> tuple[float, float] | None:
    """(finest, coarsest) mm per pixel over the object's vertices inside the frame; None if it is not seen."""
    from bpy_extras.object_utils import world_to_camera_view

    bpy = _bpy()
    depsgraph = depsgraph or bpy.context.evaluated_depsgraph_get()
    ev = obj.evaluated_get(depsgraph)
    mesh = ev.to_mesh()
    try:
        n = len(mesh.vertices)
        if n == 0:
            return None
        co = np.empty(n * 3)
        mesh.vertices.foreach_get("co", co)
        co = co.reshape(n, 3)[:: max(1, n // MAX_VERTICES)]
        mw = np.array(ev.matrix_world)
        world = co @ mw[:3, :3].T + mw[:3, 3]
    finally:
        ev.to_mesh_clear()
    from mathutils import Vector

    ndc = np.array([tuple(world_to_camera_view(scene, camera, Vector(p))) for p in world])
    seen = (ndc[:, 2] > 0) & (ndc[:, 0] >= 0) & (ndc[:, 0] <= 1) & (ndc[:, 1] >= 0) & (ndc[:, 1] <= 1)
    if not seen.any():
        return None
    cw = np.array(camera.matrix_world.inverted())
    depth = -(world[seen] @ cw[2, :3] + cw[2, 3])  # camera looks down −Z
    fp = mm_per_pixel_at(scene, camera, depth, mm_per_unit)
    return float(fp.min()), float(fp.max())


def skin_materials(scene) -> dict:
    """{material: [objects]} of the scene's objects whose material has Multilayer Skin settings in use."""
    out: dict = {}
    for obj in scene.objects:
        if obj.type != "MESH":
            continue
        for slot in obj.material_slots:
            mat = slot.material
            s = getattr(mat, "multilayer_skin", None) if mat is not None else None
            if s is not None and (s.bake_json or s.preset):
                out.setdefault(mat, [])
                if obj not in out[mat]:
                    out[mat].append(obj)
    return out


def material_footprint(scene, camera, material, objects=None, depsgraph=None) -> tuple[float, float] | None:
    """(finest, coarsest) mm per pixel of a skin material over its objects in the frame (None: not seen)."""
    from ...nodes.skin_group import scene_mm_per_unit

    bpy = _bpy()
    s = material.multilayer_skin
    mmpu = scene_mm_per_unit(scene) if s.use_scene_units else s.mm_per_unit
    if objects is None:
        objects = skin_materials(scene).get(material, [])
    depsgraph = depsgraph or bpy.context.evaluated_depsgraph_get()
    ranges = [r for r in (object_footprint(scene, camera, o, mmpu, depsgraph) for o in objects) if r]
    return (min(r[0] for r in ranges), max(r[1] for r in ranges)) if ranges else None


def plan_row(material, footprint, plan: dict | None, kind: str) -> dict:
    """One material's entry of a plan (see :func:`plan_scene`)."""
    row = {"material": material.name}
    if footprint is None:
        return row | {"visible": False, "note": "no vertex of its objects is in the frame"}
    if plan is None:
        return row | {"visible": True, "footprint_mm_per_px": list(footprint),
                      "note": f"a {kind} preset (measured medium): only skin is planned"}
    return row | {"visible": True, **plan}


def apply_plan(material, row: dict) -> None:
    """Set the material's model, lobe count and pixel footprint to the plan's (BRDF only keeps the cheapest SSS
    model and says so)."""
    if "model" not in row:
        return
    s = material.multilayer_skin
    model = row["model"] if row["model"] != "brdf" else "multipole"
    s.model = model
    s.footprint_mm = float(row["footprint_mm_per_px"][0])
    if row.get("max_lobes"):
        s.max_lobes = int(row["max_lobes"])
    row["applied_model"] = model
    if row["model"] == "brdf":
        row["note"] = "BRDF only is within budget; the cheapest SSS model is set (a bake still writes lobes)"


def plan_scene(scene=None, camera_name: str | None = None, budget_de: float = DEFAULT_BUDGET_DE,
               apply: bool = False) -> dict:
    """Per skin material: footprint range, chosen setting, predicted ΔE2000, times. ``apply`` sets the chosen
    model on each material (BRDF only keeps the cheapest SSS model and says so)."""
    from ..skin.spectral_profile import ColourSettings
    from .material_bake import source_of, working_space

    bpy = _bpy()
    scene = scene or bpy.context.scene
    if camera_name:
        camera = bpy.data.objects.get(camera_name)
        if camera is None or camera.type != "CAMERA":
            raise InputError(f"no camera object named {camera_name!r}", where="--camera")
    else:
        camera = scene.camera
        if camera is None:
            raise InputError("the scene has no active camera; name one with --camera", where="--camera")
    depsgraph = bpy.context.evaluated_depsgraph_get()
    rows = []
    for mat, objects in skin_materials(scene).items():
        fp = material_footprint(scene, camera, mat, objects, depsgraph)
        kind, source = source_of(mat.multilayer_skin)
        plan = plan_skin(source, fp, budget_de, ColourSettings(working_space=working_space()),
                         roughness=float(mat.multilayer_skin.roughness)) if fp is not None and kind == "skin" else None
        row = {**plan_row(mat, fp, plan, kind), "objects": [o.name for o in objects]}
        if apply:
            apply_plan(mat, row)
        rows.append(row)
    return {"camera": camera.name, "resolution": [scene.render.resolution_x, scene.render.resolution_y,
                                                  scene.render.resolution_percentage],
            "budget_delta_e": budget_de, "materials": rows}


def readout(row: dict) -> str:
    """One panel line: "this shot: 0.2–0.6 mm/px; multipole-ad (ΔE 0.4)"."""
    if not row.get("visible"):
        return "this shot: not in the camera's frame"
    lo, hi = row["footprint_mm_per_px"]
    if "chosen" not in row:
        return f"this shot: {lo:.2g}–{hi:.2g} mm/px"
    return (f"this shot: {lo:.2g}–{hi:.2g} mm/px; {row['chosen']} is within ΔE {row['predicted_delta_e']:.2f} "
            f"(multipole {row['multipole_delta_e']:.1f})")



def plan_file(scene_file: str | None, camera_name: str | None = None, budget_de: float = DEFAULT_BUDGET_DE,
              apply: bool = False) -> dict:
    """:func:`plan_scene` of a .blend (pip bpy) or of the file Blender has open (``blender -b F -c …``);
    ``apply`` saves the file. Blender's own messages go to stderr, so ``--json`` stdout stays one object."""
    from pathlib import Path

    try:
        bpy = _bpy()
    except ImportError:
        raise InputError("needs Blender's Python module (pip install bpy) or Blender itself: "
                         "blender -b FILE.blend -c multilayer_skin plan", where="plan") from None
    from . import props
    from .render_job import stdout_to_stderr

    with stdout_to_stderr():
        if not hasattr(bpy.types.Material, "multilayer_skin"):  # pip bpy: the settings need their property group
            for cls in props.CLASSES:
                bpy.utils.register_class(cls)
            props.register()
        if scene_file:
            path = Path(scene_file)
            if not path.is_file():
                raise InputError("no such file", where=str(path))
            bpy.ops.wm.open_mainfile(filepath=str(path.resolve()))
        elif not bpy.data.filepath:
            raise InputError("give --scene FILE.blend (or run blender -b FILE.blend -c multilayer_skin plan)",
                             where="--scene")
        result = plan_scene(bpy.context.scene, camera_name, budget_de, apply)
        result["file"] = bpy.data.filepath
        if apply:
            try:
                bpy.ops.wm.save_mainfile()
            except RuntimeError as exc:
                raise InputError(f"cannot save: {exc}", where=bpy.data.filepath) from None
            result["saved"] = True
    return result
