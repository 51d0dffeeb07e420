"""The material-bake step shared by the Bake operator and live update: skin settings of a material → the
Multilayer Skin node group (Blender only). It sits below both :mod:`.props` and :mod:`operators.bake`."""

from __future__ import annotations

import hashlib
import json

import bpy
import numpy as np

#: The extension's package (``bl_ext.<repo>.multilayer_skin`` inside Blender, ``multilayer_skin`` outside).
EXTENSION_PACKAGE = __name__.rsplit(".addon.", 1)[0]


def parameter_hash(settings) -> str:
    """Hash of every setting a bake depends on (the panel compares it with the last bake's to show "stale")."""
    data = {k: getattr(settings, k) for k in ("preset", "melanin", "melanin_blend", "hemoglobin", "oxygenation",
                                              "epidermis_mm", "dermis_semi_infinite", "dermis_mm", "eta",
                                              "anisotropy", "tolerance", "max_lobes", "model", "method",
                                              "target_version", "roughness")}
    return hashlib.sha1(json.dumps(data, sort_keys=True).encode()).hexdigest()[:16]


def working_space() -> str:
    """The scene's working colour space where this Blender names one we support, else Linear Rec.709."""
    cs = getattr(bpy.data, "colorspace", None)
    name = getattr(cs, "working_space", None) if cs is not None else None
    from ..skin.colour_pipeline import WORKING_SPACES

    return name if name in WORKING_SPACES else "Linear Rec.709"


def target_version(settings) -> str:
    """The Blender version whose SSS semantics the bake writes ("AUTO": the running one)."""
    if settings.target_version == "AUTO":
        return f"{bpy.app.version[0]}.{bpy.app.version[1]}"
    return settings.target_version


def source_of(settings):
    """('skin', SkinParameters) or ('stack', Stack) for the material's settings."""
    if settings.preset:
        from ..skin.presets import load_library

        lib = load_library(user_preset_dir())
        if settings.preset in lib.presets and lib.presets[settings.preset].kind == "stack":
            return "stack", lib.presets[settings.preset].stack
    return "skin", settings.to_params()


def user_preset_dir():
    """User presets: the extension's user directory inside Blender, else the user config dir."""
    try:
        return bpy.utils.extension_path_user(EXTENSION_PACKAGE, path="presets", create=True)
    except (ValueError, AttributeError, RuntimeError):
        from ..skin.presets import user_dir

        return user_dir()


def bake_material(material, lookups: bool = True, scene=None, progress=None) -> dict:
    """Bake and write the node group. Everything is computed before any datablock changes; if writing
    fails the previous group is restored, so a failed bake leaves the material as it was."""
    from ...nodes.skin_group import apply_to_material, find_group, group_name, other_users, scene_mm_per_unit
    from ..bake.bake import bake
    from ..bake.lookup import DEFAULT_POINTS, DEFAULT_SPAN, build_lookup
    from ..skin.spectral_profile import ColourSettings

    scene = scene or bpy.context.scene
    s = material.multilayer_skin
    kind, source = source_of(s)
    settings = ColourSettings(working_space=working_space())
    kw = {"blender_version": target_version(s), "model": s.model, "settings": settings}
    res = bake(source, kind, method=None if s.method == "AUTO" else s.method, max_lobes=s.max_lobes,
               tolerance=s.tolerance, **kw)
    lk_json = None
    if lookups and kind == "skin":
        lk_json = {}
        for i, key in enumerate(("melanin", "hemoglobin")):
            if progress:
                progress(0.3 + 0.3 * i)
            lk = build_lookup(source, res, key, DEFAULT_POINTS, DEFAULT_SPAN, **kw)
            lk_json[key] = {"x": lk.x.tolist(), "color_ratio": lk.color_ratio.tolist(),
                            "radius_ratio": lk.radius_ratio.tolist()}
    mmpu = scene_mm_per_unit(scene) if s.use_scene_units else s.mm_per_unit
    if bpy.app.version < (5, 0, 0) and (material.node_tree is None or not material.use_nodes):
        material.use_nodes = True  # Blender 4.x materials can be node-less (5.x always has nodes)
    nt = material.node_tree
    # The new group is built in a private copy: the old one (perhaps shared with other materials, e.g. after
    # Shift+D) is never edited, so a failure or another material's bake cannot touch it.
    old = find_group(material)
    mine = [n for n in nt.nodes if n.bl_idname == "ShaderNodeGroup" and old is not None and n.node_tree == old]
    groups_before = set(bpy.data.node_groups)
    nodes_before = {n.name for n in nt.nodes}
    notes: list[str] = []
    try:
        if old is not None:
            work = old.copy()
            for n in mine:
                n.node_tree = work
        apply_to_material(material, res.to_json(), lk_json, s.roughness, mmpu, notes=notes)
    except Exception:
        for n in [n for n in nt.nodes if n.name not in nodes_before]:
            nt.nodes.remove(n)
        for n in mine:
            n.node_tree = old
        for g in [g for g in bpy.data.node_groups if g not in groups_before]:
            bpy.data.node_groups.remove(g)
        raise
    shared_with = other_users(old, material) if old is not None else []
    if old is not None and not shared_with:
        bpy.data.node_groups.remove(old)  # re-baking never leaves a .001 behind
    elif shared_with:
        notes.append(f"the group was shared with {', '.join(shared_with)}; this material now has its own")
    find_group(material).name = group_name(material)
    record = res.to_json()
    record["warnings"] = list(record.get("warnings", [])) + notes
    record.update({"params": source.to_dict() if kind == "skin" else None, "lookups": bool(lk_json),
                   "span": DEFAULT_SPAN, "mm_per_unit": mmpu})
    s.bake_json = json.dumps(record)
    s.bake_hash = parameter_hash(s)
    s.swatch = tuple(float(np.clip(x, 0, 1)) for x in res.target_R_total)
    s.last_error = ""
    return record
