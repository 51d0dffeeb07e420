"""Bake a layered profile into Principled subsurface values (Base Color, Radius, …) for a Blender version.

physics (target profile, RGB, mm) → :mod:`.fit` against the measured Cycles response
(:mod:`.cycles_model`) → values per lobe, converted to the Blender version's semantics; and, for EEVEE,
:mod:`.eevee_fit` against the measured EEVEE response (:mod:`.eevee_model`) → one lobe.
Nothing here imports bpy; :mod:`nodes.skin_group` writes the result into a node group.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace

import numpy as np

from ..errors import InputError
from ..physics.models import BEST_MODEL, DEFAULT_TOLERANCE, usable_model
from ..physics.profile import Profile, compute_profile
from ..skin.colour_pipeline import rgb_weights
from ..skin.spectral_profile import ColourSettings, skin_profile, to_rgb_profile
from .cycles_model import METHODS, calibration, calibration_for, semantics, to_version
from .eevee_fit import EeveeFit, fit_eevee
from .eevee_model import response_for
from .fit import FitResult, comparison_radii, fit_lobes, profile_cdf

DEFAULT_FIT_TOLERANCE = 0.03
DEFAULT_MAX_LOBES = 3
#: Radii (mm) of the fine grid the target CDF is integrated on.
FINE_RADII = 480
#: Render engines a bake can target; ``both`` writes one material that is right in each (the add-on's default).
ENGINES = ("cycles", "eevee", "both")


@dataclass
class BakeResult:
    blender_version: str
    method: str
    lobes: list[dict]
    cycles_R_total: list[float]
    target_R_total: list[float]
    fit_error: list[dict]
    warnings: list[str]
    model: str
    semantics: str
    n_lobes: int
    timing_ms: float
    fit: FitResult | None = field(default=None, repr=False)
    target: Profile | None = field(default=None, repr=False)
    #: [first, last] radius (mm) at which the fit compared CDFs (over all channels)
    fit_radial_range_mm: list[float] = field(default_factory=list)
    #: mm of skin per pixel the fit was restricted to (None: the whole profile)
    footprint_mm: float | None = None
    #: the Blender whose measured Cycles response the fit used
    calibration_measured_in: str = ""
    #: share of a normal beam the skin's rough dielectric surface lets in (1 − its directional albedo), per channel
    light_entering: list[float] = field(default_factory=list)
    #: the surface the expectation counts: {"ior", "roughness", "specular_albedo", "counted"}
    surface: dict = field(default_factory=dict)
    #: which engines the bake targets (:data:`ENGINES`)
    engine: str = "cycles"
    #: the EEVEE lobe and its fit (see :func:`eevee_part`), where ``engine`` includes EEVEE
    eevee: dict | None = None
    eevee_fit: EeveeFit | None = field(default=None, repr=False)

    def eevee_edges(self, x_mm) -> tuple[np.ndarray, np.ndarray]:
        """(what the EEVEE lobe renders, the target) across a straight shadow edge at ``x_mm`` (3, nx), per unit
        incident irradiance with the specular layer's share taken: the EEVEE table's edge of the lobe scaled to
        ``eevee_R_total``, and the target profile's edge × the light entering (:mod:`addon.physics.edge_response`)."""
        from ..physics.edge_response import edge_exitance

        if self.eevee is None or self.eevee_fit is None or self.target is None:
            raise InputError("this bake has no EEVEE lobe (engine cycles)", where="bake")
        lobe = self.eevee["lobes"][0]
        scale = np.array(self.eevee["eevee_R_total"]) / self.eevee_fit.total
        claim = response_for(self.blender_version)[0].edge(lobe["base_color"], lobe["radius_mm"], x_mm)
        t = self.target
        target = edge_exitance(t.r_mm, t.R, t.R_total, np.asarray(x_mm, float)) * np.array(self.light_entering)[:, None]
        return claim * scale[:, None], target

    def to_json(self) -> dict:
        out = {"engine": self.engine}
        if self.eevee is not None:
            out["eevee"] = self.eevee
        if self.engine == "eevee":  # no Cycles lobes: only what describes the target and the EEVEE lobe
            return {**out, "blender_version": self.blender_version, "target_R_total": self.target_R_total,
                    "warnings": self.warnings, "model": self.model, "footprint_mm": self.footprint_mm,
                    "light_entering": self.light_entering, "surface": self.surface, "timing_ms": self.timing_ms,
                    "lobes": []}
        return {**out,
            "blender_version": self.blender_version,
            "method": self.method,
            "lobes": self.lobes,
            "cycles_R_total": self.cycles_R_total,
            "target_R_total": self.target_R_total,
            "fit_error": self.fit_error,
            "warnings": self.warnings,
            "model": self.model,
            "semantics": self.semantics,
            "n_lobes": self.n_lobes,
            "fit_radial_range_mm": self.fit_radial_range_mm,
            "footprint_mm": self.footprint_mm,
            "calibration_measured_in": self.calibration_measured_in,
            "light_entering": self.light_entering,
            "surface": self.surface,
            "timing_ms": self.timing_ms,
        }


