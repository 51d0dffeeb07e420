"""Per-material skin settings (a PropertyGroup on bpy.types.Material) and their live updates (Blender only).

Live update: the baked group carries melanin/hemoglobin lookup curves, so dragging Melanin or Hemoglobin
only moves the group node's map inputs (microseconds). Other parameters schedule an exact re-bake
0.4 s after the last change (bpy.app.timers), cached by a hash of the parameters.
"""

from __future__ import annotations

import json
import math
import time

import bpy
from bpy.props import BoolProperty, EnumProperty, FloatProperty, FloatVectorProperty, IntProperty, StringProperty

from ..skin.parameters import PARAMETER_RANGES, SkinParameters
from ..skin.presets import DEFAULT_ROUGHNESS

#: Last measured duration (ms) of a parameter-change callback, shown in the panel and read by the tests.
LAST_UPDATE_MS = {"value": 0.0}
_PENDING: set[str] = set()


def active_material(context):
    """The material the UI acts on: the Properties editor's, else the active object's active material."""
    return getattr(context, "material", None) or getattr(getattr(context, "object", None), "active_material", None)


def skin_material_problem(mat) -> str | None:
    """Why the skin operators cannot edit ``mat`` (None: they can). Edits of linked or overridden data do not
    persist, and Grease Pencil materials have no shader nodes."""
    if mat is None:
        return "no active material"
    if not hasattr(mat, "multilayer_skin"):
        return "the Multilayer Skin add-on is not registered"
    if getattr(mat, "library", None) is not None:
        return f"material '{mat.name}' is linked from {mat.library.filepath}: edit it in that file"
    if getattr(mat, "override_library", None) is not None:
        return f"material '{mat.name}' is a library override: make it local first"
    if getattr(mat, "is_grease_pencil", False):
        return f"material '{mat.name}' is a Grease Pencil material (no shader nodes)"
    return None


def has_skin_material(context) -> bool:
    """An active material the skin operators can edit (see :func:`skin_material_problem`)."""
    return skin_material_problem(active_material(context)) is None


def poll_skin_material(cls, context) -> bool:
    """Poll of every skin operator; says why in the tooltip when it fails."""
    problem = skin_material_problem(active_material(context))
    if problem is not None and hasattr(cls, "poll_message_set"):
        cls.poll_message_set(problem)
    return problem is None


#: Skin parameters stored one-to-one as properties (dermis_mm is split into a toggle and a thickness).
SKIN_KEYS = tuple(k for k in PARAMETER_RANGES if k != "dermis_mm")
#: Parameters Match Colour may fit: (key, label, description).
FREE_ITEMS = [("melanin", "Melanin", ""), ("hemoglobin", "Hemoglobin", ""),
              ("melanin_blend", "Eumelanin Share", ""), ("epidermis_mm", "Epidermis", ""),
              ("oxygenation", "Oxygenation", ""), ("carotene_epidermis", "Carotene", "")]


def skin_parameters(settings) -> SkinParameters:
    values = {k: getattr(settings, k) for k in SKIN_KEYS}
    return SkinParameters(**values, dermis_mm=math.inf if settings.dermis_semi_infinite else settings.dermis_mm)


def group_node(material):
    from ...nodes.skin_group import find_group

    ng = find_group(material)
    if ng is None:
        return None
    return next((n for n in material.node_tree.nodes if n.bl_idname == "ShaderNodeGroup" and n.node_tree == ng), None)


def _map_value(current: float, baked: float, span: float) -> float | None:
    if baked <= 0 or current <= 0:
        return None
    m = 0.5 + math.log2(current / baked) / (2 * span)
    return m if 0.0 <= m <= 1.0 else None


def _on_change(self, context) -> None:
    t0 = time.perf_counter()
    material = self.id_data
    if not self.bake_json or not self.live_update:
        return
    try:
        baked = json.loads(self.bake_json)
    except ValueError:
        return
    node = group_node(material)
    params = baked.get("params") or {}  # None for a stack preset: every change re-bakes
    try:
        now = self.to_params().to_dict()
    except ValueError:
        return
    # the surface's roughness is physics too (what the skin lets out): a new one needs a new bake, not a node value
    baked_rough = (baked.get("surface") or {}).get("roughness")
    same_surface = baked_rough is None or math.isclose(self.roughness, float(baked_rough), abs_tol=1e-6)
    only_maps = same_surface and all(k in ("melanin", "hemoglobin")
                                     or math.isclose(v, params.get(k, math.nan), rel_tol=1e-6) for k, v in now.items())
    if node is not None and only_maps and baked.get("lookups"):
        span = baked.get("span", 2.0)
        m = _map_value(self.melanin, params.get("melanin", self.melanin), span)
        h = _map_value(self.hemoglobin, params.get("hemoglobin", self.hemoglobin), span)
        if m is not None and h is not None and not node.inputs["Melanin Map"].is_linked \
                and not node.inputs["Hemoglobin Map"].is_linked:
            node.inputs["Melanin Map"].default_value = m
            node.inputs["Hemoglobin Map"].default_value = h
            node.inputs["Roughness"].default_value = self.roughness
            LAST_UPDATE_MS["value"] = (time.perf_counter() - t0) * 1e3
            return
    _schedule_rebake(material.name)
    LAST_UPDATE_MS["value"] = (time.perf_counter() - t0) * 1e3


