"""Command-line interface: ``multilayer-skin <command> …`` (also ``python -m multilayer_skin``).

Every command validates its input first; bad input prints one line naming the
file/field and the reason to stderr and exits with status 2.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import sys
from typing import Callable, Sequence

import numpy as np

from .errors import InputError
from .skin.parameters import SKIN_FLAGS


def parse_floats(text: str, field: str) -> list[float]:
    """Comma-separated numbers, e.g. ``0,0.1,0.5``."""
    try:
        values = [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise InputError(f"expected comma-separated numbers, got {text!r}", where=field) from None
    if not values:
        raise InputError("expected at least one number", where=field)
    return values


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # argparse's own errors: one line, like every other refusal; exit 2
        print(f"{self.prog}: error: {message} (see {self.prog} --help)", file=sys.stderr)
        sys.exit(2)


def _check_finite(obj, path: str = "") -> None:
    """NaN must never reach the output; ±inf is allowed (semi-infinite thickness → JSON ``Infinity``)."""
    if isinstance(obj, float) and obj != obj:
        raise RuntimeError(f"internal error: NaN in output at {path or '/'}")
    if isinstance(obj, dict):
        for k, v in obj.items():
            _check_finite(v, f"{path}/{k}")
    elif isinstance(obj, (list, tuple)):
        for i, v in enumerate(obj):
            _check_finite(v, f"{path}/{i}")


def _emit(payload, as_json: bool, text: Callable[[], str]) -> None:
    if as_json:
        _check_finite(payload)
        json.dump(payload, sys.stdout)
        sys.stdout.write("\n")
    else:
        sys.stdout.write(text())


# --------------------------------------------------------------------------- shared options


def add_skin_options(p: argparse.ArgumentParser, *, preset: bool = True) -> None:
    """Skin parameters (each overrides the preset's value) and, optionally, --preset."""
    from .skin.parameters import PARAMETER_RANGES, SkinParameters

    g = p.add_argument_group("skin parameters (Donner & Jensen 2006 two-layer model)")
    if preset:
        g.add_argument("--preset", metavar="NAME", help="preset name (see `multilayer-skin presets`)")
    defaults = SkinParameters()
    for key, flag in SKIN_FLAGS.items():
        lo, hi, unit, text = PARAMETER_RANGES[key]
        g.add_argument(flag, dest=key, type=float, default=None, metavar="X",
                       help=f"{text}; {lo:g}–{hi:g} {unit} (default {getattr(defaults, key):g})")


def add_colour_options(p: argparse.ArgumentParser) -> None:
    from .skin.colour_pipeline import WORKING_SPACES
    from .skin.spectral_profile import DEFAULT_STEP_NM

    g = p.add_argument_group("colour")
    g.add_argument("--spectral-step", type=float, default=DEFAULT_STEP_NM, metavar="NM",
                   help=f"spectral sampling step over 380–780 nm (default {DEFAULT_STEP_NM:g}: ΔE2000 < 0.5 vs 1 nm)")
    g.add_argument("--rgb-shortcut", action="store_true", help="evaluate 3 wavelengths and use them as R, G, B")
    g.add_argument("--illuminant", default="D65", help="CIE illuminant (default D65)")
    g.add_argument("--working-space", default="Linear Rec.709", help=f"RGB working space: {', '.join(WORKING_SPACES)}")


def skin_requested(args) -> bool:
    return any(getattr(args, k, None) is not None for k in SKIN_FLAGS)


def resolve_source(args):
    """('stack', Stack) or ('skin', SkinParameters, Preset|None) from --stack / --preset / skin flags."""
    from .physics.stackfile import load_stack
    from .skin.parameters import SkinParameters
    from .skin.presets import load_library

    overrides = {k: getattr(args, k, None) for k in SKIN_FLAGS}
    if getattr(args, "stack", None):
        if getattr(args, "preset", None) or skin_requested(args):
            raise InputError("give --stack, or --preset/skin parameters, not both", where=args.command)
        return "stack", load_stack(args.stack), None
    preset = None
    if getattr(args, "preset", None):
        lib = load_library()
        for note in lib.notices:
            print(f"notice: {note}", file=sys.stderr)
        preset = lib.get(args.preset)
        if preset.kind == "stack":
            if skin_requested(args):
                raise InputError(f"preset '{preset.name}' is an explicit stack; skin parameters do not apply",
                                 where="--preset")
            return "stack", preset.stack, preset
        return "skin", preset.skin.replace(**overrides), preset
    return "skin", SkinParameters().replace(**overrides), None


ROUGHNESS_HELP = ("the skin surface's GGX roughness (Blender's Roughness, 0–1): what it lets out of the skin and, "
                  "for a bake, in (the preset's, else 0.4 for skin and the stack's own for a stack)")


def add_roughness_option(p) -> None:
    p.add_argument("--roughness", type=float, default=None, help=ROUGHNESS_HELP)


def surface_roughness(args, preset, kind: str = "skin") -> float | None:
    """--roughness, else the preset's surface (a skin preset's default one included), else the skin default (None
    for a stack: its own)."""
    from .skin.presets import DEFAULT_ROUGHNESS

    r = getattr(args, "roughness", None)
    if r is None and preset is not None and (preset.kind == "skin" or "roughness" in preset.surface):
        r = preset.roughness
    if r is None:
        return DEFAULT_ROUGHNESS if kind == "skin" else None
    if isinstance(r, bool) or not (math.isfinite(r) and 0.0 <= r <= 1.0):
        raise InputError(f"must be in 0–1, got {r!r}", where="--roughness")
    return float(r)


def colour_settings(args):
    from .skin.colour_pipeline import illuminant_name, working_space_name
    from .skin.spectral_profile import ColourSettings

    return ColourSettings(args.spectral_step, illuminant_name(args.illuminant), working_space_name(args.working_space),
                          args.rgb_shortcut)


# --------------------------------------------------------------------------- profile
def _add_profile(sub) -> None:
    from .physics.models import BEST_MODEL

    p = sub.add_parser("profile", help="radial reflectance/transmittance profile of a stack, preset or skin")
    p.add_argument("--stack", metavar="FILE.toml", help="stack file (see README, stack files)")
    add_skin_options(p)
    add_colour_options(p)
    p.add_argument("--r-mm", metavar="R0,R1,…", help="radii in mm (default: 128 radii chosen by tolerance)")
    p.add_argument("--model", default=BEST_MODEL,
                   help=f"{BEST_MODEL} (default: the best measured, see README) | multipole (the classic, fastest) | "
                        "dipole | multipole-ad | pbd | pbd-ad")
    p.add_argument("--combine", default="aware", help="aware (default) | symmetric")
    p.add_argument("--tolerance", type=float, default=1e-4,
                   help="relative error target of the k-grid and the radial extent (1e-4); with transport it also "
                        "picks the directions of the profile's shape (4x6 from 1e-5, 6x8 from 1e-7, else 8x10) and "
                        "of the azimuth-averaged solve that gives the totals (24, 32, 48), whose error estimate "
                        "the JSON's grid.angular_error_estimate gives")
    add_roughness_option(p)
    p.add_argument("--spectral", action="store_true", help="with skin parameters: add the per-wavelength profiles")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=_cmd_profile)