def rgb_target(source, kind: str, model: str = BEST_MODEL, settings: ColourSettings | None = None,
               combine: str = "aware", profile_tolerance: float = DEFAULT_TOLERANCE,
               roughness: float | None = None) -> tuple[Profile, list[str]]:
    """The RGB target profile on a fine radial grid (:data:`FINE_RADII` default radii: one solve), plus notes about
    model fallbacks. ``roughness``: the surface the light leaves through (a stack's own where None)."""
    notes = []
    settings = settings or ColourSettings()
    if kind == "stack":
        if roughness is not None:
            source = replace(source, roughness=roughness)
        model, note = usable_model(source, model)
        if note:
            notes.append(note)

    if kind == "skin":
        return skin_profile(source, settings=settings, model=model, combine=combine, tolerance=profile_tolerance,
                            n_radii=FINE_RADII, roughness=roughness or 0.0)[0], notes
    if source.wavelengths_nm is None and source.n_channels != 3:
        raise InputError(f"baking needs 3 channels (R, G, B) or wavelengths_nm, got {source.n_channels}",
                         where="--stack")
    prof = compute_profile(source, model=model, combine=combine, tolerance=profile_tolerance, n_radii=FINE_RADII)
    if source.wavelengths_nm is not None:
        prof = to_rgb_profile(prof, rgb_weights(np.array(source.wavelengths_nm), settings.illuminant,
                                                settings.working_space))
    return prof, notes


def search_lobes(target: Profile, method: str | None = None, max_lobes: int = DEFAULT_MAX_LOBES,
                 tolerance: float = DEFAULT_FIT_TOLERANCE, min_lobes: int = 1, footprint_mm: float | None = None,
                 cal: dict | None = None, scale: float = 1.0) -> tuple[str, FitResult, float, np.ndarray]:
    """The lobe search of a bake on an RGB target: (method, fit, worst CDF error, comparison radii (3, P) mm),
    against the response table ``cal`` (default: the one measured in Blender 5.0).

    Each method gets 1 … ``max_lobes`` lobes until the fit is within ``tolerance`` or another lobe no longer pays,
    all methods at n lobes before any at n + 1; once any fit is within ``tolerance`` no method gets more lobes
    (a lobe costs render time).
    ``footprint_mm`` (mm of skin per pixel): the fit compares CDFs from half a pixel outward only, since what lies
    inside is averaged by the pixel (its energy still counts, through C at the first radius). ``scale`` multiplies
    the target into the table's units (:func:`surface_shares`); the fit errors are relative and do not change.
    """
    totals = target.R_total * scale
    cdf = profile_cdf(target) * scale
    radii = comparison_radii(target.r_mm, cdf, totals, 0.5 * footprint_mm if footprint_mm else 0.0)
    tc = np.array([np.interp(radii[c], target.r_mm, cdf[c]) for c in range(3)])
    cal = cal or calibration()
    methods = [method] if method else list(METHODS)
    first = max(1, min(min_lobes, max_lobes))
    best, previous = None, dict.fromkeys(methods)
    for n in range(first, max_lobes + 1):  # every method at n lobes before any gets n + 1
        if n > first and best[2] <= tolerance:
            break  # a fit with fewer lobes is already within tolerance: more would only cost render time
        for m in list(methods):
            fit = fit_lobes(cal[m], totals, radii, tc, n)
            score = float(fit.max_cdf_error.max())
            if best is None or score < best[2] - 1e-4:
                best = (m, fit, score)
            if score <= tolerance or (previous[m] is not None and score > 0.9 * previous[m]):
                methods.remove(m)  # within tolerance, or another lobe no longer pays (the near-field cusp is shared)
            previous[m] = score
        if not methods:
            break
    return (*best, radii)


