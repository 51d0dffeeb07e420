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

import math
from functools import lru_cache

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


@lru_cache(maxsize=256)
def rough_dielectric_reflectance(eta: float, roughness: float, mu: float = 1.0, n: int = 96) -> float:
    """Directional albedo E(μ) of a rough dielectric surface seen from outside: the share of a collimated beam at
    cos θ = ``mu`` that the surface reflects (GGX microfacets with α = ``roughness``², height-correlated Smith
    shadowing, single scattering), so 1 − E is the light entering the skin.

    E = ∫ D(h) F(o·h) G₂(o, i) (o·h) / μ dω_h over the microfacet normals h whose mirror direction i leaves the
    surface (f_r = D F G₂ / (4 μ μᵢ) and dωᵢ = 4 (o·h) dω_h). Gauss–Legendre in cos θ_h and φ_h (``n`` × ``n``,
    ~1e-5). ``roughness`` → 0 gives the smooth Fresnel reflectance F(μ). ``eta``: n_skin / n_outside.
    """
    return _rough_split(eta, roughness, mu, n, inside=False)[0]


def rough_internal_reflectance(eta: float, roughness: float, mu: float, n: int = 96) -> float:
    """The share of light inside the skin (cos θ = ``mu`` to the normal) that its rough surface reflects back in,
    of what it does not lose to shadowing: E_r / (E_r + E_t), with E_r as in :func:`rough_dielectric_reflectance`
    but the microfacet Fresnel from inside (total internal reflection, :func:`fresnel_unpolarised`) and
    E_t = ∫ D (1 − F) G₂(o, t) (o·h) / μ dω_h through the facets that refract (t: Snell at each facet; the BTDF's
    Jacobian cancels as E_r's does). A smooth surface (``roughness`` → 0) gives F(μ): 1 beyond the critical angle,
    where a rough one lets part of the light out."""
    r, t = _rough_split(eta, roughness, mu, n, inside=True)
    return r / (r + t) if r + t > 0 else 1.0


