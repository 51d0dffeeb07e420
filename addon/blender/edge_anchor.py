"""The shadow-edge anchor (issue #14): each model's bake rendered across a straight shadow edge in Cycles, against
the project's Monte Carlo of the same layered skin (needs bpy).

A flat skin slab under a collimated beam over the half-plane x > 0, air above (Fresnel in and out), the specular
layer of every model on and its highlight subtracted. The exact exitance is E(x) = ∫ R(r) over the lit half-plane
(:mod:`addon.physics.edge_response`), from the Monte Carlo's R(r) here; a model that blurs too little (BRDF only:
a step) or too much misses it near the edge. The skin is the preset at three wavelengths, one per RGB band
(:func:`addon.blender.render_job.band_coefficients`), so the Monte Carlo and the bakes see the same three media.
"""

from __future__ import annotations

import sys
import time

import numpy as np

from ..physics.edge_response import edge_difference, edge_exitance, edge_weights
from ..physics.layers import Stack, homogeneous_equivalent

#: Edge models and their labels (the bake models are those of the comparison frames).
EDGE_MODELS = {"brdf": "BRDF only", "dipole": "dipole bake", "multipole": "product bake",
               "default": "Random Walk (Skin), default radius"}
#: |x| window of the figure of merit (mm) and the bar the product's bake must clear.
WINDOW_MM, PASS_FRACTION = (0.1, 10.0), 0.03
#: Lit level (per incident flux) below which the edge renders get more samples (∝ 1/lit², at most 4×).
DARK_LIT = 0.15
#: Monte Carlo radii (mm): fine near the edge, out to where every skin preset has let its light out.
MC_RADII = np.concatenate([[0.0], np.geomspace(0.002, 60.0, 180)])


def rgb_stack(params, wavelengths_nm, roughness: float = 0.0) -> Stack:
    """The skin at three wavelengths as an R, G, B stack (air above, a surface of GGX ``roughness``), so a bake reads
    the channels as they are."""
    from ..skin.parameters import skin_stack

    st = skin_stack(params, wavelengths_nm)
    return Stack(st.layers, st.outside_eta, st.below_eta, channels=("R", "G", "B"), roughness=roughness)


def pixel_average(x_mm: np.ndarray, fn, pixel_mm: float, sub: int = 5) -> np.ndarray:
    """``fn(x)`` (C, Nx) averaged over each pixel of width ``pixel_mm`` centred on ``x_mm`` (box filter)."""
    offsets = ((np.arange(sub) + 0.5) / sub - 0.5) * pixel_mm
    return np.mean([fn(x_mm + o) for o in offsets], axis=0)


def photons_per_channel(stack: Stack, photons: int) -> list[int]:
    """``photons`` for the brightest channel and more for darker ones, ∝ 1/R_total (the classic multipole's, only to
    share the photons out): the edge's noise as a fraction of the lit level goes as 1/√(N R_total), and a dark
    channel's photons end their walks soonest (fitzpatrick_iii at 616/570/449 nm: 3.3/1.1/0.9 s per 60 000)."""
    from ..physics.profile import total_reflectance

    lit = np.maximum(total_reflectance(stack, "multipole"), 1e-3)
    return [int(photons * min(MAX_PHOTON_SHARE, float(lit.max() / v))) for v in lit]


#: At most this many times ``photons`` for one channel (:func:`photons_per_channel`).
MAX_PHOTON_SHARE = 4.0


def monte_carlo_edge(stack: Stack, x_mm: np.ndarray, pixel_mm: float, photons: int, seed: int) -> dict:
    """E(x) per unit incident irradiance from the Monte Carlo (pixel-averaged), its noise and lit level; ``photons``
    for the brightest channel (:func:`photons_per_channel`)."""
    from ..physics.montecarlo import simulate_stack

    ref = simulate_stack(stack, photons_per_channel(stack, photons), MC_RADII, seed=seed)
    entering = 1.0 - ref.R_specular
    E = pixel_average(x_mm, lambda x: edge_exitance(ref.r_mm, ref.R, ref.R_total, x), pixel_mm) * entering
    # noise: the bins' standard errors through the same linear map (independent bins)
    noise = np.sqrt(ref.R_se**2 @ (edge_weights(ref.r_mm, x_mm) ** 2).T)
    return {"E": E, "noise": entering * noise, "lit": ref.R_total * entering, "specular": ref.R_specular,
            "photons": ref.photons, "time_s": ref.timing_ms / 1e3}


