"""Speed against error: every method and setting on one two-layer skin, timed and compared.

Reference case: the default skin preset (``fitzpatrick_iii``) at 450/550/650 nm.
Errors are relative and the worst over channels:

* ``error_vs_converged``: max |R/R_conv − 1| over radii where R_conv > 1e-4 R_conv(0), and over the
  totals, against the multipole with the closed-form image sum at tolerance 1e-10;
* ``error_vs_mc``: max |R_total/R_total,MC − 1| against the largest Monte Carlo run
  (``profile_error_vs_mc``: the same over radii from 2ℓ to where R falls below 1e-4 of its peak).

Timings are medians of repeated runs in one process (2 cores here).
"""

from __future__ import annotations

import math
import time
from typing import Callable

import numpy as np
from scipy.integrate import trapezoid

from ..physics.hankel import inverse_hankel, resample, value_at_origin
from ..physics.layers import Stack, homogeneous_equivalent
from ..physics.models import get_model
from ..physics.montecarlo import simulate_stack
from ..physics.multipole import slab_profile_images, slab_spectra_truncated, thin_layer_weights
from ..physics.profile import compute_profile, plan_grid
from ..physics.stacking import StackSpectra, combine_layers
from ..skin.colour_pipeline import delta_e2000
from ..skin.parameters import skin_stack
from ..skin.presets import load_library
from ..skin.spectral_profile import ColourSettings, skin_total_rgb

BENCH_NM = (450.0, 550.0, 650.0)


def _median_ms(fn: Callable[[], object], repeats: int) -> tuple[float, object]:
    out, times = None, []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append((time.perf_counter() - t0) * 1e3)
    return float(np.median(times)), out


def truncated_spectra(stack: Stack, k: np.ndarray, n_images: int):
    """Stack spectra with 2n + 1 image pairs per finite layer instead of the closed form (same stacking)."""
    from ..physics.multipole import slab_spectra

    parts = []
    for i, layer in enumerate(stack.layers):
        a_t, a_b = stack.boundary_factors(i)
        args = (layer.sigma_a, layer.sigma_s_reduced, layer.thickness_mm)
        if layer.is_semi_infinite:
            rd, td, coll = slab_spectra(*args, a_t, a_b, k)
            ru, tu, _ = slab_spectra(*args, a_b, a_t, k)
        else:  # the same thin-layer blend as the closed form (d_eff ≥ 1.25ℓ, weight w), per channel
            d_eff, w = thin_layer_weights(float(layer.thickness_mm), layer.mean_free_path)
            rd, td, ru, tu = (np.zeros((layer.channels, k.size)) for _ in range(4))
            for c in range(layer.channels):
                one = (layer.sigma_a[c:c + 1], layer.sigma_s_reduced[c:c + 1], float(d_eff[c]))
                (rd[c], td[c]), (ru[c], tu[c]) = (
                    (x[0] * w[c] for x in slab_spectra_truncated(*one, a, b, k, n_images)) for a, b in
                    ((a_t, a_b), (a_b, a_t)))
            coll = 1.0 - w
        parts.append(StackSpectra(rd, td, ru, tu, coll))
    return combine_layers(parts)


def truncated_profile(stack: Stack, r: np.ndarray, n_images: int) -> np.ndarray:
    """Multipole R(r) with a fixed number of image pairs, same k-grid and inversion as the product."""
    grid = plan_grid(stack, 1e-4)
    spec = truncated_spectra(stack, grid.k, n_images)
    return resample(inverse_hankel(spec.R_down, grid), value_at_origin(spec.R_down, grid), grid, r)


