"""Shared helpers for the tests: independent reference formulas (not imported from the code under test)."""

from __future__ import annotations

import math
import os
import tempfile

import numpy as np

# generated physics tables (addon/physics/halfspace_table.py) go to a folder of this run, not the user's cache
os.environ.setdefault("MULTILAYER_SKIN_CACHE", tempfile.mkdtemp(prefix="mls-test-cache-"))


def fdr_egan_hilgeman(eta: float) -> float:
    """Diffuse Fresnel reflectance, Egan & Hilgeman fits as printed in physics.md §1.3."""
    if eta == 1.0:
        return 0.0
    if eta >= 1:
        return -1.440 / eta**2 + 0.710 / eta + 0.668 + 0.0636 * eta
    return -0.4399 + 0.7099 / eta - 0.3319 / eta**2 + 0.0636 / eta**3


def jensen_total(sigma_a: float, sigma_s_reduced: float, eta: float) -> float:
    """Jensen et al. 2001 closed-form total diffuse reflectance (physics.md §1.4)."""
    alb = sigma_s_reduced / (sigma_a + sigma_s_reduced)
    f = fdr_egan_hilgeman(eta)
    a = (1 + f) / (1 - f)
    s = math.sqrt(3 * (1 - alb))
    return alb / 2 * (1 + math.exp(-4 / 3 * a * s)) * math.exp(-s)


def jensen_profile(sigma_a: float, sigma_s_reduced: float, eta: float, r: np.ndarray) -> np.ndarray:
    """Jensen 2001 dipole R_d(r) in 1/mm² (physics.md §1.2), written out independently."""
    st = sigma_a + sigma_s_reduced
    alb = sigma_s_reduced / st
    s_tr = math.sqrt(3 * sigma_a * st)
    f = fdr_egan_hilgeman(eta)
    a = (1 + f) / (1 - f)
    zr = 1 / st
    zv = zr + 4 * a / (3 * st)
    dr = np.sqrt(r**2 + zr**2)
    dv = np.sqrt(r**2 + zv**2)
    return alb / (4 * np.pi) * (
        zr * (1 + s_tr * dr) * np.exp(-s_tr * dr) / dr**3 + zv * (1 + s_tr * dv) * np.exp(-s_tr * dv) / dv**3
    )


def slab_totals_by_images(sa: float, ssr: float, d: float, eta_top: float, eta_bot: float, n: int = 4000):
    """Multipole totals (R, T) at k = 0 by a long truncated image sum (D&J 2005 positions)."""
    st = sa + ssr
    alb = ssr / st
    D = 1 / (3 * st)
    s_tr = math.sqrt(3 * sa * st)
    a0 = (1 + fdr_egan_hilgeman(eta_top)) / (1 - fdr_egan_hilgeman(eta_top))
    ad = (1 + fdr_egan_hilgeman(eta_bot)) / (1 - fdr_egan_hilgeman(eta_bot))
    zb0, zbd, ell = 2 * a0 * D, 2 * ad * D, 1 / st
    i = np.arange(-n, n + 1)
    zr = 2 * i * (d + zb0 + zbd) + ell
    zv = 2 * i * (d + zb0 + zbd) - ell - 2 * zb0
    term = lambda z: 0.5 * np.sign(z) * np.exp(-np.abs(z) * s_tr)  # noqa: E731
    R = alb * np.sum(term(zr) - term(zv))
    T = alb * np.sum(term(d - zr) - term(d - zv))
    return float(R), float(T)
