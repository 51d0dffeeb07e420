"""Model only what a shot needs: the cheapest setting whose colour error at the pixel footprint is in budget.

What a pixel of footprint F (mm of skin per pixel) can show of subsurface scattering is the skin's response
to lighting detail it resolves: spatial frequencies k up to the pixel Nyquist limit π/F (rad/mm), each
seen through the pixel's box (sinc(kF/2)). A profile R(r) answers a lighting pattern 1 + c·cos(kx) with
colours R̂(0) ± c·R̂(k)·sinc(kF/2), R̂ the Hankel transform (R̂(0) the total). The predicted error of a
setting is the largest CIEDE2000 (working space) between its colours and the best model's over the
resolved frequencies, at the pattern's peak and trough, for a half-contrast pattern (c = ½: a lit
feature against its half-lit surroundings). The finest footprint of a shot is the worst case.

BRDF only has a second error that no footprint removes: Cycles' random walk brightens towards grazing views
and a Lambertian surface does not (measured, ``scripts/calibrate_view_angle.py``); its ΔE over a rounded
object's projected area (:func:`view_angle_delta_e`) is added to BRDF only's blur error (a bound: the two add
at most).

Settings: BRDF only (the exact total, no blur: R̂(k) = R̂(0)), the classic multipole, multipole and beam
diffusion with exact totals, the best model at twice the spectral step and at a looser tolerance, the best
model; the chosen one is the fastest within budget, times measured here (cold: every model's memoised results
cleared first, after one untimed profile has paid the process's one-time costs: data files, the half-space
table, imports), and it replaces the best model only where it saves at least :data:`MIN_SAVING` of its time
(a smaller saving is within this machine's timing noise, and the best model costs nothing in colour). Then the
bake's lobe search on the chosen profile, over the radii the finest pixel resolves.
"""

from __future__ import annotations

import math
import time

import numpy as np

from ..errors import InputError
from ..physics.models import BEST_MODEL, DEFAULT_TOLERANCE
from ..skin.colour_pipeline import delta_e2000
from ..skin.parameters import SkinParameters
from ..skin.presets import DEFAULT_ROUGHNESS
from ..skin.spectral_profile import DEFAULT_STEP_NM, ColourSettings, skin_profile, skin_total_rgb

DEFAULT_BUDGET_DE = 1.0
PATTERN_CONTRAST = 0.5
#: Frequencies per decade at which the response is compared (plus k = 0).
FREQUENCIES_PER_DECADE = 12


def frequency_response(r_mm: np.ndarray, R: np.ndarray, totals: np.ndarray, k: np.ndarray) -> np.ndarray:
    """R̂(k) (C, K) of radial profiles R (C, N) on radii r (mm): 2π∫R J0(kr) r dr, trapezoid in r, scaled so
    R̂(0) is the exact total (the sampled shape's modulation transfer times the total)."""
    from scipy.special import j0

    order = np.argsort(r_mm)
    r, f = r_mm[order], R[:, order]
    kernel = j0(np.outer(k, r)) * (2.0 * np.pi * r)[None, :]  # (K, N)
    hat = np.trapz(f[:, None, :] * kernel[None, :, :], r, axis=-1)  # (C, K)
    dc = np.trapz(f * 2.0 * np.pi * r[None, :], r, axis=-1)
    mtf = np.divide(hat, dc[:, None], out=np.ones_like(hat), where=dc[:, None] > 0)
    return np.asarray(totals, dtype=float)[:, None] * mtf


def frequencies(footprint_mm: float, r_mm: np.ndarray) -> np.ndarray:
    """0 and a log grid up to the pixel Nyquist π/F (rad/mm), from well below the profile's scale."""
    k_max = math.pi / footprint_mm
    k_min = min(0.01 / float(np.max(r_mm)), k_max / 10.0)
    n = max(2, int(math.ceil(math.log10(k_max / k_min) * FREQUENCIES_PER_DECADE)) + 1)
    return np.concatenate([[0.0], np.geomspace(k_min, k_max, n)])