def grid_fft_profile(stack: Stack, r: np.ndarray, n: int, h: float) -> np.ndarray:
    """The classic route: sample each layer's r-space profiles on an N×N grid (spacing h mm, zero-padded ×2),
    2-D FFT, combine (direction-aware), inverse FFT; read R along the x axis."""
    m = 2 * n
    idx = np.fft.fftfreq(m, 1.0 / m) * h
    rr = np.hypot(idx[:, None], idx[None, :])
    inside = rr <= n * h / 2
    out = np.zeros((stack.n_channels, r.size))
    for c in range(stack.n_channels):
        parts = []
        for i, layer in enumerate(stack.layers):
            a_t, a_b = stack.boundary_factors(i)
            sa, ss, d = layer.sigma_a[c], layer.sigma_s_reduced[c], layer.thickness_mm
            w = 1.0
            if not layer.is_semi_infinite:  # the closed form's thin-layer blend
                d_eff, w_all = thin_layer_weights(float(d), layer.mean_free_path)
                d, w = float(d_eff[c]), float(w_all[c])
            fl = rr.ravel()
            rd, td = slab_profile_images(sa, ss, d, a_t, a_b, fl, 10)
            ru, tu = slab_profile_images(sa, ss, d, a_b, a_t, fl, 10)
            spec = [np.fft.fft2(np.where(inside, w * x.reshape(m, m), 0.0)) * h * h for x in (rd, td, ru, tu)]
            parts.append(StackSpectra(*(s.ravel()[None, :] for s in spec), np.zeros(1)))
        comb = combine_layers(parts)
        prof = np.real(np.fft.ifft2(comb.R_down.reshape(m, m))) / (h * h)
        xs = idx[: m // 2]
        out[c] = np.interp(r, xs, prof[: m // 2, 0], right=0.0)
    return np.maximum(out, 0.0)


def _rel(a, b) -> float:
    return float(np.max(np.abs(np.asarray(a) / np.asarray(b) - 1.0)))


def interactive_rows(reps: int, say: Callable[[str], None]) -> list[dict]:
    """What an artist waits for, on fitzpatrick_iii at the default spectral step (21 wavelengths) and 128 radii:
    the spectral skin profile + RGB with the classic multipole and with the product default (``ratio``: the
    median of its time over the multipole's in 2·reps − 1 interleaved pairs, same process), the same after a 1 % melanin change (a slider: only the epidermis is
    re-solved), a bake (both engines, both random-walk methods searched) and its cost beyond its profile
    (``beyond_profile_ms``: the bake's time less its own target profile's, in the same call; also
    ``beyond_separate_profile_ms``, less a separate cold profile's), and the melanin × hemoglobin lookups. Cold: caches cleared and every call an epidermis 1 nm thicker than the
    last; what does not depend on the skin's values stays, as it does in use: the half-space tables (and the
    totals' azimuth-averaged one), the single-scattering rows in dimensionless variables, the quadrature's phase
    matrices, the splines' bases on the fixed frequency lattice."""
    from ..bake.bake import bake
    from ..bake.lookup import DEFAULT_POINTS, DEFAULT_SPAN, build_lookups
    from ..physics.models import BEST_MODEL
    from ..skin.presets import DEFAULT_ROUGHNESS
    from ..skin.spectral_profile import skin_profile

    base = load_library().get("fitzpatrick_iii").skin
    counter = iter(range(1, 10**6))

    def fresh():
        for name in ("multipole", BEST_MODEL):
            get_model(name).clear_caches()
        return base.replace(epidermis_mm=base.epidermis_mm + 1e-6 * next(counter))

    def timed_ms(fn) -> float:
        t0 = time.perf_counter()
        fn()
        return (time.perf_counter() - t0) * 1e3

    rows = []
    t_mp, t_tr = [], []
    for _ in range(2 * reps - 1):  # interleaved, so that the machine's drift (a shared host) moves both alike
        t_mp.append(timed_ms(lambda: skin_profile(fresh(), model="multipole")))
        t_tr.append(timed_ms(lambda: skin_profile(fresh(), model=BEST_MODEL, roughness=DEFAULT_ROUGHNESS)))
    pairs = []
    for _ in range(2 * reps - 1):  # a cold bake, and a separate cold profile of the same skin
        p = fresh()
        t0 = time.perf_counter()
        skin_profile(p, model=BEST_MODEL, roughness=DEFAULT_ROUGHNESS)  # the surface the bake counts
        profile_ms = (time.perf_counter() - t0) * 1e3
        get_model(BEST_MODEL).clear_caches()
        t0 = time.perf_counter()
        res = bake(p, "skin", engine="both")
        # beyond its own profile, within the one call: the bake's time less its target profile's (the fit, the
        # lobe search and EEVEE's fit); a difference of two separate ~0.25 s calls moved by ±25 ms run to run
        pairs.append(((time.perf_counter() - t0) * 1e3, profile_ms, res.timing_ms - res.target.timing_ms))
    slider = []
    for _ in range(reps):  # a melanin slider: the epidermis changes, the dermis's operators are reused
        p = fresh()
        skin_profile(p, model=BEST_MODEL, roughness=DEFAULT_ROUGHNESS)
        t0 = time.perf_counter()
        skin_profile(p.replace(melanin=p.melanin * 1.01), model=BEST_MODEL, roughness=DEFAULT_ROUGHNESS)
        slider.append((time.perf_counter() - t0) * 1e3)
    mp, tr = float(np.median(t_mp)), float(np.median(t_tr))
    ratio = float(np.median(np.array(t_tr) / np.array(t_mp)))  # per interleaved pair
    rows.append({"method": "skin profile + RGB", "setting": "multipole, 21 wavelengths, 128 radii (cold)",
                 "time_ms": mp, "error_vs_converged": None, "error_vs_mc": None, "ratio": 1.0})
    rows.append({"method": "skin profile + RGB", "setting": f"{BEST_MODEL} (default), 21 wavelengths, 128 radii (cold)",
                 "time_ms": tr, "error_vs_converged": None, "error_vs_mc": None, "ratio": ratio})
    rows.append({"method": "skin profile + RGB", "setting": f"{BEST_MODEL}, melanin +1 % after a profile (dermis reused)",
                 "time_ms": float(np.median(slider)), "error_vs_converged": None, "error_vs_mc": None,
                 "ratio": float(np.median(slider)) / mp})
    bake_ms = float(np.median([b for b, _, _ in pairs]))
    extra = float(np.median([own for _, _, own in pairs]))
    rows.append({"method": "bake", "setting": f"{BEST_MODEL}, both engines (cold)", "time_ms": bake_ms,
                 "error_vs_converged": None, "error_vs_mc": None, "beyond_profile_ms": extra,
                 "beyond_separate_profile_ms": float(np.median([b - q for b, q, _ in pairs]))})
    p = fresh()
    res = bake(p, "skin", engine="both")
    t0 = time.perf_counter()
    build_lookups(p, res, ("melanin", "hemoglobin"), DEFAULT_POINTS, DEFAULT_SPAN)
    lookups = (time.perf_counter() - t0) * 1e3
    rows.append({"method": "bake lookups", "setting": f"melanin × hemoglobin, {DEFAULT_POINTS} points each, once",
                 "time_ms": lookups, "error_vs_converged": None, "error_vs_mc": None})
    for row in rows:
        say(f"{row['method']:<24}{row['setting']:<28}{row['time_ms']:10.1f} ms")
    say(f"transport / multipole {ratio:.1f}x; bake beyond its profile {extra:.0f} ms")
    return rows


def run_bench(quick: bool = False, progress: Callable[[str], None] | None = None) -> list[dict]:
    """All rows ``{method, setting, time_ms, error_vs_converged, error_vs_mc, …}``."""
    say = progress or (lambda s: None)
    reps = 3 if quick else 7
    preset = load_library().get("fitzpatrick_iii")
    stack = skin_stack(preset.skin, BENCH_NM)
    conv = compute_profile(stack, tolerance=1e-10)
    r = conv.r_mm
    keep = conv.R > 1e-4 * conv.R[:, :1]
    ell_min = min(float(layer.mean_free_path.min()) for layer in stack.layers)
    r_end = float(r[keep.all(axis=0)].max())
    r_mc = np.geomspace(2 * ell_min, r_end, 10)
    photons_ref = 100_000 if quick else 1_000_000
    say(f"Monte Carlo reference, {photons_ref} photons × 3 channels")
    simulate_stack(stack, 64, [0.0])  # compile outside the timings
    t0 = time.perf_counter()
    mc = simulate_stack(stack, photons_ref, r_mc, seed=2026)
    mc_ms = (time.perf_counter() - t0) * 1e3
    conv_mc = compute_profile(stack, r_mc, tolerance=1e-10)
    rows: list[dict] = interactive_rows(3 if quick else 5, say)

    def add(method: str, setting: str, ms: float, R: np.ndarray | None, R_total: np.ndarray, r_vals=None,
            converged=None, **extra):
        ref = converged or conv
        err_c = _rel(R_total, ref.R_total)
        if R is not None:
            ok = keep
            if converged:  # r = 0 is R(ε) for the beam models; compare where r > 0
                ok = (ref.R > 1e-4 * ref.R[:, 1:2]) & (ref.r_mm > 0)[None, :]
            err_c = max(err_c, float(np.max(np.abs(R[ok] / ref.R[ok] - 1))))
        row = {"method": method, "setting": setting, "time_ms": ms, "error_vs_converged": err_c,
               "error_vs_mc": _rel(R_total, mc.R_total)}
        if r_vals is not None:
            row["profile_error_vs_mc"] = _rel(r_vals, mc.R)
        row.update(extra)
        rows.append(row)
        say(f"{method:<24}{setting:<28}{ms:10.2f} ms   err_conv {err_c:9.2e}   err_mc {row['error_vs_mc']:9.2e}")

    # dipole: the stack replaced by one semi-infinite layer (thickness-weighted over the top 1 mm)
    eq = homogeneous_equivalent(stack)
    ms, p = _median_ms(lambda: compute_profile(eq, r, model="dipole"), reps)
    add("dipole", "homogeneous top 1 mm", ms, p.R, p.R_total, compute_profile(eq, r_mc, model="dipole").R)
    # multipole, closed form at several tolerances (k-grid sizes)
    for tol in (1e-2, 1e-3, 1e-4, 1e-6):
        ms, p = _median_ms(lambda: compute_profile(stack, r, tolerance=tol), reps)
        add("multipole", f"closed form, tol {tol:g} (n_k {p.grid['n_k']})", ms, p.R, p.R_total,
            compute_profile(stack, r_mc, tolerance=tol).R)
    compute_profile(stack, [0.0], model="multipole-ad")  # import iadpython outside the timing

    def improved():
        get_model("multipole-ad").clear_caches()
        return compute_profile(stack, r, model="multipole-ad")

    # models other than the multipole: error vs converged = against the same model at tol 1e-10
    ms, p = _median_ms(improved, reps)
    add("multipole-ad", "multipole shape, adding-doubling totals", ms, p.R, p.R_total,
        compute_profile(stack, r_mc, model="multipole-ad").R,
        converged=compute_profile(stack, r, model="multipole-ad", tolerance=1e-10))
    for model, label in (("pbd", "beam diffusion through the layers + single scattering"),
                         ("pbd-ad", "pbd + adding-doubling total")):
        def beam(model=model):
            get_model(model).clear_caches()
            return compute_profile(stack, r, model=model)

        ms, p = _median_ms(beam, reps)
        add(model, label, ms, p.R, p.R_total, compute_profile(stack, r_mc, model=model).R,
            converged=compute_profile(stack, r, model=model, tolerance=1e-10))
    from ..physics.transport import max_anisotropy, settings_for

    transport_ref = compute_profile(stack, r, model="transport", tolerance=1e-10)
    for tol in (1e-4, 1e-6) if quick else (1e-4, 1e-6, 1e-10):
        n_mu, n_phi, per_decade = settings_for(tol, max_anisotropy(stack))

        def transport(tol=tol):
            get_model("transport").clear_caches()
            return compute_profile(stack, r, model="transport", tolerance=tol)

        ms, p = _median_ms(transport, reps)
        default = " (default)" if tol == 1e-4 else ""
        add("transport", f"{n_mu}x{n_phi} directions, {per_decade}/decade in k{default}", ms, p.R, p.R_total,
            compute_profile(stack, r_mc, model="transport", tolerance=tol).R, converged=transport_ref)
    ms, p = _median_ms(lambda: compute_profile(stack, r, combine="symmetric"), reps)
    add("multipole", "symmetric stacking (D&J 2005)", ms, p.R, p.R_total,
        compute_profile(stack, r_mc, combine="symmetric").R)
    # multipole with a fixed number of image pairs
    for n_img in (0, 1, 2, 5, 10):
        ms, R = _median_ms(lambda: truncated_profile(stack, r, n_img), reps)
        tot = truncated_spectra(stack, np.array([0.0]), n_img).R_down[:, 0]
        add("multipole", f"{2 * n_img + 1} image pairs", ms, R, tot, truncated_profile(stack, r_mc, n_img))
    # naive 2-D grid FFT stacking (baseline)
    for n, h in ((128, 0.04), (256, 0.02)) if quick else ((128, 0.04), (256, 0.02), (256, 0.08), (512, 0.04)):
        ms, R = _median_ms(lambda: grid_fft_profile(stack, r, n, h), 1)
        r_tot = np.array([trapezoid(R[c] * 2 * np.pi * r, r) for c in range(3)])
        add("2D grid FFT", f"N={n}, h={h} mm (extent {n * h:g} mm)", ms, R, r_tot, grid_fft_profile(stack, r_mc, n, h))
    # spectral sampling and the RGB shortcut (error of the RGB total against 1 nm sampling)
    ref_rgb = skin_total_rgb(preset.skin, ColourSettings(1.0), model="multipole")
    for label, cs in (("5 nm", ColourSettings(5.0)), ("20 nm (default)", ColourSettings(20.0)),
                      ("40 nm", ColourSettings(40.0)), ("RGB shortcut", ColourSettings(rgb_shortcut=True))):
        from ..skin.spectral_profile import skin_profile

        ms, (rgb_prof, _) = _median_ms(lambda: skin_profile(preset.skin, settings=cs), reps)
        err = _rel(rgb_prof.R_total, ref_rgb)
        rows.append({"method": "spectral sampling", "setting": label, "time_ms": ms, "error_vs_converged": err,
                     "error_vs_mc": None, "delta_e2000": float(delta_e2000(rgb_prof.R_total, ref_rgb))})
        say(f"{'spectral sampling':<24}{label:<28}{ms:10.2f} ms   err_rgb {err:9.2e}")
    # Monte Carlo at several photon counts
    for photons in (10_000, 100_000) if quick else (10_000, 100_000, 300_000):
        t0 = time.perf_counter()
        m = simulate_stack(stack, photons, r_mc, seed=7)
        ms = (time.perf_counter() - t0) * 1e3
        add("Monte Carlo", f"{photons} photons", ms, None, m.R_total, m.R)
    rows.append({"method": "Monte Carlo", "setting": f"{photons_ref} photons (reference)", "time_ms": mc_ms,
                 "error_vs_converged": _rel(mc.R_total, conv.R_total), "error_vs_mc": 0.0,
                 "R_total_se_rel": float(np.max(mc.R_total_se / mc.R_total))})
    rows[-1]["profile_error_vs_mc"] = 0.0
    # model error of the converged multipole against MC
    rows.append({"method": "multipole", "setting": "converged (tol 1e-10)", "time_ms": float("nan"),
                 "error_vs_converged": 0.0, "error_vs_mc": _rel(conv.R_total, mc.R_total),
                 "profile_error_vs_mc": _rel(conv_mc.R, mc.R)})
    return rows


def pareto_plot(rows: list[dict], path: str) -> None:
    """Log–log time against error (vs converged and vs MC), Pareto front of each marked."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(12, 5))
    for ax, key in zip(axes, ("error_vs_converged", "error_vs_mc")):
        pts = [(r["time_ms"], r[key], r) for r in rows if r.get(key) and np.isfinite(r["time_ms"]) and r[key] > 0]
        methods = sorted({p[2]["method"] for p in pts})
        for mth in methods:
            xs = [p[0] for p in pts if p[2]["method"] == mth]
            ys = [p[1] for p in pts if p[2]["method"] == mth]
            ax.scatter(xs, ys, label=mth, s=30)
        front, best = [], math.inf
        for t, e, _ in sorted(pts, key=lambda p: p[0]):
            if e < best:
                front.append((t, e))
                best = e
        if front:
            ax.step(*zip(*front), where="post", color="k", lw=1, alpha=0.6, label="Pareto front")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("median time (ms, 2 cores)")
        ax.set_ylabel(key.replace("_", " "))
        ax.grid(True, which="both", alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle("Multilayer Skin: speed against error (fitzpatrick_iii, 450/550/650 nm)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
