"""Model error against the Monte Carlo reference, for every skin preset at several wavelengths.

For each preset, wavelength and anisotropy (the preset's g = 0.8, and its
similarity equivalent g = 0 with σs = σs′) the Monte Carlo gives totals and
R(r) at radii from 2ℓ_d (ℓ_d: transport mean free path of the dermis) out to
where R falls below 1e-4 of its peak. Each model's error is reported as the
relative error of the total and the worst relative error over those radii.
"""

from __future__ import annotations

import numpy as np

from ..errors import InputError
from ..physics.layers import Layer, Stack, homogeneous_equivalent
from ..physics.models import get_model
from ..physics.montecarlo import simulate_stack
from ..physics.profile import compute_profile
from ..skin.parameters import skin_stack
from ..skin.presets import load_library

ACCURACY_NM = (450.0, 550.0, 650.0)
MODELS = (("dipole", "aware"), ("multipole", "symmetric"), ("multipole", "aware"), ("multipole-ad", "aware"),
          ("pbd", "aware"), ("pbd-ad", "aware"), ("transport", "aware"))


def with_anisotropy(stack: Stack, g: float) -> Stack:
    """Same σa, σs′; σs = σs′/(1 − g) with anisotropy g (g = 0: the similarity equivalent)."""
    layers = tuple(Layer.create(L.sigma_a, sigma_s=L.sigma_s_reduced / (1 - g), g=np.full(L.channels, g),
                                thickness_mm=L.thickness_mm, eta=L.eta, name=L.name) for L in stack.layers)
    return Stack(layers, stack.outside_eta, stack.below_eta, stack.channels, stack.wavelengths_nm)


def radii_for(stack: Stack, c: int) -> np.ndarray:
    prof = compute_profile(Stack(tuple(Layer.create(L.sigma_a[c:c + 1], L.sigma_s_reduced[c:c + 1], L.thickness_mm,
                                                    L.eta, L.name) for L in stack.layers),
                                 stack.outside_eta, stack.below_eta))
    ell_d = float(stack.layers[-1].mean_free_path[c])
    r_end = float(prof.r_mm[prof.R[0] > 1e-4 * prof.R[0].max()].max())
    return np.geomspace(2 * ell_d, max(r_end, 4 * ell_d), 8)


def accuracy_rows(photons: int = 200_000, presets: list[str] | None = None, seed: int = 5,
                  progress=None, wavelengths_nm=None, anisotropies=None) -> list[dict]:
    """One row per (preset, wavelength, g, model): ``total_error``, ``profile_error`` vs the Monte Carlo.

    ``wavelengths_nm`` / ``anisotropies`` pick cases of the table (subsets of :data:`ACCURACY_NM` and
    (0.8, 0.0)); a farm runs one case per task with the same numbers the whole table gives.
    """
    for value, allowed, flag in ((wavelengths_nm, ACCURACY_NM, "--wavelengths-nm"), (anisotropies, (0.8, 0.0), "--g")):
        if value is not None and (not value or any(v not in allowed for v in value)):
            raise InputError(f"cases are {', '.join(f'{a:g}' for a in allowed)}; got {list(value)}", where=flag)
    say = progress or (lambda s: None)
    lib = load_library()
    names = presets or [p.name for p in lib.presets.values() if p.kind == "skin"]
    rows = []
    for name in names:
        base = skin_stack(lib.get(name).skin, ACCURACY_NM)
        for g in (0.8, 0.0):
            if anisotropies is not None and g not in anisotropies:
                continue
            stack = with_anisotropy(base, g)
            for c, lam in enumerate(ACCURACY_NM):
                if wavelengths_nm is not None and lam not in wavelengths_nm:
                    continue
                one = Stack(tuple(Layer.create(L.sigma_a[c:c + 1], sigma_s=L.sigma_s_reduced[c:c + 1] / (1 - g),
                                               g=[g], thickness_mm=L.thickness_mm, eta=L.eta, name=L.name)
                                  for L in stack.layers), stack.outside_eta, stack.below_eta)
                r = radii_for(stack, c)
                mc = simulate_stack(one, photons, r, seed=seed)
                for model, combine in MODELS:
                    one_layer = get_model(model).supports.one_semi_infinite_layer
                    target = homogeneous_equivalent(one) if one_layer else one
                    p = compute_profile(target, r, model=model, combine=combine)
                    ok = mc.R[0] > 20 * mc.R_se[0]  # radii where the MC is good to 5 %
                    rows.append({
                        "preset": name, "wavelength_nm": lam, "g": g, "model": model, "combine": combine,
                        "mc_R_total": float(mc.R_total[0]), "mc_R_total_se": float(mc.R_total_se[0]),
                        "R_total": float(p.R_total[0]),
                        "total_error": float(p.R_total[0] / mc.R_total[0] - 1),
                        "profile_error": float(np.max(np.abs(p.R[0][ok] / mc.R[0][ok] - 1))) if ok.any() else None,
                        "r_range_mm": [float(r[0]), float(r[-1])],
                    })
                say(f"{name} {lam:g} nm g={g}: MC {mc.R_total[0]:.4f} ± {mc.R_total_se[0]:.4f}")
    return rows


def summary(rows: list[dict]) -> list[dict]:
    """Worst and mean |error| per (model, combine, g)."""
    out = []
    for model, combine in MODELS:
        for g in (0.8, 0.0):
            sel = [r for r in rows if r["model"] == model and r["combine"] == combine and r["g"] == g]
            if not sel:
                continue
            te = np.array([abs(r["total_error"]) for r in sel])
            pe = np.array([r["profile_error"] for r in sel if r["profile_error"] is not None])
            out.append({"model": model, "combine": combine, "g": g, "max_total_error": float(te.max()),
                        "mean_total_error": float(te.mean()), "max_profile_error": float(pe.max()) if pe.size else None,
                        "median_profile_error": float(np.median(pe)) if pe.size else None, "cases": len(sel)})
    return out