def run_edge(params, wavelengths_nm, models, roughness: float, bake_model: str, samples: int = 256,
             seed: int = 0, photons: int = 100_000, columns: int = 320, rows: int = 16,
             half_width_mm: float = 10.5, quiet: bool = False, strip: tuple[int, int] = (0, 0)) -> dict:
    """Bake each of ``models`` (keys of :data:`EDGE_MODELS`) for the three-band skin, render it across the edge
    (``samples``, more for a dark skin: :data:`DARK_LIT`; ``strip``: more rows for the middle columns, see
    :func:`.cycles_harness.render_edge`), compare with the Monte Carlo. Returns the figure's data and the metrics
    (fractions of the Monte Carlo's lit level, per channel)."""
    from ..bake.bake import bake
    from . import render_scene as S
    from .cycles_harness import render_edge, specular_twin_material

    t0 = time.time()
    stack = rgb_stack(params, wavelengths_nm, roughness)  # the Monte Carlo's light leaves through the rough face
    pixel = 2.0 * half_width_mm / columns
    x = -half_width_mm + (np.arange(columns) + 0.5) * pixel
    mc = monte_carlo_edge(stack, x, pixel, photons, seed + 11)
    # the render's noise as a fraction of the lit level grows as the skin darkens: up to 4x the samples below
    # DARK_LIT, so a dark skin's edge is resolved as well as a fair one's
    samples = int(samples * min(4.0, max(1.0, (DARK_LIT / float(np.min(mc["lit"]))) ** 2)))
    ior = float(stack.layers[0].eta)
    out = {"x_mm": x, "mc": mc, "models": {}, "wavelengths_nm": list(wavelengths_nm), "samples": samples,
           "pixel_mm": pixel, "rows": rows, "strip": list(strip), "window_mm": list(WINDOW_MM),
           "pass_fraction": PASS_FRACTION}
    targets = {}
    for model in models:
        if model in ("multipole", "dipole"):
            src = stack if model == "multipole" else homogeneous_equivalent(stack)
            res = bake(src, "stack", max_lobes=1, model=bake_model if model == "multipole" else "dipole",
                       roughness=roughness)
            targets[model] = res
    for model in models:
        t1 = time.time()
        if model == "brdf":
            rgb = targets["multipole"].target_R_total if "multipole" in targets else None
            if rgb is None:
                rgb = bake(stack, "stack", max_lobes=1, model=bake_model, roughness=roughness).target_R_total
            make = lambda rgb=rgb: S.diffuse_material("BRDF", rgb, roughness)  # noqa: E731
        elif model == "default":
            rgb = mc["lit"] / (1.0 - mc["specular"])  # the colour a user picks: the skin's own total
            make = lambda rgb=rgb: S.default_skin_material("Default skin", rgb, roughness, ior,  # noqa: E731
                                                           S.MM_PER_UNIT)  # the frames' scene: 100 mm per unit
        else:
            make = lambda m=model: S.baked_material(EDGE_MODELS[m], targets[m].to_json(), roughness, 1.0)  # noqa: E731
        xs, E, noise = render_edge(make, lambda: specular_twin_material("highlight", ior, roughness), half_width_mm,
                                   columns, rows, samples, seed, strip=tuple(strip))
        worst, floor = edge_difference(xs, E, mc["E"], mc["lit"], *WINDOW_MM, noise=noise)
        entry = {"label": EDGE_MODELS[model], "E": E, "noise": noise, "max_difference": worst,
                 "noise_fraction": floor, "render_s": round(time.time() - t1, 1)}
        if model in targets:  # what the model's own profile predicts (before Cycles)
            t = targets[model]
            entering = np.array(t.light_entering)
            entry["profile_E"] = pixel_average(
                xs, lambda xx, t=t: edge_exitance(t.target.r_mm, t.target.R, t.target.R_total, xx), pixel) \
                * entering[:, None]
        out["models"][model] = entry
        if not quiet:
            print(f"edge: {EDGE_MODELS[model]} max |ΔE(x)| "
                  + "/".join(f"{100 * v:.1f}" for v in entry["max_difference"]) + " % of the lit level "
                  f"({entry['render_s']:.0f} s)", file=sys.stderr, flush=True)
    out["total_s"] = round(time.time() - t0, 1)
    return out