def pattern_delta_e(hat_a: np.ndarray, hat_b: np.ndarray, k: np.ndarray, footprint_mm: float,
                    working_space: str) -> float:
    """Largest CIEDE2000 between two responses (3, K) to the half-contrast pattern, through a pixel of F mm."""
    pixel = np.sinc(k * footprint_mm / (2.0 * np.pi))  # numpy's sinc(x) = sin(πx)/(πx)
    worst = 0.0
    for sign in (1.0, -1.0):
        a = hat_a[:, :1] + sign * PATTERN_CONTRAST * hat_a * pixel[None, :]
        b = hat_b[:, :1] + sign * PATTERN_CONTRAST * hat_b * pixel[None, :]
        de = delta_e2000(np.clip(a.T, 0.0, None), np.clip(b.T, 0.0, None), working_space)
        worst = max(worst, float(np.max(de)))
    return worst


def view_angle_delta_e(totals: np.ndarray, working_space: str) -> float:
    """CIEDE2000 between a Lambertian stand-in of total ``totals`` (RGB) and Cycles' random walk of the same normal-view
    total, averaged over a rounded object's projected area (:meth:`..bake.cycles_model.ViewResponse.object_mean`; the
    larger of the two random-walk methods). The walk brightens towards grazing views (+2–4 % at 30°, +8–26 % at 75°,
    measured), a Lambertian surface does not; this does not shrink with distance."""
    from ..bake.cycles_model import METHODS, view_response

    table = view_response()
    worst = 0.0
    for method in METHODS:
        walk = np.array([t * table.object_mean(method, t) for t in totals])
        worst = max(worst, float(delta_e2000(np.asarray(totals, float)[None, :], walk[None, :], working_space)[0]))
    return worst


def _cold(fn):
    """``fn()`` and its time (ms) with every model's memoised results forgotten (what a new skin costs)."""
    from ..physics.models import REGISTRY

    for model in REGISTRY.values():
        model.clear_caches()
    t0 = time.perf_counter()
    out = fn()
    return out, (time.perf_counter() - t0) * 1e3


#: The least fraction of the best model's time a cheaper setting must save to be chosen instead of it (timings
#: of one process vary by ±10–20 % on a busy machine; below this the choice would follow the noise).
MIN_SAVING = 0.25

#: The looser profile tolerance a plan weighs for the best model (its radial grid and k-grid, the same directions;
#: totals unchanged): 1.5× faster where a layer is solved by its eigenproblems, within ~5 % of the default where
#: the half-space table serves the skin's layers.
LOOSE_TOLERANCE = 1e-3


def sss_settings(best_model: str = BEST_MODEL) -> list[tuple[str, str, float, float]]:
    """(name, model, spectral step nm, profile tolerance) of the SSS settings a plan weighs against BRDF only."""
    d, t = DEFAULT_STEP_NM, DEFAULT_TOLERANCE
    return [("multipole", "multipole", d, t), ("multipole-ad", "multipole-ad", d, t), ("pbd-ad", "pbd-ad", d, t),
            (f"{best_model} at {2 * d:g} nm", best_model, 2 * d, t),
            (f"{best_model} at tolerance {LOOSE_TOLERANCE:g}", best_model, d, LOOSE_TOLERANCE),
            (best_model, best_model, d, t)]


def check_footprint(footprint_mm: tuple[float, float]) -> tuple[float, float]:
    lo, hi = (float(x) for x in footprint_mm)
    if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo <= hi):
        raise InputError(f"must be finite mm per pixel > 0 (lo <= hi), got {footprint_mm!r}", where="--footprint-mm")
    return lo, hi