def _rough_split(eta: float, roughness: float, mu, n: int, inside: bool):
    """(E_r, E_t) of the GGX dielectric for a beam at cos θ = ``mu`` from outside or from inside; ``mu`` a float
    (floats returned) or an array (arrays of its shape, evaluated in one pass)."""
    eta, roughness = float(eta), float(roughness)
    scalar = np.ndim(mu) == 0
    mu = np.atleast_1d(np.asarray(mu, dtype=float))
    if not (np.isfinite(eta) and eta > 0):
        raise ValueError(f"relative index must be finite and > 0, got {eta!r}")
    if not 0.0 <= roughness <= 1.0:
        raise ValueError(f"roughness must be in [0, 1], got {roughness!r}")
    if not np.all((mu > 0.0) & (mu <= 1.0)):
        raise ValueError(f"mu must be in (0, 1], got {mu.tolist() if mu.size > 1 else float(mu[0])!r}")
    fresnel = fresnel_unpolarised if inside else fresnel_outside
    alpha = roughness**2
    if alpha < 1e-4:
        f = fresnel(mu, eta)
        return (float(f[0]), 1.0 - float(f[0])) if scalar else (f, 1.0 - f)
    a2 = alpha * alpha
    # D is concentrated near the normal for small α: integrate in t ∈ (0, 1) with tan²θ_h = α² t / (1 − t)
    t, wt = np.polynomial.legendre.leggauss(n)
    t, wt = 0.5 * (t + 1.0), 0.5 * wt
    tan2 = a2 * t / (1.0 - t)
    cos_h = 1.0 / np.sqrt(1.0 + tan2)
    d_cos = 0.5 * a2 / ((1.0 - t) ** 2) * cos_h**3  # |d cos θ_h / dt|; dω_h = |d cos θ_h| dφ_h
    D = 1.0 / (np.pi * a2 * cos_h**4 * (1.0 + tan2 / a2) ** 2)
    p, wp = np.polynomial.legendre.leggauss(max(n // 2, 1))  # φ_h on [0, π]: the integrand is even in φ_h
    phi, wp = 0.5 * np.pi * (p + 1.0), np.pi * wp
    sin_h = np.sqrt(np.maximum(0.0, 1.0 - cos_h**2))
    hx = sin_h[:, None] * np.cos(phi)[None, :]
    hz = np.broadcast_to(cos_h[:, None], hx.shape)
    m = mu[:, None, None]  # o = (sin θ_o, 0, μ), one per leading index
    oh = np.sqrt(np.maximum(0.0, 1.0 - m * m)) * hx[None] + m * hz[None]
    i_z = 2.0 * oh * hz[None] - m

    def lam(cos_t):
        c = np.clip(np.abs(cos_t), 1e-12, 1.0)
        return 0.5 * (-1.0 + np.sqrt(1.0 + a2 * (1.0 - c * c) / (c * c)))

    F = fresnel(np.clip(oh, 0.0, 1.0).ravel(), eta).reshape(oh.shape)
    measure = ((wt * d_cos)[:, None] * wp[None, :])[None]
    ok = (oh > 0) & (i_z > 0)
    Dm = D[None, :, None]
    e_r = np.where(ok, Dm * F * oh / m / (1.0 + lam(m) + lam(i_z)), 0.0)
    # refraction at each facet: relative index from o's side to the other (η inside, 1/η from outside)
    rel = eta if inside else 1.0 / eta
    k = 1.0 - rel * rel * (1.0 - np.clip(oh, 0.0, 1.0) ** 2)
    t_z = -rel * m + (rel * oh - np.sqrt(np.maximum(k, 0.0))) * hz[None]
    through = (oh > 0) & (k > 0) & (t_z < 0)
    e_t = np.where(through, Dm * (1.0 - F) * oh / m / (1.0 + lam(m) + lam(t_z)), 0.0)
    r, tr = np.sum(e_r * measure, axis=(1, 2)), np.sum(e_t * measure, axis=(1, 2))
    return (float(r[0]), float(tr[0])) if scalar else (r, tr)


def rough_internal_reflectances(eta: float, roughness: float, mu: np.ndarray, n: int = 96) -> np.ndarray:
    """:func:`rough_internal_reflectance` at every cosine of ``mu`` (one vectorised pass)."""
    r, t = _rough_split(eta, roughness, np.asarray(mu, dtype=float), n, inside=True)
    total = r + t
    return np.divide(r, total, out=np.ones_like(r), where=total > 0)


#: Cosines on which :func:`rough_exit_table` tabulates the rough face: uniform on (0, 1] plus a cluster within
#: ±0.15 of the critical cosine, where the reflectance falls from nearly 1 to its near-normal value.
EXIT_TABLE_UNIFORM, EXIT_TABLE_CLUSTER = 129, 97


@lru_cache(maxsize=16)
def rough_exit_table(eta: float, roughness: float) -> tuple[np.ndarray, np.ndarray]:
    """(μ nodes, internal reflectance there) of the rough top face (η = n_inside / n_outside), for interpolation
    (monotone cubic in μ, :func:`rough_exit_reflectance`)."""
    mu = np.linspace(0.0, 1.0, EXIT_TABLE_UNIFORM)[1:]
    if eta > 1.0:
        mu_c = math.sqrt(1.0 - 1.0 / (eta * eta))
        mu = np.concatenate([mu, np.linspace(max(mu_c - 0.15, 1e-3), min(mu_c + 0.15, 1.0), EXIT_TABLE_CLUSTER),
                             [mu_c]])
    mu = np.unique(np.concatenate([[1e-4], mu]))
    return mu, rough_internal_reflectances(eta, roughness, mu)


def rough_exit_reflectance(cos_i: np.ndarray, eta: float, roughness: float) -> np.ndarray:
    """Internal reflectance of the top face at the cosines ``cos_i`` (> 0): the smooth Fresnel value
    (:func:`fresnel_unpolarised`) at roughness 0, else :func:`rough_exit_table` interpolated."""
    cos_i = np.asarray(cos_i, dtype=float)
    if roughness <= 0.0:
        return fresnel_unpolarised(cos_i, eta)
    x0, h, F = _exit_dense(float(eta), float(roughness))
    u = np.clip((cos_i - x0) / h, 0.0, F.size - 1.000001)  # a uniform grid: the node by arithmetic, no search
    i = u.astype(np.intp)
    t = u - i
    return F[i] * (1.0 - t) + F[i + 1] * t


#: Cosines of the dense resampling of :func:`rough_exit_table` that :func:`rough_exit_reflectance` interpolates
#: linearly (as exact as the monotone cubic through the table, at the cost of a table lookup).
EXIT_DENSE = 4097


@lru_cache(maxsize=16)
def _exit_dense(eta: float, roughness: float) -> tuple[float, float, np.ndarray]:
    """(first cosine, spacing, reflectance) on :data:`EXIT_DENSE` uniform cosines up to 1."""
    from scipy.interpolate import PchipInterpolator

    mu, F = rough_exit_table(eta, roughness)
    dense = np.linspace(mu[0], 1.0, EXIT_DENSE)
    return float(mu[0]), float(dense[1] - dense[0]), PchipInterpolator(mu, F)(dense)


def fresnel_outside(cos_i: np.ndarray, eta: float) -> np.ndarray:
    """Unpolarised Fresnel reflectance of light arriving from outside (index 1) on a medium of relative index η."""
    return fresnel_unpolarised(cos_i, 1.0 / eta)