def _profile_table(prof) -> str:
    lines = [f"model {prof.model}, combine {prof.combine}, {prof.timing_ms:.1f} ms"]
    lines += [f"warning: {w}" for w in prof.warnings]
    head = "".join(f"{c:>12}" for c in prof.channels)
    lines.append(f"{'':>14}{head}")
    lines.append(f"{'R_total':>14}" + "".join(f"{v:12.5f}" for v in prof.R_total))
    lines.append(f"{'T_total':>14}" + "".join(f"{v:12.5f}" for v in prof.T_total))
    lines.append(f"{'r (mm)':>14}  R(r) in 1/mm²")
    n = prof.r_mm.size
    idx = range(n) if n <= 24 else sorted(set(np.linspace(0, n - 1, 24).astype(int)))
    for i in idx:
        lines.append(f"{prof.r_mm[i]:14.5g}" + "".join(f"{prof.R[c, i]:12.4e}" for c in range(len(prof.channels))))
    return "\n".join(lines) + "\n"


def _cmd_profile(args) -> int:
    import time

    from .physics.profile import compute_profile
    from .skin.spectral_profile import skin_profile

    t0 = time.perf_counter()
    kind, source, preset = resolve_source(args)
    r = parse_floats(args.r_mm, "--r-mm") if args.r_mm else None
    roughness = surface_roughness(args, preset, kind)
    if kind == "stack":
        if args.spectral:
            raise InputError("--spectral applies to skin parameters, not explicit stacks", where="--spectral")
        if roughness is not None:
            source = dataclasses.replace(source, roughness=roughness)
        prof = compute_profile(source, r, model=args.model, combine=args.combine, tolerance=args.tolerance)
        payload = prof.to_json()
    else:
        settings = colour_settings(args)
        prof, spectral = skin_profile(source, r, settings=settings, model=args.model, combine=args.combine,
                                      tolerance=args.tolerance, roughness=roughness)
        prof.timing_ms = (time.perf_counter() - t0) * 1e3
        payload = prof.to_json()
        payload["skin"] = source.to_dict()
        payload["working_space"] = settings.working_space
        payload["illuminant"] = settings.illuminant
        if args.spectral:
            payload["spectral"] = {"wavelengths_nm": settings.wavelengths().tolist(), **{
                k: spectral.to_json()[k] for k in ("R", "T", "R_total", "T_total", "T_collimated")}}
    if preset is not None:
        payload["preset"] = preset.name
    payload["roughness"] = source.roughness if kind == "stack" else roughness
    if args.model == "transport":
        from .physics.transport import angular_error_estimate
        from .skin.parameters import skin_stack

        stack = source if kind == "stack" else skin_stack(source, settings.wavelengths(), roughness=roughness)
        payload["grid"]["angular_error_estimate"] = angular_error_estimate(stack, args.tolerance)
    _emit(payload, args.json, lambda: _profile_table(prof))
    return 0


