"""Dipole and multipole diffusion profiles of one slab, in frequency space and in r.

Frequency space uses the radial 2-D Fourier (Hankel) transform
``F(k) = ∫ f(r) J0(kr) 2πr dr`` with k in rad/mm. Every dipole term
``z (1 + σtr ρ) e^{−σtr ρ} / (4πρ³)`` transforms to ``½ sgn(z) e^{−|z| q}``,
``q = √(σtr² + k²)``, and the infinite image sum of the multipole is a
geometric series with a closed form (physics.md §2.2, §2.6). So a slab's
R̂(k), T̂(k) are exact, including the non-absorbing limit (R + T = 1).

Thin layers (d < ℓ) break the multipole: the real source lies below the
slab and R turns negative. Below ``THIN_LAYER_TAU = d/ℓ = 1.25`` the slab is
evaluated at d = 1.25 ℓ and weighted by the Beer–Lambert interaction
probability ``w = (1 − e^{−d/ℓ}) / (1 − e^{−1.25})``; the rest, ``1 − w``,
passes as an unscattered (collimated) beam, i.e. a constant in T̂(k). This is
the blend of pbrt-v2-skin's ``ComputeLayerProfile`` (which lerps R → 0 and
T → δ below 2ℓ) with a physically weighted, continuous factor; see
README "Physics notes" for the measured effect.

References
----------
- Jensen et al. (2001), "A Practical Model for Subsurface Light Transport".
- Donner & Jensen (2005), "Light Diffusion in Multi-Layered Translucent
  Materials", §3 (image sources for a slab with two boundaries).
- physics.md §2.1–§2.6 (image positions, transform, closed form).
"""

from __future__ import annotations

import numpy as np

#: Optical thickness d/ℓ below which a layer is blended towards transparency.
THIN_LAYER_TAU = 1.25
#: 2Pq below which the closed-form ratio is replaced by its q → 0 limit.
_SMALL = 1e-12


def _derived(sigma_a: np.ndarray, sigma_s_reduced: np.ndarray):
    st = sigma_a + sigma_s_reduced
    return st, sigma_s_reduced / st, 1.0 / (3.0 * st), np.sqrt(3.0 * sigma_a * st), 1.0 / st


def _image_pair(a, b, q, two_p):
    """(e^{−aq} − e^{−bq}) / (1 − e^{−2Pq}) without overflow; a, b, 2P ≥ 0 (C,1); q (C,N)."""
    delta = b - a
    lo = np.minimum(a, b)
    num = np.sign(delta) * np.exp(-lo * q) * -np.expm1(-np.abs(delta) * q)
    den = -np.expm1(-two_p * q)
    small = two_p * q < _SMALL
    with np.errstate(invalid="ignore", divide="ignore"):
        ratio = num / np.where(small, 1.0, den)
    return np.where(small, delta / two_p, ratio)


def thin_layer_weights(thickness_mm, mean_free_path: np.ndarray):
    """Effective thickness (mm) and interaction weight w of the thin-layer blend.

    Returns ``(d_eff, w)``: ``d_eff = max(d, 1.25 ℓ)``; ``w = 1`` for d ≥ 1.25ℓ,
    else ``(1 − e^{−d/ℓ}) / (1 − e^{−1.25})`` (→ 0 as d → 0, continuous at 1.25ℓ).
    """
    tau = thickness_mm / mean_free_path
    thin = tau < THIN_LAYER_TAU
    d_eff = np.where(thin, THIN_LAYER_TAU * mean_free_path, thickness_mm)
    w = np.where(thin, np.expm1(-tau) / np.expm1(-THIN_LAYER_TAU), 1.0)
    return d_eff, w