def edge_metrics(edge: dict) -> dict:
    """The JSON part of :func:`run_edge` (numbers only)."""
    mc = edge["mc"]
    sel = (np.abs(edge["x_mm"]) >= WINDOW_MM[0]) & (np.abs(edge["x_mm"]) <= WINDOW_MM[1])
    mc_floor = mc["noise"][:, sel].max(axis=1) / mc["lit"]  # one set of photons: correlated across x, not binned
    out = {"wavelengths_nm": edge["wavelengths_nm"], "window_mm": edge["window_mm"], "samples": edge["samples"],
           "pixel_mm": edge["pixel_mm"], "pass_fraction": edge["pass_fraction"],
           "monte_carlo": {"photons": mc["photons"], "lit_level": mc["lit"].tolist(),
                           "noise_fraction": mc_floor.tolist(),
                           "time_s": round(mc["time_s"], 1)},
           "total_s": edge["total_s"], "models": {}}
    for m, d in edge["models"].items():
        out["models"][m] = {"label": d["label"], "max_difference": d["max_difference"].tolist(),
                            "worst": float(d["max_difference"].max()), "noise_fraction": d["noise_fraction"].tolist(),
                            "passes": bool(d["max_difference"].max() <= PASS_FRACTION), "render_s": d["render_s"]}
        if "profile_E" in d:
            out["models"][m]["profile_max_difference"] = edge_difference(
                edge["x_mm"], d["profile_E"], mc["E"], mc["lit"], *WINDOW_MM).tolist()
    return out


def edge_plot(path, edge: dict, title: str) -> None:
    """E(x) per channel: the Monte Carlo, each model's render (solid) and the product's profile (dashed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .image_io import write_png

    x = edge["x_mm"]
    colours = {"brdf": "tab:orange", "dipole": "tab:purple", "multipole": "tab:green", "default": "tab:gray"}
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.6), sharex=True)
    for c, ax in enumerate(axes):
        lit = edge["mc"]["lit"][c]
        ax.plot(x, edge["mc"]["E"][c] / lit, color="black", lw=2.2, label="Monte Carlo (exact)")
        for m, d in edge["models"].items():
            ax.plot(x, d["E"][c] / lit, color=colours.get(m, "tab:blue"), lw=1.0,
                    label=f"{d['label']}: {100 * d['max_difference'][c]:.1f} %")
            if m == "multipole" and "profile_E" in d:
                ax.plot(x, d["profile_E"][c] / lit, "--", color=colours[m], lw=0.8, label="product profile")
        ax.set_xscale("symlog", linthresh=0.1, linscale=0.5)
        ax.set_xlim(-WINDOW_MM[1], WINDOW_MM[1])
        ax.axvspan(-WINDOW_MM[0], WINDOW_MM[0], color="0.9")
        ax.set_title(f"{'RGB'[c]} ({edge['wavelengths_nm'][c]:g} nm)")
        ax.set_xlabel("distance from the shadow edge (mm; lit > 0)")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=6.5, loc="upper left")
    axes[0].set_ylabel("exitance / lit level")
    fig.suptitle(title + f" — max |difference| for 0.1 mm ≤ |x| ≤ 10 mm (pass ≤ {100 * PASS_FRACTION:g} %)",
                 fontsize=9)
    fig.tight_layout()
    fig.canvas.draw()
    rgba = np.asarray(fig.canvas.buffer_rgba(), dtype=np.float32) / 255.0
    plt.close(fig)
    write_png(path, rgba[..., :3])