def plan_skin(params: SkinParameters, footprint_mm: tuple[float, float], budget_de: float = DEFAULT_BUDGET_DE,
              settings: ColourSettings | None = None, best_model: str = BEST_MODEL,
              roughness: float = DEFAULT_ROUGHNESS) -> dict:
    """The cheapest setting within ``budget_de`` for a skin seen at ``footprint_mm`` (lo, hi) mm per pixel, under
    a surface of GGX ``roughness`` (the bake's default; the models that treat the face as smooth pay for it)."""
    if not (budget_de > 0 and math.isfinite(budget_de)):
        raise InputError(f"must be a finite ΔE2000 > 0, got {budget_de!r}", where="--budget-de")
    lo, hi = check_footprint(footprint_mm)
    settings = settings or ColourSettings()

    def colour(step: float) -> ColourSettings:
        return ColourSettings(step, settings.illuminant, settings.working_space)

    best_profile = lambda: skin_profile(params, settings=colour(DEFAULT_STEP_NM), model=best_model,  # noqa: E731
                                        roughness=roughness)
    best_profile()  # untimed: the process's one-time costs (spectra, the half-space table) are no setting's
    (best, _), best_ms = _cold(best_profile)
    k = frequencies(lo, best.r_mm)
    ref = frequency_response(best.r_mm, best.R, best.R_total, k)
    _, brdf_ms = _cold(lambda: skin_total_rgb(params, colour(DEFAULT_STEP_NM), model=best_model,
                                              roughness=roughness))
    brdf = np.repeat(ref[:, :1], k.size, axis=1)  # the exact total at every frequency: no blur
    blur_de = pattern_delta_e(brdf, ref, k, lo, settings.working_space)
    view_de = view_angle_delta_e(ref[:, 0], settings.working_space)
    candidates = [{"setting": "brdf", "model": "brdf", "spectral_step_nm": DEFAULT_STEP_NM, "tolerance": None,
                   "predicted_delta_e": blur_de + view_de, "blur_delta_e": blur_de, "view_angle_delta_e": view_de,
                   "time_ms": brdf_ms}]
    profiles = {}
    for name, model, step, tol in sss_settings(best_model):
        if name == best_model:
            prof, ms = best, best_ms
        else:
            (prof, _), ms = _cold(lambda: skin_profile(params, settings=colour(step), model=model,  # noqa: B023
                                                       tolerance=tol, roughness=roughness))  # noqa: B023
        profiles[name] = prof
        hat = frequency_response(prof.r_mm, prof.R, prof.R_total, k)
        candidates.append({"setting": name, "model": model, "spectral_step_nm": step, "tolerance": tol,
                           "predicted_delta_e": 0.0 if prof is best else
                           pattern_delta_e(hat, ref, k, lo, settings.working_space), "time_ms": ms})
    within = [c for c in candidates if c["predicted_delta_e"] <= budget_de]
    chosen = min(within, key=lambda c: c["time_ms"])
    if chosen["time_ms"] > (1.0 - MIN_SAVING) * best_ms:  # no saving worth the name: keep the best model
        chosen = next(c for c in candidates if c["setting"] == best_model)
    lobes = fit_range = fit_error = None
    if chosen["model"] != "brdf":  # the bake's lobe search on what these pixels resolve (from half the finest one)
        from ..bake.bake import search_lobes

        _, fit, fit_error, radii = search_lobes(profiles[chosen["setting"]], footprint_mm=lo)
        lobes, fit_range = len(fit.lobes), [float(radii.min()), float(radii.max())]
    return {"footprint_mm_per_px": [lo, hi], "budget_delta_e": budget_de, "chosen": chosen["setting"],
            "model": chosen["model"], "spectral_step_nm": chosen["spectral_step_nm"],
            "predicted_delta_e": chosen["predicted_delta_e"], "max_lobes": lobes, "radial_range_mm": fit_range,
            "fit_error": fit_error, "tolerance": chosen["tolerance"],
            "time_ms": chosen["time_ms"], "full_time_ms": best_ms,
            "time_saved_ms": best_ms - chosen["time_ms"], "candidates": candidates,
            "nyquist_per_mm": float(k[-1]),
            "multipole_delta_e": next(c["predicted_delta_e"] for c in candidates if c["model"] == "multipole")}