def surface_shares(meta: dict, ior: float, roughness: float) -> tuple[float, float, float]:
    """How the skin's specular surface is counted: (light entering, fit scale, render scale).

    The physically right subsurface light of a normal beam seen along the normal is the target (per unit flux
    entering the skin, the exit through the surface included) × the light entering, 1 − E(μ = 1) with E the
    directional albedo of the rough dielectric surface (:func:`addon.physics.fresnel.rough_dielectric_reflectance`).
    Cycles counts the surface once, where the camera ray meets it (the Principled layering weight, 1 − its own E);
    for a normal beam and view that is the same share by reciprocity. The table (``meta``) was measured with the
    specular layer on at its own IOR and roughness, so the fit targets ``target × fit scale`` (the table's
    units), and the table's totals become what the group renders at ``ior`` and ``roughness`` through the render
    scale (1 − E) / (1 − E_table). A table measured without the layer (``specular_ior_level`` absent or 0) has
    E_table = 0.
    """
    from ..physics.fresnel import rough_dielectric_reflectance

    entering = 1.0 - rough_dielectric_reflectance(ior, roughness)
    e_table = 0.0
    if float(meta.get("specular_ior_level", 0.0)) > 0:
        e_table = rough_dielectric_reflectance(float(meta.get("ior", 1.4)), float(meta.get("roughness", 0.4)))
    return entering, 1.0 - e_table, entering / (1.0 - e_table)


def bake(source, kind: str, *, blender_version: str = "5.0", method: str | None = None,
         max_lobes: int = DEFAULT_MAX_LOBES, tolerance: float = DEFAULT_FIT_TOLERANCE, model: str = BEST_MODEL,
         settings: ColourSettings | None = None, min_lobes: int = 1, footprint_mm: float | None = None,
         profile_tolerance: float = DEFAULT_TOLERANCE, roughness: float = 0.4, engine: str = "cycles") -> BakeResult:
    """Fit Cycles lobes to ``source`` (a :class:`Stack` or :class:`SkinParameters`, per ``kind``), and with
    ``engine`` "eevee" or "both" an EEVEE lobe (:func:`eevee_part`); "eevee" alone fits no Cycles lobes.

    ``roughness``: the skin surface's (the group's Roughness input). ``cycles_R_total`` is what the group renders
    with its specular layer on, per unit incident flux of a normal beam seen along the normal: target × light
    entering (:func:`surface_shares`) wherever the target is reachable.

    ``method=None`` tries both random-walk methods and keeps the better fit. ``min_lobes`` = ``max_lobes``
    fixes the lobe count (used by the map lookups, whose samples must match the preset's bake).
    ``footprint_mm``: fit only what pixels of that size resolve (:func:`search_lobes`). ``profile_tolerance``: the
    target profile's (``tolerance`` is the fit's).
    """
    t0 = time.perf_counter()
    sem = semantics(blender_version)
    if method is not None and method not in METHODS:
        raise InputError(f"unknown method {method!r}; choose from {', '.join(METHODS)}", where="--method")
    if not (isinstance(max_lobes, int) and 1 <= max_lobes <= 4):
        raise InputError(f"must be an integer in 1–4, got {max_lobes!r}", where="--max-lobes")
    if not (0 < tolerance <= 1):
        raise InputError(f"fit tolerance must be in (0, 1], got {tolerance!r}", where="--tolerance")
    if footprint_mm is not None and not (isinstance(footprint_mm, (int, float)) and 0 < footprint_mm < math.inf):
        raise InputError(f"must be finite mm per pixel > 0, got {footprint_mm!r}", where="--footprint-mm")
    if isinstance(roughness, bool) or not (isinstance(roughness, (int, float)) and 0.0 <= roughness <= 1.0):
        raise InputError(f"must be in 0–1, got {roughness!r}", where="--roughness")
    if engine not in ENGINES:
        raise InputError(f"unknown engine {engine!r}; choose from {', '.join(ENGINES)}", where="--engine")
    target, warnings = rgb_target(source, kind, model, settings, profile_tolerance=profile_tolerance,
                                  roughness=float(roughness))
    totals = target.R_total
    if np.any(totals <= 0):
        raise InputError("the target reflects no light in some channel; nothing to bake", where="bake")
    cal, native = calibration_for(sem)
    ior = float(source.eta if kind == "skin" else source.layers[0].eta)
    # one table file: its surface (IOR, roughness, specular level) is the same for both methods
    rough = float(roughness)
    entering, fit_scale, render_scale = surface_shares(cal[method or METHODS[0]].meta, ior, rough)
    eevee, efit = (eevee_part(target, sem.version, ior, rough, footprint_mm, warnings) if engine != "cycles"
                   else (None, None))
    if engine == "eevee":
        return BakeResult(f"{sem.version[0]}.{sem.version[1]}", "", [], [], [float(x) for x in totals], [],
                          warnings, model, sem.name, 0, (time.perf_counter() - t0) * 1e3, None, target, [],
                          footprint_mm, "", eevee["light_entering"], _surface(ior, rough, eevee["light_entering"][0]),
                          engine, eevee, efit)
    m, fit, score, radii = search_lobes(target, method, max_lobes, tolerance, min_lobes, footprint_mm, cal,
                                        fit_scale)
    if score > tolerance:
        warnings.append(f"fit error {score:.3f} exceeds the tolerance {tolerance:g} with up to {max_lobes} lobe(s)")
    for c, name in enumerate("RGB"):
        if not fit.reachable[c]:
            rng = cal[m].total
            warnings.append(f"channel {name}: target total {totals[c] * fit_scale:.4f} is outside what {m} can "
                            f"render ({rng.min():.3f}–{rng.max():.3f}); baked the nearest reachable value")
    warnings += list(sem.notes)
    if not native:
        warnings.append(f"no Cycles response measured for Blender {sem.version[0]}.{sem.version[1]}'s semantics: "
                        "values converted from the 4.2–5.1 table")
    lobes = []
    for lobe in fit.lobes:
        color, radius = (lobe.albedo, lobe.radius_mm) if native else to_version(m, lobe.albedo, lobe.radius_mm, sem)
        lobes.append({"weight": float(lobe.weight), "base_color": [float(x) for x in color],
                      "radius_mm": [float(x) for x in radius], "ior": ior, "anisotropy": 0.0})
    errors = [{"channel": "RGB"[c], "max_cdf_error": float(fit.max_cdf_error[c]),
               "total_error": float(fit.total_error[c])} for c in range(3)]
    surface = _surface(ior, rough, entering)
    return BakeResult(f"{sem.version[0]}.{sem.version[1]}", sem.enum_for(m), lobes,
                      [float(x) * render_scale for x in fit.cycles_total], [float(x) for x in totals], errors,
                      warnings, model, sem.name, len(lobes), (time.perf_counter() - t0) * 1e3, fit, target,
                      [float(radii.min()), float(radii.max())], footprint_mm,
                      str(cal[m].meta.get("blender_version", "?")), [entering] * 3, surface, engine, eevee, efit)


