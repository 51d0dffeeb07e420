"""Diffuse Fresnel reflectance and the diffusion boundary factor A.

References
----------
- Egan, W. G. & Hilgeman, T. W. (1979). *Optical Properties of Inhomogeneous
  Materials*. Polynomial fits of the diffuse Fresnel reflectance, as used by
  Jensen et al. 2001 (eq. 5) and Donner & Jensen 2005.
- physics.md §1.3 (verification table: the fits are within ±0.0016 of the
  exact integral for η ∈ [0.5, 2]).
"""

from __future__ import annotations

import numpy as np

#: |η − 1| below which the boundary is treated as index-matched (F_dr = 0, A = 1).
ETA_MATCHED_TOL = 1e-6
#: Range of η where the Egan–Hilgeman fits are used; outside it they leave
#: [0, 1) (e.g. η = 0.1 gives F_dr = 37), so the exact integral is used.
FIT_RANGE = (0.5, 2.0)


def fresnel_unpolarised(cos_i: np.ndarray, eta: float) -> np.ndarray:
    """Unpolarised Fresnel reflectance for light inside a medium of relative index η.

    ``eta`` = n_inside / n_outside; ``cos_i`` is the cosine of the angle of
    incidence inside. Total internal reflection gives 1.
    """
    cos_i = np.clip(np.asarray(cos_i, dtype=float), 0.0, 1.0)
    sin_t2 = eta**2 * (1.0 - cos_i**2)
    out = np.ones_like(cos_i)
    ok = sin_t2 < 1.0
    ci = cos_i[ok]
    ct = np.sqrt(1.0 - sin_t2[ok])
    rs = (eta * ci - ct) / (eta * ci + ct)
    rp = (ci - eta * ct) / (ci + eta * ct)
    out[ok] = 0.5 * (rs**2 + rp**2)
    return out


def diffuse_fresnel_reflectance_exact(eta: float) -> float:
    """F_dr = ∫₀¹ F_r(μ) 2μ dμ by Gauss–Legendre quadrature (exact to ~1e-10)."""
    from scipy import integrate

    if abs(eta - 1.0) < ETA_MATCHED_TOL:
        return 0.0
    val, _ = integrate.quad(
        lambda mu: float(fresnel_unpolarised(np.array([mu]), eta)[0]) * 2.0 * mu,
        0.0,
        1.0,
        points=[np.sqrt(max(0.0, 1.0 - 1.0 / eta**2))] if eta > 1 else None,
        limit=200,
    )
    return val


def diffuse_fresnel_reflectance(eta: float) -> float:
    """Diffuse (cosine-weighted) Fresnel reflectance F_dr seen from inside.

    Parameters
    ----------
    eta
        Relative index n_inside / n_outside (> 0).

    Returns
    -------
    float
        F_dr in [0, 1). Exactly 0 for an index-matched boundary; the
        Egan–Hilgeman η ≥ 1 and η < 1 fits inside :data:`FIT_RANGE`, the
        exact hemispherical integral outside it.
    """
    eta = float(eta)
    if not np.isfinite(eta) or eta <= 0.0:
        raise ValueError(f"relative index must be finite and > 0, got {eta!r}")
    if abs(eta - 1.0) < ETA_MATCHED_TOL:
        return 0.0
    if not FIT_RANGE[0] <= eta <= FIT_RANGE[1]:
        return diffuse_fresnel_reflectance_exact(eta)
    if eta >= 1.0:
        return -1.440 / eta**2 + 0.710 / eta + 0.668 + 0.0636 * eta
    return -0.4399 + 0.7099 / eta - 0.3319 / eta**2 + 0.0636 / eta**3


def boundary_factor(eta: float) -> float:
    """Internal-reflection factor A = (1 + F_dr) / (1 − F_dr) (dimensionless, ≥ ~1)."""
    f = diffuse_fresnel_reflectance(eta)
    return (1.0 + f) / (1.0 - f)