#: Live update re-bakes this long after the *last* change (a trailing debounce: a slider drag bakes once).
DEBOUNCE_S = 0.4
_LAST_CHANGE: dict[str, float] = {}


def redraw_panels() -> None:
    """Redraw the Properties and Shader Editor areas (new values, or the progress of work in the worker)."""
    for window in getattr(bpy.context.window_manager, "windows", []):
        for area in window.screen.areas:
            if area.type in {"PROPERTIES", "NODE_EDITOR"}:
                area.tag_redraw()


#: Seconds between polls of a live re-bake running in the worker thread.
POLL_S = 0.1


def _schedule_rebake(name: str) -> None:
    _LAST_CHANGE[name] = time.monotonic()
    if name in _PENDING:
        return  # the pending timer sees the new time and waits again
    _PENDING.add(name)

    def run():
        from .background import submit
        from .material_bake import bake_inputs, parameter_hash

        wait = DEBOUNCE_S - (time.monotonic() - _LAST_CHANGE.get(name, 0.0))
        if wait > 1e-3:
            return wait  # changed again meanwhile: run again after the remaining quiet time
        mat = bpy.data.materials.get(name)
        if mat is None:
            _PENDING.discard(name)
            return None
        settings = mat.multilayer_skin
        if settings.bake_hash == parameter_hash(settings):
            _PENDING.discard(name)
            return None
        try:
            previous = json.loads(settings.bake_json) if settings.bake_json else {}
        except ValueError:
            previous = {}
        try:  # keep the map lookups a texture may be driving (computed in the worker thread)
            inputs = bake_inputs(mat, lookups=bool(previous.get("lookups")))
        except Exception as exc:  # noqa: BLE001 - keep the UI alive; the panel shows the error
            settings.last_error = str(exc)
            _PENDING.discard(name)
            return None
        from .background import mark_busy

        progress = [0.0]
        future = submit(inputs, lambda f: progress.__setitem__(0, f))
        mark_busy(name, "live re-bake", progress)
        redraw_panels()
        bpy.app.timers.register(lambda: _finish_rebake(name, inputs, future), first_interval=POLL_S)
        return None

    bpy.app.timers.register(run, first_interval=DEBOUNCE_S)


def _finish_rebake(name: str, inputs, future):
    """Poll a live re-bake; write it on the main thread in its own undo step when it is done."""
    from .material_bake import parameter_hash, write_bake

    from .background import mark_done, progress_moved

    if not future.done():
        if progress_moved(name):
            redraw_panels()  # the panel's progress bar
        return POLL_S
    mark_done(name)
    _PENDING.discard(name)
    mat = bpy.data.materials.get(name)
    if mat is None:
        return None
    settings = mat.multilayer_skin
    try:
        write_bake(mat, inputs, future.result())
    except Exception as exc:  # noqa: BLE001 - keep the UI alive; the panel shows the error
        settings.last_error = str(exc)
    else:
        try:
            bpy.ops.ed.undo_push(message="Multilayer Skin: live re-bake")
        except RuntimeError:  # no window context (background mode)
            pass
    if settings.live_update and settings.bake_hash != parameter_hash(settings):
        _schedule_rebake(name)  # changed while it baked: bake the newest values too
    redraw_panels()
    return None


def _prop(key: str, **kw):
    lo, hi, unit, text = PARAMETER_RANGES[key]
    default = getattr(SkinParameters(), key)
    return FloatProperty(name=kw.pop("name"), description=f"{text} ({unit})" if unit else text, default=default,
                         min=lo, max=hi if math.isfinite(hi) else 1e4, update=_on_change, **kw)


VERSIONS = [("AUTO", "This Blender", "Bake for the running Blender version"), ("4.2", "4.2 LTS", ""),
            ("4.5", "4.5 LTS", ""), ("5.0", "5.0", ""), ("5.2", "5.2 LTS", "radius = mean free path, van de Hulst")]