def slab_spectra(
    sigma_a: np.ndarray,
    sigma_s_reduced: np.ndarray,
    thickness_mm: float,
    a_top: float,
    a_bottom: float,
    k: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Closed-form multipole R̂(k), T̂(k) of a slab lit from the top face.

    Parameters
    ----------
    sigma_a, sigma_s_reduced
        Coefficients per channel, 1/mm, shape (C,).
    thickness_mm
        Slab thickness d (mm), or ``inf`` for a half-space (then the result
        is the Jensen dipole and T̂ = 0).
    a_top, a_bottom
        Boundary factors A of the lit face and of the opposite face. Swap
        them for light arriving from below.
    k
        Spatial frequencies (rad/mm), shape (N,).

    Returns
    -------
    R, T : ndarray (C, N)
        Diffuse reflectance and transmittance spectra (dimensionless; value at
        k = 0 is the total). T excludes the collimated part.
    t_collimated : ndarray (C,)
        Unscattered fraction passed straight through (thin-layer blend).
    """
    st, alb, diff, s_tr, ell = _derived(sigma_a, sigma_s_reduced)
    k = np.asarray(k, dtype=float)
    q = np.sqrt(s_tr[:, None] ** 2 + k[None, :] ** 2)
    zb0 = (2.0 * a_top * diff)[:, None]
    zbd = (2.0 * a_bottom * diff)[:, None]
    c = ell[:, None]
    if np.isinf(thickness_mm):
        r_hat = 0.5 * alb[:, None] * (np.exp(-c * q) + np.exp(-(c + 2.0 * zb0) * q))
        zeros = np.zeros_like(r_hat)
        return r_hat, zeros, np.zeros_like(alb)
    d_eff, w = thin_layer_weights(float(thickness_mm), ell)
    d = d_eff[:, None]
    two_p = 2.0 * (d + zb0 + zbd)
    amp = 0.5 * (w * alb)[:, None]
    r_hat = amp * (_image_pair(c, two_p - c, q, two_p) + _image_pair(c + 2 * zb0, two_p - c - 2 * zb0, q, two_p))
    t_hat = amp * (
        _image_pair(d - c, two_p - d + c, q, two_p) + _image_pair(d + 2 * zbd - c, d + c + 2 * zb0, q, two_p)
    )
    return r_hat, t_hat, 1.0 - w


def image_positions(thickness_mm: float, ell: float, zb0: float, zbd: float, n_images: int):
    """Signed depths of the real and virtual sources, i = −n … n (mm); physics.md §2.1."""
    i = np.arange(-n_images, n_images + 1, dtype=float)
    period = 2.0 * (thickness_mm + zb0 + zbd)
    return i * period + ell, i * period - ell - 2.0 * zb0


def _flux_kernel(z: np.ndarray, r: np.ndarray, s_tr: float) -> np.ndarray:
    """Signed normal flux of a point source at signed depth z: z(1+σtr ρ)e^{−σtr ρ}/(4πρ³)."""
    rho = np.sqrt(r[:, None] ** 2 + z[None, :] ** 2)
    with np.errstate(invalid="ignore", divide="ignore"):
        out = z[None, :] * (1.0 + s_tr * rho) * np.exp(-s_tr * rho) / (4.0 * np.pi * rho**3)
    return np.where(rho > 0, out, 0.0)


def slab_profile_images(
    sigma_a: float,
    sigma_s_reduced: float,
    thickness_mm: float,
    a_top: float,
    a_bottom: float,
    r_mm: np.ndarray,
    n_images: int,
) -> tuple[np.ndarray, np.ndarray]:
    """R(r), T(r) (1/mm²) of one channel by the truncated image sum in r-space.

    The classic evaluation of Donner & Jensen 2005 (2n + 1 dipole pairs), for
    d ≥ 1.25ℓ; used as an independent check of the frequency-space route and
    by the benchmark. ``thickness_mm = inf`` gives the Jensen dipole.
    """
    st, alb, diff, s_tr, ell = (float(x[0]) for x in _derived(np.array([sigma_a]), np.array([sigma_s_reduced])))
    zb0, zbd = 2.0 * a_top * diff, 2.0 * a_bottom * diff
    r = np.asarray(r_mm, dtype=float)
    if np.isinf(thickness_mm):
        zr, zv = np.array([ell]), np.array([-ell - 2.0 * zb0])
        R = alb * (_flux_kernel(zr, r, s_tr) - _flux_kernel(zv, r, s_tr)).sum(axis=1)
        return R, np.zeros_like(R)
    zr, zv = image_positions(thickness_mm, ell, zb0, zbd, n_images)
    R = alb * (_flux_kernel(zr, r, s_tr) - _flux_kernel(zv, r, s_tr)).sum(axis=1)
    d = thickness_mm
    T = alb * (_flux_kernel(d - zr, r, s_tr) - _flux_kernel(d - zv, r, s_tr)).sum(axis=1)
    return R, T


def slab_spectra_truncated(
    sigma_a: np.ndarray,
    sigma_s_reduced: np.ndarray,
    thickness_mm: float,
    a_top: float,
    a_bottom: float,
    k: np.ndarray,
    n_images: int,
) -> tuple[np.ndarray, np.ndarray]:
    """R̂(k), T̂(k) from the truncated sum of 2n + 1 dipole pairs (the classic evaluation; benchmark only)."""
    st, alb, diff, s_tr, ell = _derived(sigma_a, sigma_s_reduced)
    q = np.sqrt(s_tr[:, None] ** 2 + np.asarray(k, dtype=float)[None, :] ** 2)
    R = np.zeros_like(q)
    T = np.zeros_like(q)
    d = float(thickness_mm)
    for c in range(st.size):
        zb0, zbd = 2 * a_top * diff[c], 2 * a_bottom * diff[c]
        zr, zv = image_positions(d, ell[c], zb0, zbd, n_images)
        for z_list, sign in ((zr, 1.0), (zv, -1.0)):
            for z in z_list:
                R[c] += sign * 0.5 * alb[c] * np.sign(z) * np.exp(-abs(z) * q[c])
                T[c] += sign * 0.5 * alb[c] * np.sign(d - z) * np.exp(-abs(d - z) * q[c])
    return R, T
