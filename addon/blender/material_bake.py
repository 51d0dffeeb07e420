"""The material-bake step shared by the Bake operator and live update: skin settings of a material → the
Multilayer Skin node group (Blender only). It sits below both :mod:`.props` and :mod:`operators.bake`."""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass

import bpy
import numpy as np

#: The extension's package (``bl_ext.<repo>.multilayer_skin`` inside Blender, ``multilayer_skin`` outside).
EXTENSION_PACKAGE = __name__.rsplit(".addon.", 1)[0]


def parameter_hash(settings) -> str:
    """Hash of every setting a bake depends on (the panel compares it with the last bake's to show "stale")."""
    from ..skin.parameters import PARAMETER_RANGES

    keys = ["preset", "dermis_semi_infinite", "dermis_mm", *(k for k in PARAMETER_RANGES if k != "dermis_mm"),
            "tolerance", "max_lobes", "model", "method", "target_version", "roughness", "footprint_mm", "engine"]
    data = {k: getattr(settings, k) for k in keys}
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


def user_cache_dir():
    """Where the physics keeps its generated tables: the extension's user directory inside Blender (None outside
    it: the physics' own default)."""
    try:
        return bpy.utils.extension_path_user(EXTENSION_PACKAGE, path="cache", create=True)
    except (ValueError, AttributeError, RuntimeError):
        return None


@dataclass(frozen=True)
class BakeInputs:
    """Everything a bake reads from Blender, taken on the main thread so :func:`compute_bake` can run in a
    worker thread (bpy data is not thread-safe)."""

    material: str
    kind: str
    source: object  # SkinParameters or Stack
    method: str | None
    max_lobes: int
    tolerance: float
    blender_version: str
    model: str
    working_space: str
    lookups: bool
    mm_per_unit: float
    roughness: float
    hash: str
    footprint_mm: float | None = None  # fit only what pixels of this size resolve (None: the whole profile)
    engine: str = "both"  # cycles | eevee | both (addon.bake.bake.ENGINES)


def bake_inputs(material, lookups: bool = True, scene=None) -> BakeInputs:
    """Snapshot of the material's settings for one bake (main thread)."""
    from ...nodes.skin_group import scene_mm_per_unit

    scene = scene or bpy.context.scene
    s = material.multilayer_skin
    kind, source = source_of(s)
    mmpu = scene_mm_per_unit(scene) if s.use_scene_units else s.mm_per_unit
    return BakeInputs(material.name, kind, source, None if s.method == "AUTO" else s.method, s.max_lobes,
                      s.tolerance, target_version(s), s.model, working_space(), lookups and kind == "skin", mmpu,
                      s.roughness, parameter_hash(s), s.footprint_mm if s.footprint_mm > 0 else None,
                      s.engine.lower())


@dataclass
class BakeOutput:
    result: object  # BakeResult
    lookups: dict | None


def compute_bake(inp: BakeInputs, progress=None, cancel=None) -> BakeOutput:
    """The physics of a bake: fit, then the melanin and hemoglobin lookups (pure Python, no bpy; any thread).
    ``progress(fraction)`` is called between steps; ``cancel`` (a threading.Event) stops between them."""
    from ..bake.bake import bake
    from ..bake.lookup import DEFAULT_POINTS, DEFAULT_SPAN, build_lookups
    from ..errors import InputError
    from ..skin.spectral_profile import ColourSettings

    kw = {"blender_version": inp.blender_version, "model": inp.model,
          "settings": ColourSettings(working_space=inp.working_space), "footprint_mm": inp.footprint_mm,
          "roughness": inp.roughness}
    res = bake(inp.source, inp.kind, method=inp.method, max_lobes=inp.max_lobes, tolerance=inp.tolerance,
               engine=inp.engine, **kw)
    lk_json = None
    if inp.lookups:
        if cancel is not None and cancel.is_set():
            raise InputError("cancelled", where="bake")
        if progress:
            progress(0.3)
        lookups = build_lookups(inp.source, res, ("melanin", "hemoglobin"), DEFAULT_POINTS, DEFAULT_SPAN,
                                progress=(lambda done, total: progress(0.3 + 0.7 * done / total)) if progress
                                else None, cancel=cancel, **kw)
        lk_json = {key: {"x": lk.x.tolist(), "color_ratio": lk.color_ratio.tolist(),
                         "radius_ratio": lk.radius_ratio.tolist()} for key, lk in lookups.items()}
    return BakeOutput(res, lk_json)


def write_bake(material, inp: BakeInputs, out: BakeOutput) -> dict:
    """Write a computed bake into the material's node group (main thread). If writing fails the previous
    group is restored, so a failed bake leaves the material as it was."""
    from ...nodes.skin_group import apply_to_material, ensure_node_tree, find_group, group_name, other_users
    from ..bake.lookup import DEFAULT_SPAN

    s = material.multilayer_skin
    res, lk_json = out.result, out.lookups
    ensure_node_tree(material)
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
        apply_to_material(material, res.to_json(), lk_json, inp.roughness, inp.mm_per_unit, notes=notes)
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
    record.update({"params": inp.source.to_dict() if inp.kind == "skin" else None, "lookups": bool(lk_json),
                   "span": DEFAULT_SPAN, "mm_per_unit": inp.mm_per_unit})
    s.bake_json = json.dumps(record)
    s.bake_hash = inp.hash
    s.swatch = tuple(float(np.clip(x, 0, 1)) for x in res.target_R_total)
    s.last_error = ""
    return record


def bake_material(material, lookups: bool = True, scene=None, progress=None) -> dict:
    """Bake and write the node group, synchronously (scripts, background mode). Everything is computed
    before any datablock changes; a failed bake leaves the material as it was."""
    inp = bake_inputs(material, lookups, scene)
    return write_bake(material, inp, compute_bake(inp, progress))