class MLS_SkinSettings(bpy.types.PropertyGroup):
    """Multilayer Skin parameters of one material."""

    preset: StringProperty(name="Preset", description="Preset the parameters came from", default="")
    melanin: _prop("melanin", name="Melanin", precision=4, step=0.1)
    melanin_blend: _prop("melanin_blend", name="Eumelanin Share", subtype="FACTOR")
    hemoglobin: _prop("hemoglobin", name="Hemoglobin", precision=4, step=0.1)
    oxygenation: _prop("oxygenation", name="Oxygenation", subtype="FACTOR")
    epidermis_mm: _prop("epidermis_mm", name="Epidermis (mm)", precision=3)
    dermis_semi_infinite: BoolProperty(name="Semi-infinite Dermis", default=True, update=_on_change)
    dermis_mm: FloatProperty(name="Dermis (mm)", description="dermis thickness (mm)", default=2.0, min=1e-3,
                             max=1e4, update=_on_change)
    eta: _prop("eta", name="IOR")
    anisotropy: _prop("anisotropy", name="Anisotropy g")
    dermis_scattering_scale: _prop("dermis_scattering_scale", name="Dermis Scattering ×")
    carotene_epidermis: _prop("carotene_epidermis", name="Carotene (µmol/L)", precision=3)
    carotene_blood: _prop("carotene_blood", name="Blood Carotene (µmol/L)", precision=3)
    bilirubin_blood: _prop("bilirubin_blood", name="Bilirubin (µmol/L)", precision=2)
    dermis_scattering_500: _prop("dermis_scattering_500", name="Dermis μs′ at 500 nm (1/mm)", precision=3)
    dermis_scattering_power: _prop("dermis_scattering_power", name="Dermis μs′ Power")
    match_colour: FloatVectorProperty(name="Match Colour", subtype="COLOR", size=3, min=0.0, max=1.0,
                                      default=(0.35, 0.24, 0.2),
                                      description="target total reflectance, linear in the scene's working space "
                                                  "(use the eyedropper on a reference image)")
    match_free: EnumProperty(name="Fit", items=FREE_ITEMS, options={"ENUM_FLAG"},
                             default={"melanin", "hemoglobin", "epidermis_mm"},
                             description="parameters Match Colour may change (the rest stay)")
    match_delta_e: FloatProperty(name="Match ΔE2000", default=-1.0, options={"HIDDEN"})
    shot_plan: StringProperty(name="This Shot", default="", options={"HIDDEN"},
                              description="the last Plan This Shot readout")
    roughness: FloatProperty(name="Roughness", description="the skin surface's roughness: its highlight, and how much "
                             "light it lets into and out of the skin (part of the bake)", default=DEFAULT_ROUGHNESS,
                             min=0.0, max=1.0, subtype="FACTOR", update=_on_change)
    tolerance: FloatProperty(name="Fit Tolerance", description="target max CDF error of the fit (fraction)",
                             default=0.03, min=0.001, max=1.0)
    max_lobes: IntProperty(name="Max Lobes", default=1, min=1, max=4,
                           description="random-walk lobes at most (more only where the error demands)")
    footprint_mm: FloatProperty(name="Pixel Footprint", default=0.0, min=0.0, max=1e6, unit="NONE",
                                description="mm of skin per pixel of the shot the fit is for: it ignores what lies "
                                            "inside half a pixel (0: fit the whole profile; Plan This Shot with "
                                            "Apply sets it)", update=_on_change)
    model: EnumProperty(name="Model", items=[("transport", "Transport", "radiative transfer per spatial frequency; "
                                              "best measured"),
                                             ("pbd-ad", "Beam Diffusion + exact totals", ""),
                                             ("multipole-ad", "Multipole + exact totals", ""),
                                             ("multipole", "Multipole", "Donner & Jensen 2005, fastest")],
                        default="transport")
    method: EnumProperty(name="Method", items=[("AUTO", "Best Fit", ""), ("RANDOM_WALK", "Random Walk", ""),
                                               ("RANDOM_WALK_SKIN", "Random Walk (Skin)", "")], default="AUTO")
    target_version: EnumProperty(name="Blender Semantics", items=VERSIONS, default="AUTO")
    engine: EnumProperty(name="Render Engines",
                         items=[("BOTH", "Cycles + EEVEE", "one material right in both: the group's Shader output "
                                 "(Cycles lobes) and its EEVEE output (a lobe fitted to EEVEE's screen-space blur, "
                                 "on a Material Output that targets EEVEE)"),
                                ("CYCLES", "Cycles", "fit Cycles' random walk only"),
                                ("EEVEE", "EEVEE", "fit EEVEE's screen-space subsurface only")],
                         default="BOTH", update=_on_change)
    use_scene_units: BoolProperty(name="Use Scene Units", default=True,
                                  description="mm per unit from the scene's unit scale")
    mm_per_unit: FloatProperty(name="mm per Unit", default=1000.0, min=1e-6, max=1e9,
                               description="millimetres per scene unit, for models not at real scale")
    live_update: BoolProperty(name="Live Update", default=True)
    bake_json: StringProperty(name="Bake", default="", options={"HIDDEN"})
    bake_hash: StringProperty(default="", options={"HIDDEN"})
    last_error: StringProperty(default="", options={"HIDDEN"})
    swatch: FloatVectorProperty(name="Total Reflectance", subtype="COLOR", size=3, min=0, max=1,
                                default=(0.5, 0.5, 0.5))

    def to_params(self) -> SkinParameters:
        return skin_parameters(self)


CLASSES = (MLS_SkinSettings,)


def register() -> None:
    from ..physics import halfspace_table
    from .material_bake import user_cache_dir

    bpy.types.Material.multilayer_skin = bpy.props.PointerProperty(type=MLS_SkinSettings)
    halfspace_table.set_cache_dir(user_cache_dir())  # the physics' tables in the extension's user directory


def unregister() -> None:
    from ..physics import halfspace_table

    halfspace_table.set_cache_dir(None)
    del bpy.types.Material.multilayer_skin