def _surface(ior: float, roughness: float, entering: float) -> dict:
    return {"ior": ior, "roughness": roughness, "specular_albedo": 1.0 - entering,
            "counted": "target (per unit flux entering) × light entering (1 − the rough surface's albedo at normal "
                       "incidence); the group's specular layer takes that share where the camera ray meets it"}


def eevee_part(target: Profile, version: tuple[int, int], ior: float, roughness: float,
               footprint_mm: float | None, warnings: list[str]) -> tuple[dict, EeveeFit]:
    """The EEVEE lobe of a bake: one Principled lobe fitted to ``target`` across a shadow edge against the EEVEE
    response measured in the newest Blender not newer than ``version`` (:func:`.eevee_model.response_for`).

    Returns the bake JSON's ``eevee`` object — ``lobes`` (one), ``eevee_R_total`` (what EEVEE renders lit, per unit
    incident flux, specular layer's share taken, like ``cycles_R_total``), ``fit_error`` (per channel
    ``max_edge_error``: the largest misplaced share of the channel's light across a shadow edge, and
    ``total_error``), ``fit_edge_range_mm``, ``calibration_measured_in``, ``light_entering`` — and the fit. Notes
    (unreachable totals, a table from another version, what EEVEE cannot follow) go to ``warnings``.
    """
    resp, exact = response_for(version)
    entering, fit_scale, render_scale = surface_shares(resp.meta, ior, roughness)
    totals = target.R_total * fit_scale
    efit = fit_eevee(resp, target.r_mm, target.R * fit_scale, totals, 0.5 * footprint_mm if footprint_mm else 0.0)
    measured_in = str(resp.meta.get("blender_version", "?"))
    if not exact:
        warnings.append(f"EEVEE: its response is not measured in Blender {version[0]}.{version[1]}; fitted against "
                        f"{measured_in}'s (README, Bake for EEVEE: 4.2's blur measured differently)")
    for c, name in enumerate("RGB"):
        if not efit.reachable[c]:
            warnings.append(f"EEVEE channel {name}: target total {totals[c]:.4f} is outside what EEVEE renders "
                            f"(up to {resp.total.max():.3f}); baked the nearest reachable value")
    warnings.append("EEVEE blurs in screen space: no blur where the largest Radius covers one pixel or less, "
                    "none across objects, and backlit thin parts need the material's Subsurface Translucency")
    part = {
        "lobes": [{"weight": 1.0, "base_color": [float(v) for v in efit.albedo],
                   "radius_mm": [float(v) for v in efit.radius_mm], "ior": ior, "anisotropy": 0.0}],
        "eevee_R_total": [float(v) * render_scale for v in efit.total],
        "fit_error": [{"channel": "RGB"[c], "max_edge_error": float(efit.max_edge_error[c]),
                       "total_error": float(efit.total_error[c])} for c in range(3)],
        "fit_edge_range_mm": [float(np.abs(efit.x_mm).min()), float(np.abs(efit.x_mm).max())],
        "calibration_measured_in": measured_in,
        "light_entering": [entering] * 3,
    }
    return part, efit