# --------------------------------------------------------------------------- coefficients
def _add_coefficients(sub) -> None:
    p = sub.add_parser("coefficients", help="per-layer σa, σs′ per wavelength for skin parameters")
    add_skin_options(p)
    p.add_argument("--wavelengths-nm", metavar="L0,L1,…", help="wavelengths in nm (default 380–780 at 20 nm)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=_cmd_coefficients)


def _cmd_coefficients(args) -> int:
    from .skin.colour_pipeline import sample_wavelengths
    from .skin.parameters import skin_stack
    from .skin.spectral_profile import DEFAULT_STEP_NM

    kind, params, _ = resolve_source(args)
    if kind != "skin":
        raise InputError("coefficients need skin parameters or a skin preset", where="--preset")
    lam = np.array(parse_floats(args.wavelengths_nm, "--wavelengths-nm")) if args.wavelengths_nm else sample_wavelengths(
        DEFAULT_STEP_NM)
    try:
        stack = skin_stack(params, lam)
    except ValueError as exc:
        raise InputError(str(exc), where="--wavelengths-nm") from None
    layers = [{"name": L.name, "thickness_mm": L.thickness_mm, "eta": L.eta, "sigma_a": L.sigma_a.tolist(),
               "sigma_s_reduced": L.sigma_s_reduced.tolist()} for L in stack.layers]
    payload = {"wavelengths_nm": lam.tolist(), "layers": layers, "outside_eta": stack.outside_eta,
               "below_eta": stack.below_eta, "skin": params.to_dict()}

    def table() -> str:
        out = [f"{'nm':>8}" + "".join(f"{L['name'] + ' ' + q:>22}" for L in layers for q in ("σa", "σs′"))]
        for i, w in enumerate(lam):
            out.append(f"{w:8.1f}" + "".join(f"{L[k][i]:22.5g}" for L in layers for k in ("sigma_a", "sigma_s_reduced")))
        return "\n".join(out) + "\n"

    _emit(payload, args.json, table)
    return 0


# --------------------------------------------------------------------------- presets
def _add_presets(sub) -> None:
    p = sub.add_parser("presets", help="list the preset library (built-in and user presets)")
    add_colour_options(p)
    p.add_argument("--json", action="store_true", help="print a JSON list")
    p.set_defaults(func=_cmd_presets)


def _cmd_presets(args) -> int:
    from .skin.anchors import delta_e_lab, get_anchor, ita_class, ita_degrees, skin_lab
    from .skin.presets import load_library
    from .skin.spectral_profile import skin_total_rgb, stack_total_rgb

    settings = colour_settings(args)
    lib = load_library()
    for note in lib.notices:
        print(f"notice: {note}", file=sys.stderr)
    rows = []
    for p in lib.presets.values():
        rgb = skin_total_rgb(p.skin, settings, roughness=p.roughness) if p.kind == "skin" \
            else stack_total_rgb(p.stack, settings)
        row = {"name": p.name, "kind": p.kind, "label": p.label, "description": p.description,
               "rgb": [float(x) for x in rgb], "origin": p.origin, "source": p.source}
        if p.anchor:  # the measured colour it represents, and how far it is from it
            anchor = get_anchor(p.anchor)
            lab = skin_lab(p.skin, anchor, roughness=p.roughness)
            row.update(anchor=p.anchor, anchor_lab=list(anchor.lab), lab=[float(x) for x in lab],
                       ita=ita_degrees(lab[0], lab[2]), ita_class=ita_class(ita_degrees(lab[0], lab[2])),
                       delta_e_anchor=delta_e_lab(lab, anchor.lab))
        rows.append(row)

    def table() -> str:
        out = [f"{'name':<18}{'kind':<7}{'R':>7}{'G':>7}{'B':>7}  description"]
        out += [f"{r['name']:<18}{r['kind']:<7}" + "".join(f"{v:7.3f}" for v in r["rgb"]) + f"  {r['description']}"
                + (" [user]" if r["origin"] == "user" else "") for r in rows]
        return "\n".join(out) + "\n"

    _emit(rows, args.json, table)
    return 0


# --------------------------------------------------------------------------- bake
def _add_bake(sub) -> None:
    from .bake.bake import DEFAULT_FIT_TOLERANCE, DEFAULT_MAX_LOBES
    from .physics.models import BEST_MODEL

    p = sub.add_parser("bake", help="fit Principled subsurface values (Base Color, Radius) for Cycles and EEVEE to "
                                    "a layered profile")
    p.add_argument("--stack", metavar="FILE.toml", help="stack file (3 RGB channels, or wavelengths_nm)")
    add_skin_options(p)
    add_colour_options(p)
    p.add_argument("--blender-version", default="5.0", metavar="X.Y", help="Blender whose semantics to write (5.0)")
    p.add_argument("--method", help="RANDOM_WALK | RANDOM_WALK_SKIN (default: whichever fits better)")
    p.add_argument("--max-lobes", type=int, default=DEFAULT_MAX_LOBES, help=f"lobes at most ({DEFAULT_MAX_LOBES})")
    p.add_argument("--tolerance", type=float, default=DEFAULT_FIT_TOLERANCE,
                   help=f"target max CDF error, fraction of the channel's energy ({DEFAULT_FIT_TOLERANCE:g})")
    p.add_argument("--model", default=None, help=f"target profile model ({BEST_MODEL}; with --footprint-mm, the plan's)")
    p.add_argument("--footprint-mm", type=float, metavar="X", help="mm of skin per pixel of the shot: bake the "
                                                                     "cheapest setting within --budget-de there")
    p.add_argument("--budget-de", type=float, default=1.0, help="ΔE2000 budget of --footprint-mm (1.0)")
    add_roughness_option(p)
    p.add_argument("--engine", default="both", help="cycles | eevee | both (default: one material right in each)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=_cmd_bake)


def _cmd_bake(args) -> int:
    from .bake.bake import bake
    from .physics.models import BEST_MODEL

    kind, source, preset = resolve_source(args)
    settings = colour_settings(args)
    plan, model = None, args.model or BEST_MODEL
    if args.footprint_mm is not None:
        from .skin.spectral_profile import ColourSettings
        from .studies.shot_budget import plan_skin

        if kind != "skin":
            raise InputError("a footprint plan needs skin parameters, not a stack", where="--footprint-mm")
        if args.model:
            raise InputError("give --model or --footprint-mm (which chooses the model), not both", where="--model")
        plan = plan_skin(source, (args.footprint_mm, args.footprint_mm), args.budget_de, settings,
                         roughness=surface_roughness(args, preset))
        model = plan["model"] if plan["model"] != "brdf" else "multipole"  # a bake writes lobes either way
        settings = ColourSettings(plan["spectral_step_nm"], settings.illuminant, settings.working_space)
    extra = {"profile_tolerance": plan["tolerance"]} if plan is not None and plan["tolerance"] else {}
    roughness = surface_roughness(args, preset)  # a stack, too, is baked under the group's surface
    res = bake(source, kind, blender_version=args.blender_version, method=args.method, max_lobes=args.max_lobes,
               tolerance=args.tolerance, model=model, settings=settings, footprint_mm=args.footprint_mm,
               roughness=roughness, engine=args.engine, **extra)
    payload = res.to_json()
    if preset is not None:
        payload["preset"] = preset.name
    if plan is not None:
        payload["plan"] = plan
        if plan["model"] == "brdf":
            payload["warnings"] = list(payload.get("warnings", [])) + [
                f"at {args.footprint_mm:g} mm/px the SSS blur is below what the pixels resolve (BRDF only is within "
                f"ΔE {plan['predicted_delta_e']:.2f}); baked with the cheapest SSS model"]

    def table() -> str:
        out = [f"Blender {res.blender_version} ({res.semantics}), {res.method or 'no Cycles lobes'}, "
               f"{res.n_lobes} lobe(s), target model {res.model}, {res.timing_ms:.0f} ms"]
        for i, lobe in enumerate(res.lobes):
            out.append(f"lobe {i + 1}: weight {lobe['weight']:.3f}  Base Color "
                       + " ".join(f"{x:.4f}" for x in lobe["base_color"]) + "  Radius (mm) "
                       + " ".join(f"{x:.4g}" for x in lobe["radius_mm"]) + f"  IOR {lobe['ior']:g}")
        for e, t, c in zip(res.fit_error, res.target_R_total, res.cycles_R_total):
            out.append(f"  {e['channel']}: target total {t:.4f} per entering flux, Cycles renders {c:.4f} "
                       f"(light entering {res.light_entering[0]:.4f}), max CDF error {e['max_cdf_error']:.3f}")
        if res.eevee is not None:
            lobe = res.eevee["lobes"][0]
            out.append("EEVEE lobe: Base Color " + " ".join(f"{x:.4f}" for x in lobe["base_color"])
                       + "  Radius (mm) " + " ".join(f"{x:.4g}" for x in lobe["radius_mm"])
                       + f"  (table measured in {res.eevee['calibration_measured_in']})")
            for e, t, c in zip(res.eevee["fit_error"], res.target_R_total, res.eevee["eevee_R_total"]):
                out.append(f"  {e['channel']}: target total {t:.4f} per entering flux, EEVEE renders {c:.4f}, "
                           f"max edge error {e['max_edge_error']:.3f}")
        out += [f"warning: {w}" for w in res.warnings]
        return "\n".join(out) + "\n"

    _emit(payload, args.json, table)
    return 0


# --------------------------------------------------------------------------- render
def _add_render(sub) -> None:
    p = sub.add_parser("render", help="headless comparison renders (BRDF, dipole, multipole, reference, default)")
    add_skin_options(p)
    p.add_argument("--out", default="renders", metavar="DIR", help="output folder (default renders/)")
    p.add_argument("--models", help="comma-separated, from brdf,dipole,multipole,reference,default (the default "
                                          "set) and eevee (the product's bake rendered in EEVEE)")
    p.add_argument("--resolution", type=int, nargs=2, metavar=("W", "H"))
    p.add_argument("--samples", type=int)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--quality", default="draft", help="draft (default, ≤ 2 min) | final")
    p.add_argument("--scene", metavar="FILE.blend", help="render your own scene instead of the default")
    p.add_argument("--object", metavar="NAME", help="with --scene: the skin object")
    p.add_argument("--working-space", default="Linear Rec.709")
    p.add_argument("--roughness", type=float, default=None,
                   help="surface specular roughness of every model (the preset's, else 0.4)")
    p.add_argument("--bake-model", default=None, metavar="MODEL",
                   help="profile model of the product's bake (default transport)")
    p.add_argument("--no-edge", dest="edge", action="store_false",
                   help="skip the shadow-edge anchor (edge.png, metrics 'edge')")
    p.add_argument("--json", action="store_true", help="print the metrics")
    p.set_defaults(func=_cmd_render)


def _cmd_render(args) -> int:
    from .blender.render_job import parse_models, run
    from .skin.colour_pipeline import working_space_name

    models = parse_models(args.models)
    kind, params, preset = resolve_source(args)
    if kind != "skin":
        raise InputError("render needs skin parameters or a skin preset", where="--preset")
    # run() validates the rest and creates --out only when every input is valid
    roughness = surface_roughness(args, preset)
    metrics = run(params, preset.name if preset else None, args.out, models, args.resolution, args.samples,
                  args.seed, args.quality, args.scene, args.object, working_space_name(args.working_space),
                  roughness=roughness, bake_model=args.bake_model, edge=args.edge)

    def table() -> str:
        out = [f"wrote {args.out}/ (contact_sheet.png, metrics.json, report.md) in {metrics['total_s']} s"]
        for m, d in metrics["models"].items():
            de = f"ΔE2000 mean {d['delta_e_mean']:.2f}, p95 {d['delta_e_p95']:.2f}" if "delta_e_mean" in d else ""
            out.append(f"  {d['label']:<42} {d['render_s']:6.1f} s  {de}")
        for d in metrics.get("edge", {}).get("models", {}).values():
            out.append(f"  edge: {d['label']:<36} max difference " + "/".join(f"{100 * v:.1f}" for v in
                                                                            d["max_difference"]) + " % of lit")
        return "\n".join(out) + "\n"

    _emit(metrics, args.json, table)
    return 0


# --------------------------------------------------------------------------- reference
def _add_reference(sub) -> None:
    p = sub.add_parser("reference", help="layered Monte Carlo reference (MCML physics) of a stack")
    p.add_argument("--stack", metavar="FILE.toml", help="stack file")
    add_skin_options(p)
    p.add_argument("--wavelengths-nm", metavar="L0,L1,…", help="skin sources: wavelengths (default 450,550,650)")
    p.add_argument("--photons", type=int, required=True, help="photons per channel")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--batches", type=int, default=16, help="independent batches for the standard errors")
    p.add_argument("--r-mm", metavar="R0,R1,…", help="bin centres in mm (default: 48 radii chosen like `profile`)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=_cmd_reference)


def reference_stack(args):
    """The stack a reference/bench command runs on (skin sources at a few wavelengths)."""
    from .skin.parameters import skin_stack

    kind, source, _ = resolve_source(args)
    if kind == "stack":
        return source
    lam = parse_floats(args.wavelengths_nm, "--wavelengths-nm") if args.wavelengths_nm else [450.0, 550.0, 650.0]
    return skin_stack(source, lam)


def default_reference_radii(stack) -> np.ndarray:
    from .physics.profile import compute_profile

    r = compute_profile(stack).r_mm
    return r[np.unique(np.linspace(0, r.size - 1, 48).astype(int))]


def _cmd_reference(args) -> int:
    from .physics.montecarlo import simulate_stack

    stack = reference_stack(args)
    if args.batches < 2:
        raise InputError("needs at least 2 batches", where="--batches")
    r = np.array(parse_floats(args.r_mm, "--r-mm")) if args.r_mm else default_reference_radii(stack)
    ref = simulate_stack(stack, args.photons, r, seed=args.seed, batches=args.batches)
    payload = ref.to_json()

    def table() -> str:
        out = [f"Monte Carlo, {ref.photons} photons per channel, seed {ref.seed}, {ref.timing_ms / 1e3:.1f} s"]
        out += [f"note: {n}" for n in ref.notes]
        out.append(f"specular reflection {ref.R_specular:.5f} (not included below; per entering flux)")
        out.append(f"{'':>14}" + "".join(f"{c:>22}" for c in ref.channels))
        out.append(f"{'R_total':>14}" + "".join(f"{v:12.5f} ± {e:7.5f}" for v, e in zip(ref.R_total, ref.R_total_se)))
        out.append(f"{'T_total':>14}" + "".join(f"{v:12.5f} ± {e:7.5f}" for v, e in zip(ref.T_total, ref.T_total_se)))
        for i in range(ref.r_mm.size):
            out.append(f"{ref.r_mm[i]:14.5g}" + "".join(f"{ref.R[c, i]:12.4e} ± {ref.R_se[c, i]:7.1e}"
                                                          for c in range(len(ref.channels))))
        return "\n".join(out) + "\n"

    _emit(payload, args.json, table)
    return 0


# --------------------------------------------------------------------------- bench
def _add_bench(sub) -> None:
    p = sub.add_parser("bench", help="speed against error of every method and setting")
    p.add_argument("--quick", action="store_true", help="fewer settings and photons (< 60 s on 2 cores)")
    p.add_argument("--plot", metavar="FILE.png", help="write the log-log Pareto plot (needs matplotlib)")
    p.add_argument("--json", action="store_true", help="print the rows as a JSON list")
    p.set_defaults(func=_cmd_bench)


def _cmd_bench(args) -> int:
    from pathlib import Path

    from .studies.bench import pareto_plot, run_bench

    if args.plot:
        parent = Path(args.plot).resolve().parent
        if not parent.is_dir() or not os.access(parent, os.W_OK):
            raise InputError("directory does not exist or is not writable", where=f"--plot {args.plot}")
    rows = run_bench(args.quick, progress=lambda s: print(s, file=sys.stderr, flush=True))
    if args.plot:
        pareto_plot(rows, args.plot)

    def fmt(v):
        return "—" if v is None or (isinstance(v, float) and not np.isfinite(v)) else f"{v:.2e}"

    def table() -> str:
        out = ["| method | setting | median time (ms) | error vs converged | error vs MC (totals) | R(r) vs MC |",
               "|---|---|---|---|---|---|"]
        out += [f"| {r['method']} | {r['setting']} | {fmt(r['time_ms'])} | {fmt(r['error_vs_converged'])} | "
                f"{fmt(r['error_vs_mc'])} | {fmt(r.get('profile_error_vs_mc'))} |" for r in rows]
        return "\n".join(out) + "\n"

    clean = [{k: (None if isinstance(v, float) and not np.isfinite(v) else v) for k, v in r.items()} for r in rows]
    _emit(clean, args.json, table)
    return 0


# --------------------------------------------------------------------------- accuracy
def _add_accuracy(sub) -> None:
    p = sub.add_parser("accuracy", help="model error vs the Monte Carlo for every skin preset (README table)")
    p.add_argument("--photons", type=int, default=200_000, help="photons per case (default 200000)")
    p.add_argument("--presets", metavar="A,B", help="comma-separated preset names (default: all skin presets)")
    p.add_argument("--wavelengths-nm", metavar="L0,L1", help="cases: a subset of 450,550,650 (default all)")
    p.add_argument("--g", metavar="G0,G1", help="cases: Monte Carlo anisotropy, a subset of 0.8,0 (default both)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=_cmd_accuracy)


def _cmd_accuracy(args) -> int:
    from .studies.accuracy import accuracy_rows, summary

    names = [n.strip() for n in args.presets.split(",")] if args.presets else None
    lam = parse_floats(args.wavelengths_nm, "--wavelengths-nm") if args.wavelengths_nm else None
    gs = parse_floats(args.g, "--g") if args.g else None
    rows = accuracy_rows(args.photons, names, progress=lambda s: print(s, file=sys.stderr, flush=True),
                         wavelengths_nm=lam, anisotropies=gs)
    summ = summary(rows)

    def pct(v):
        return "—" if v is None else f"{100 * v:.1f} %"

    def table() -> str:
        out = ["| model | stacking | MC anisotropy | max total error | mean total error | max R(r) error | median R(r) error |",
               "|---|---|---|---|---|---|---|"]
        out += [f"| {s['model']} | {s['combine']} | g = {s['g']:g} | {pct(s['max_total_error'])} | "
                f"{pct(s['mean_total_error'])} | {pct(s['max_profile_error'])} | {pct(s['median_profile_error'])} |"
                for s in summ]
        return "\n".join(out) + "\n"

    _emit({"rows": rows, "summary": summ}, args.json, table)
    return 0


# --------------------------------------------------------------------------- spectral-error
def _add_spectral_error(sub) -> None:
    p = sub.add_parser("spectral-error", help="ΔE2000 and cost of spectral sampling steps over the skin presets")
    p.add_argument("--working-space", default="Linear Rec.709")
    p.add_argument("--illuminant", default="D65")
    p.add_argument("--repeats", type=int, default=5, help="timing repeats (median)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=_cmd_spectral_error)


def _cmd_spectral_error(args) -> int:
    from .skin.colour_pipeline import illuminant_name, working_space_name
    from .skin.presets import load_library
    from .studies.sampling_study import cheapest_within, sampling_table

    skins = {p.name: p.skin for p in load_library().presets.values() if p.kind == "skin"}
    rows = sampling_table(skins, working_space_name(args.working_space), illuminant_name(args.illuminant),
                          max(1, args.repeats))
    best = cheapest_within(rows)

    def table() -> str:
        out = ["| sampling | wavelengths | max ΔE2000 vs 1 nm | mean ΔE2000 | profile time (median) |", "|---|---|---|---|---|"]
        out += [f"| {r['setting']} | {r['wavelengths']} | {r['max_delta_e']:.3f} | {r['mean_delta_e']:.3f} | "
                f"{r['profile_ms']:.1f} ms |" for r in rows]
        out.append(f"\ncheapest with max ΔE2000 < 0.5: {best['setting']}")
        return "\n".join(out) + "\n"

    _emit({"rows": rows, "cheapest_below_0_5": best["setting"]}, args.json, table)
    return 0


# --------------------------------------------------------------------------- batch
def _add_batch(sub) -> None:
    p = sub.add_parser("batch", help="farm jobs: plan a manifest into tasks, run one task, merge the results")
    actions = p.add_subparsers(dest="action", required=True, parser_class=_Parser)
    plan = actions.add_parser("plan", help="expand MANIFEST.toml into independent tasks in --out DIR")
    plan.add_argument("manifest", metavar="MANIFEST.toml")
    plan.add_argument("--out", required=True, metavar="DIR", help="plan directory (shared storage on a farm)")
    plan.add_argument("--format", default="plan", help="plan (plan.json only) | openjd (+ template.json) | "
                                                       "flamenco (+ flamenco_job.json and the job type)")
    plan.add_argument("--command", default="multilayer-skin", help="the multilayer-skin command on the workers")
    plan.add_argument("--json", action="store_true")
    run = actions.add_parser("run-task", help="run one planned task (a finished one is skipped)")
    run.add_argument("plan_dir", metavar="DIR")
    run.add_argument("task_id", metavar="TASK_ID")
    run.add_argument("--force", action="store_true", help="run even if the task finished before")
    merge = actions.add_parser("merge", help="merge chunked Monte Carlo results and collect metrics into a report")
    merge.add_argument("plan_dir", metavar="DIR")
    merge.add_argument("--json", action="store_true")
    p.set_defaults(func=_cmd_batch)


def _cmd_batch(args) -> int:
    from pathlib import Path

    from .farm.manifest import load_manifest
    from .farm.merge import merge_plan
    from .farm.tasks import PLAN_FILE, run_task

    if args.action == "run-task":
        rec = run_task(args.plan_dir, args.task_id, main, args.force)
        print(f"{rec['id']}: {rec['status']}", file=sys.stderr)
        return 0
    if args.action == "merge":
        report = merge_plan(args.plan_dir)
        _emit(report, args.json, lambda: f"merged {report['tasks']} tasks: {args.plan_dir}/report.md\n")
        return 0
    if args.format not in ("plan", "openjd", "flamenco"):
        raise InputError(f"unknown format {args.format!r}; choose plan, openjd or flamenco", where="--format")
    data, tasks = load_manifest(args.manifest)
    out = Path(args.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"cannot create the plan directory ({exc.strerror})", where=f"--out {args.out}") from None
    name = data.get("batch", {}).get("name", Path(args.manifest).stem)
    plan = {"name": name, "manifest": str(Path(args.manifest).resolve()), "tasks": [t.to_json() for t in tasks]}
    (out / PLAN_FILE).write_text(json.dumps(plan, indent=1))
    written = [PLAN_FILE]
    if args.format == "openjd":
        from .farm.openjd import job_template

        (out / "template.json").write_text(json.dumps(job_template(name, tasks, args.command),
                                                          indent=1))
        written.append("template.json")
    elif args.format == "flamenco":
        import shutil

        from .farm.flamenco_job import JOB_TYPE_FILE, flamenco_job

        shutil.copyfile(JOB_TYPE_FILE, out / JOB_TYPE_FILE.name)
        job = flamenco_job(name, tasks, str(out.resolve()), args.command)
        (out / "flamenco_job.json").write_text(json.dumps(job, indent=1))
        written += [JOB_TYPE_FILE.name, "flamenco_job.json"]
    summary = {"plan_dir": str(out), "tasks": len(tasks), "written": written,
               "kinds": {k: sum(t.kind == k for t in tasks) for k in sorted({t.kind for t in tasks})}}
    _emit(summary, args.json, lambda: f"{len(tasks)} tasks ({', '.join(f'{v} {k}' for k, v in summary['kinds'].items())})"
                                      f" in {out}: {', '.join(written)}\n")
    return 0


# --------------------------------------------------------------------------- match
def _add_match(sub) -> None:
    from .physics.models import BEST_MODEL

    p = sub.add_parser("match", help="skin parameters whose total reflectance matches a colour (colour → skin)")
    target = p.add_mutually_exclusive_group(required=True)
    target.add_argument("--rgb", metavar="R,G,B", help="linear RGB in the working space (total diffuse reflectance)")
    target.add_argument("--anchor", metavar="ID", help="a measured skin colour (see `multilayer-skin anchors`)")
    add_skin_options(p)
    add_colour_options(p)
    p.add_argument("--free", metavar="A,B", help="parameters to fit (default melanin,hemoglobin,epidermis_mm); the rest are the "
                                                 "preset's or the flags'")
    p.add_argument("--model", default=BEST_MODEL, help=f"profile model of the totals ({BEST_MODEL})")
    p.add_argument("--max-delta-e", type=float, default=2.0, help="refuse a colour farther than this (ΔE2000) "
                                                                  "from every reachable skin (2)")
    add_roughness_option(p)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=_cmd_match)


def _spectral_skin(args, what: str):
    """(ColourSettings, SkinParameters, surface roughness) of a command that needs skin parameters and the spectral
    pipeline."""
    from .physics.models import get_model

    get_model(args.model)
    if args.rgb_shortcut:
        raise InputError(f"{what} needs the spectral pipeline", where="--rgb-shortcut")
    settings = colour_settings(args)
    kind, base, preset = resolve_source(args)
    if kind != "skin":
        raise InputError(f"{what} needs skin parameters, not a stack", where="--preset")
    return settings, base, surface_roughness(args, preset)


def _cmd_match(args) -> int:
    from .skin.anchors import get_anchor
    from .skin.match import match_anchor, match_rgb, parse_free
    from .skin.spectral_profile import skin_total_rgb

    if not (args.max_delta_e > 0):
        raise InputError(f"must be > 0, got {args.max_delta_e!r}", where="--max-delta-e")
    settings, base, roughness = _spectral_skin(args, "matching")
    free = parse_free(args.free)
    if args.rgb is not None:
        rgb = parse_floats(args.rgb, "--rgb")
        if len(rgb) != 3:
            raise InputError(f"expected three numbers R,G,B, got {args.rgb!r}", where="--rgb")
        result, rgb_out = match_rgb(rgb, base, settings, free, args.model, args.max_delta_e, roughness=roughness)
        target = {"rgb": rgb}
    else:
        anchor = get_anchor(args.anchor)
        result = match_anchor(anchor, base, free, args.model, args.max_delta_e, roughness)
        rgb_out = skin_total_rgb(result.parameters, settings, model=args.model, roughness=roughness)
        target = {"anchor": anchor.to_dict()}
    payload = result.to_dict(rgb_out) | {"target": target, "model": args.model,
                                         "working_space": settings.working_space, "roughness": roughness}

    def table() -> str:
        lines = [f"match: ΔE2000 {result.delta_e:.2f} after {result.iterations} iterations, {result.evaluations} "
                 f"model evaluations "
                 f"(model {args.model}, {settings.working_space})"]
        lines += [f"  {k:<24}{v:.6g}" for k, v in result.parameters.to_dict().items()]
        lines.append("  rgb " + ", ".join(f"{x:.4f}" for x in rgb_out))
        return "\n".join(lines) + "\n"

    _emit(payload, args.json, table)
    return 0


def _add_maps(sub) -> None:
    from .physics.models import BEST_MODEL

    p = sub.add_parser("maps", help="melanin and hemoglobin maps from a diffuse albedo texture")
    p.add_argument("--albedo", required=True, metavar="IMAGE", help="albedo texture (any format OpenImageIO reads)")
    p.add_argument("--out", required=True, metavar="DIR", help="folder for melanin.exr and hemoglobin.exr")
    add_skin_options(p)
    add_colour_options(p)
    p.add_argument("--colorspace", default="auto", help="auto (float files linear, others sRGB unless tagged) | "
                                                        "srgb | linear")
    p.add_argument("--model", default=BEST_MODEL, help=f"profile model of the table ({BEST_MODEL})")
    p.add_argument("--reach-delta-e", type=float, default=2.0,
                   help="a texel farther than this (ΔE2000) from every reachable skin is out of reach (2)")
    add_roughness_option(p)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=_cmd_maps)


def _cmd_maps(args) -> int:
    from .bake.texture_maps import albedo_to_maps

    settings, base, roughness = _spectral_skin(args, "maps")
    report = albedo_to_maps(args.albedo, args.out, base, settings, args.model, args.colorspace, args.reach_delta_e,
                            roughness)
    report["preset"] = args.preset

    def table() -> str:
        return (f"wrote {report['melanin_map']} and {report['hemoglobin_map']} ({report['width']}×{report['height']})\n"
                f"reconstruction ΔE2000 median {report['delta_e_median']:.2f}, p95 {report['delta_e_p95']:.2f}; "
                f"{100 * report['out_of_reach']:.1f} % of texels out of reach (> {report['reach_delta_e']:g}); "
                f"{report['seconds']:.1f} s\n")

    _emit(report, args.json, table)
    return 0


def _add_anchors(sub) -> None:
    p = sub.add_parser("anchors", help="measured skin colours the presets are tested against")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=_cmd_anchors)


def _cmd_anchors(args) -> int:
    from .skin.anchors import load_anchors

    rows = [a.to_dict() for a in load_anchors().values()]

    def table() -> str:
        out = [f"{'id':<32}{'L*':>7}{'a*':>7}{'b*':>7}{'ITA°':>7}  class, observer, specular"]
        out += [f"{r['id']:<32}" + "".join(f"{v:7.1f}" for v in r["lab"]) + f"{r['ita']:7.1f}  {r['ita_class']}, "
                f"{r['observer']}°, {r['specular']}" for r in rows]
        return "\n".join(out) + "\n"

    _emit(rows, args.json, table)
    return 0


# --------------------------------------------------------------------------- plan
def _add_plan(sub) -> None:
    p = sub.add_parser("plan", help="per skin material of a shot: pixel footprint, cheapest setting in budget")
    p.add_argument("--scene", metavar="FILE.blend", help="the .blend to plan (inside Blender: the open file)")
    p.add_argument("--camera", metavar="NAME", help="camera object (default: the scene's camera)")
    p.add_argument("--budget-de", type=float, default=1.0, help="ΔE2000 budget at the footprint scale (1.0)")
    p.add_argument("--apply", action="store_true", help="set each material's model to the plan's and save the file")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=_cmd_plan)


def _cmd_plan(args) -> int:
    from .blender.shot_plan import plan_file, readout

    result = plan_file(args.scene, args.camera, args.budget_de, args.apply)

    def table() -> str:
        out = [f"camera {result['camera']}, budget ΔE2000 {result['budget_delta_e']:g}"]
        out += [f"  {r['material']}: {readout(r)}" for r in result["materials"]]
        return "\n".join(out) + "\n"

    _emit(result, args.json, table)
    return 0


# --------------------------------------------------------------------------- main
COMMANDS: list[Callable] = [_add_profile, _add_coefficients, _add_presets, _add_bake, _add_render, _add_reference,
                            _add_bench, _add_accuracy, _add_spectral_error, _add_batch, _add_match, _add_maps, _add_anchors, _add_plan]


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="multilayer-skin", description="Layered skin subsurface scattering for Blender/Cycles.")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for add in COMMANDS:
        add(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``multilayer-skin`` console script; returns the exit status."""
    from .physics import halfspace_table

    parser = build_parser()
    args = parser.parse_args(argv)
    halfspace_table.ON_GENERATE.append(_table_notice)
    try:
        return int(args.func(args) or 0)
    except InputError as exc:
        print(f"multilayer-skin {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"multilayer-skin {args.command}: error: {exc.filename or ''}: {exc.strerror}", file=sys.stderr)
        return 2
    finally:
        halfspace_table.ON_GENERATE.remove(_table_notice)


def _table_notice(path) -> None:
    print(f"notice: generating the transport model's half-space table, once per machine (a few seconds; "
          f"{path})", file=sys.stderr, flush=True)


if __name__ == "__main__":
    sys.exit(main())
