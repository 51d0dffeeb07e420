"""How fine must the spectrum be sampled? ΔE2000 of total-reflectance colour vs 1 nm, and cost.

Used to choose :data:`spectral_profile.DEFAULT_STEP_NM` and to print the README
table (``multilayer-skin spectral-error``).
"""

from __future__ import annotations

import time

import numpy as np

from ..skin.colour_pipeline import delta_e2000
from ..skin.parameters import SkinParameters
from ..skin.spectral_profile import ColourSettings, skin_profile, skin_total_rgb

STEPS_NM = (1.0, 2.0, 5.0, 10.0, 20.0, 40.0)
DELTA_E_LIMIT = 0.5


def _median_ms(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t0) * 1e3)
    return float(np.median(times))


def sampling_table(skins: dict[str, SkinParameters], working_space: str = "Linear Rec.709",
                   illuminant: str = "D65", repeats: int = 5) -> list[dict]:
    """Rows {setting, wavelengths, max_delta_e, mean_delta_e, profile_ms} over the given skins."""
    ref = {n: skin_total_rgb(p, ColourSettings(1.0, illuminant, working_space), model="multipole") for n, p in skins.items()}
    settings = [(f"{s:g} nm", ColourSettings(s, illuminant, working_space)) for s in STEPS_NM]
    settings.append(("RGB shortcut", ColourSettings(illuminant=illuminant, working_space=working_space, rgb_shortcut=True)))
    first = next(iter(skins.values()))
    rows = []
    for label, cs in settings:
        de = np.array([float(delta_e2000(skin_total_rgb(p, cs, model="multipole"), ref[n], working_space))
                       for n, p in skins.items()])
        ms = _median_ms(lambda: skin_profile(first, settings=cs), repeats)
        rows.append({"setting": label, "wavelengths": int(cs.wavelengths().size), "max_delta_e": float(de.max()),
                     "mean_delta_e": float(de.mean()), "profile_ms": ms,
                     "per_preset": {n: float(d) for n, d in zip(skins, de)}})
    return rows


def cheapest_within(rows: list[dict], limit: float = DELTA_E_LIMIT) -> dict:
    """The row with the fewest wavelengths whose worst ΔE2000 is below ``limit``."""
    ok = [r for r in rows if r["max_delta_e"] < limit]
    return min(ok, key=lambda r: r["wavelengths"])
