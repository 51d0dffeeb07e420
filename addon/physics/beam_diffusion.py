"""Photon beam diffusion (PBD) for layers, in frequency space, plus single scattering.

The multipole puts all light that enters a layer into one point source one
transport mean free path deep. Photon beam diffusion (Habel, Christensen &
Jarosz 2013; pbrt-v3 ``BeamDiffusionMS``) spreads the sources along the
refracted beam, uses Grosjean's diffusion coefficient
``D_G = (2σa + σs′)/(3σt′²)`` and takes the exitance as ``C_φ φ + C_E j``
with the boundary from the Fresnel moments, ``A = (1 + 3C₂)/(1 − 2C₁)``.

Forward scattering (g > 0) is treated with the δ-Eddington split rather than
the similarity relation alone: a fraction f = g² of the phase function is a
forward δ, so the beam decays with ``σt* = σa + (1 − g²)σs``, sources have
strength ``α* = (1 − g²)σs/σt*`` and the residual anisotropy
``g* = g/(1 + g)`` displaces each source ``3 D g* ≈ g*/σt′`` deeper (the P1
image of an anisotropic source). With g = 0 this is plain PBD. Each source
is weighted ``α*·α′`` (pbrt-v3 weights ``ρ′²``).

Habel's near-source factor ``κ = 1 − e^{−2σt′(d_r + z_r)}`` (it keeps the
diffusion term from re-counting single scattering) multiplies the real
source's kernel by ``e^{−2σt′ d_r}``, which is a point-source kernel with
attenuation ``σtr + 2σt′``; that form is used here for both images, so κ has
a closed form in k too.

The whole stack is solved at once (:func:`layered_spectra_beam`: the
diffusion equation per k in every layer, fluence and flux continuous at
interfaces, φ = 0 at the extrapolated outer boundaries); one slab can also
be evaluated by the closed-form image series of :mod:`.multipole`
(:func:`slab_spectra_beam`, the second method the tests compare with).
The depth integrals of the beam are analytic:
``∫₀^L σ e^{−σc} e^{−(a+c)q} dc = σ e^{−aq}(1 − e^{−(σ+q)L})/(σ + q)`` and
``∫₀^L σ e^{−σc} e^{−(b−c)q} dc = σ (e^{−(b−L)q − σL} − e^{−bq})/(q − σ)``.
The beam that leaves the stack before it scatters is the collimated part of
T. Unlike the multipole, every source lies inside the medium, so thin
layers need no special case.

Single scattering (exact, pbrt-v3 ``BeamDiffusionSS`` with the real σs and
g) is added for the top layer in r-space by :func:`single_scattering`.

References
----------
- Habel, Christensen & Jarosz (2013), "Photon Beam Diffusion: A Hybrid Monte
  Carlo Method for Subsurface Scattering", EGSR.
- Pharr, Jakob & Humphreys, pbrt-v3 ``bssrdf.cpp`` (BeamDiffusionMS/SS).
- Joseph, Wiscombe & Weinman (1976), "The delta-Eddington approximation for
  radiative flux transfer", J. Atmos. Sci. 33.
- Kienle et al. (1998), "Noninvasive determination of the optical properties of
  two-layered turbid media", Appl. Opt. 37 (interface conditions).
- physics.md §1.6 (variants), §2.1 (image positions).
"""

from __future__ import annotations

import math
import threading
from collections import OrderedDict
from functools import lru_cache

import numpy as np

from .blas import one_blas_thread
from .fresnel import fresnel_unpolarised, rough_exit_reflectance
from .lagrange import UniformRuns, cubic_weights, evaluate_runs, run_nodes, stencil, uniform_runs

_SMALL = 1e-9
#: Smallest q = √(σtr² + k²) used, in units of σt′ (σa = 0 at k = 0).
Q_FLOOR = 1e-7


@lru_cache(maxsize=256)
def fresnel_moments(eta: float) -> tuple[float, float]:
    """(C₁, C₂) = ∫₀¹ F_r(μ) μⁱ dμ for light inside a medium of relative index η (n_in/n_out)."""
    if abs(eta - 1.0) < 1e-12:
        return 0.0, 0.0
    x, w = np.polynomial.legendre.leggauss(200)
    mu_c = float(np.sqrt(max(0.0, 1.0 - 1.0 / eta**2))) if eta > 1 else 0.0
    c1 = c2 = 0.0
    for lo, hi in ((0.0, mu_c), (mu_c, 1.0)):  # F_r has a kink at the critical angle
        if hi <= lo:
            continue
        mu = 0.5 * (hi - lo) * x + 0.5 * (hi + lo)
        f = fresnel_unpolarised(mu, eta) * 0.5 * (hi - lo) * w
        c1 += float(np.sum(f * mu))
        c2 += float(np.sum(f * mu * mu))
    return c1, c2


def boundary_terms(eta: float) -> tuple[float, float, float]:
    """(A, C_φ, C_E) of a face with relative index η: A = (1+3C₂)/(1−2C₁), C_φ = (1−2C₁)/4, C_E = (1−3C₂)/2."""
    c1, c2 = fresnel_moments(float(eta))
    return (1 + 3 * c2) / (1 - 2 * c1), 0.25 * (1 - 2 * c1), 0.5 * (1 - 3 * c2)


def _near(a, s, length, q):
    """∫₀^L s e^{−sc} e^{−(a + c) q} dc for a ≥ 0; L = inf allowed."""
    if np.all(np.isinf(length)):
        return s * np.exp(-a * q) / (s + q)
    return s * np.exp(-a * q) * -np.expm1(-(s + q) * length) / (s + q)


def _far(b, s, length, q):
    """∫₀^L s e^{−sc} e^{−(b − c) q} dc for b ≥ L, stable through q = s."""
    x = (q - s) * length
    small = np.abs(x) < _SMALL
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        big = (np.exp(-(b - length) * q - s * length) - np.exp(-b * q)) / np.where(small, 1.0, q - s)
    return s * np.where(small, length * np.exp(-b * q) * (1 + 0.5 * x), big)


def _kappa(z, s, length, w, st, q2, D, zb0, cp, ce):
    """Habel's κ part of the top-face exitance for one run of sources (depth z, beam σ s, length, weight w).

    The kernel times e^{−2σt′(d_r + z_r)} is a kernel with σtr + 2σt′ (``q2``);
    its depth integral carries the extra e^{−2σt′ c}, i.e. a beam of σ s + 2σt′.
    """
    sk = s + 2 * st
    fac = w * np.exp(-2 * st * z) * s / sk
    k_a, k_b = fac * _near(z, sk, length, q2), fac * _near(2 * zb0 + z, sk, length, q2)
    return cp * (k_a - k_b) / (2 * D * q2) + ce * 0.5 * (k_a + k_b)


def beam_coefficients(sigma_a: np.ndarray, sigma_s_reduced: np.ndarray, g: np.ndarray | None) -> dict:
    """Per-channel constants of the beam model (C,): σt′, D_G, σtr, beam σ, source weight, source shift (mm)."""
    sa = np.asarray(sigma_a, dtype=float)
    ssr = np.asarray(sigma_s_reduced, dtype=float)
    st = sa + ssr
    alb = ssr / st
    diff = (2 * sa + ssr) / (3 * st**2)
    gg = np.zeros_like(st) if g is None else np.clip(np.asarray(g, dtype=float), 0.0, None)
    ss = ssr / (1 - gg)
    s_star = ss * (1 - gg * gg)
    beam = sa + s_star
    return {
        "sigma_t_reduced": st,
        "diffusion": diff,
        "sigma_tr": np.sqrt(sa / diff),
        "beam": beam,
        "weight": s_star / beam * alb,
        "shift": gg / (1 + gg) / st,
    }


def slab_spectra_beam(
    sigma_a: np.ndarray,
    sigma_s_reduced: np.ndarray,
    g: np.ndarray | None,
    thickness_mm: float,
    eta_top: float,
    eta_bottom: float,
    k: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Beam-diffusion R̂(k), T̂(k) (C, N) of one slab by the image series, lit at normal incidence.

    The closed-form image sum of :mod:`.multipole` with the beam's depth
    integral; an independent evaluation of what :func:`layered_spectra_beam`
    solves for one layer (used as its check). The unscattered beam passes the
    bottom face without Fresnel loss here.

    Parameters
    ----------
    sigma_a, sigma_s_reduced
        1/mm per channel (C,). ``g``: Henyey–Greenstein anisotropy (C,) or None (g = 0).
    thickness_mm
        d in mm; ``inf`` for a half-space (then T = 0).
    eta_top, eta_bottom
        Relative index (layer/neighbour) of the lit face and of the opposite face.
    k
        Spatial frequencies, rad/mm (N,).

    Returns
    -------
    R, T : exitances C_φ φ + C_E j at the lit and the opposite face; value at k = 0 is the total.
    t_collimated : (C,) the part of the beam that leaves the slab before it scatters.
    """
    c = beam_coefficients(sigma_a, sigma_s_reduced, g)
    return _slab_beam(c, thickness_mm, eta_top, eta_bottom, k)


def _slab_beam(c: dict, thickness_mm: float, eta_top: float, eta_bottom: float, k: np.ndarray):
    """One slab by the image series (see :func:`slab_spectra_beam`); coefficients from :func:`beam_coefficients`."""
    k = np.asarray(k, dtype=float)
    col = lambda x: np.asarray(x, dtype=float)[:, None]  # noqa: E731
    q = np.maximum(np.sqrt(col(c["sigma_tr"]) ** 2 + k[None, :] ** 2), Q_FLOOR * col(c["sigma_t_reduced"]))
    A0, cp0, ce0 = boundary_terms(eta_top)
    A1, cp1, ce1 = boundary_terms(eta_bottom)
    D, s, w, st = col(c["diffusion"]), col(c["beam"]), col(c["weight"]), col(c["sigma_t_reduced"])
    zb0, zb1 = 2 * A0 * D, 2 * A1 * D
    if np.isinf(thickness_mm):
        sh, length = col(c["shift"]), np.full_like(s, np.inf)
        n_a, n_b = _near(sh, s, length, q), _near(2 * zb0 + sh, s, length, q)
        flux_top, phi_top = 0.5 * (n_a + n_b), (n_a - n_b) / (2 * D * q)
        T = np.zeros_like(q)
        t_coll = np.zeros(q.shape[0])
    else:
        d = float(thickness_mm)
        sh = np.minimum(col(c["shift"]), d)
        length = d - sh  # sources at c + shift, c ∈ [0, d − shift]
        two_p = 2.0 * (d + zb0 + zb1)
        geo = -np.expm1(-two_p * q)
        # top face: real sources at c + 2Pn, images at −c − 2z_b0 + 2Pn (physics.md §2.1)
        n_a, n_b = _near(sh, s, length, q), _near(2 * zb0 + sh, s, length, q)
        f_a, f_b = _far(two_p - sh, s, length, q), _far(two_p - 2 * zb0 - sh, s, length, q)
        flux_top = 0.5 * (n_a - f_a + n_b - f_b) / geo
        phi_top = (n_a + f_a - n_b - f_b) / (geo * 2 * D * q)
        # bottom face: the same images seen from z = d
        m_a, m_b = _far(d - sh, s, length, q), _far(d + 2 * zb1 - sh, s, length, q)
        g_a, g_b = _near(two_p - d + sh, s, length, q), _near(d + 2 * zb0 + sh, s, length, q)
        flux_bot = 0.5 * (m_a - g_a + m_b - g_b) / geo
        phi_bot = (m_a + g_a - m_b - g_b) / (geo * 2 * D * q)
        T = w * (cp1 * phi_bot + ce1 * flux_bot)
        t_coll = np.exp(-(s * length)[:, 0])
    # Habel's κ: the kernel times e^{−2σt′(d_r + z_r)} is a kernel with σtr + 2σt′ (top face, first images)
    q2 = np.sqrt((col(c["sigma_tr"]) + 2 * st) ** 2 + k[None, :] ** 2)
    R = w * (cp0 * phi_top + ce0 * flux_top - _kappa(sh, s, length, 1.0, st, q2, D, zb0, cp0, ce0))
    return R, T, t_coll


def _source_segments(stack, k_col: np.ndarray) -> tuple[list[list[tuple]], np.ndarray]:
    """Beam sources per layer: (offset from the layer top mm, beam σ, length mm, weight), each (C,1),
    and the beam left below the last layer (C,1) — the collimated transmission.

    The beam scatters at depth c and its source sits at c + shift (δ-Eddington);
    sources pushed past a layer's bottom face are carried into the next layer,
    so a homogeneous medium cut into layers gives the same field.
    """
    layers = stack.layers
    segs: list[list[tuple]] = [[] for _ in layers]
    left = np.ones_like(k_col)
    for i, layer in enumerate(layers):
        c = beam_coefficients(layer.sigma_a, layer.sigma_s_reduced, layer.g)
        s, sh, w = (np.asarray(c[key], dtype=float)[:, None] for key in ("beam", "shift", "weight"))
        d = float(layer.thickness_mm)
        if math.isinf(d):
            segs[i].append((sh, s, np.full_like(sh, np.inf), left * w))
            break
        own = np.maximum(d - sh, 0.0)
        segs[i].append((np.minimum(sh, d), s, own, left * w))
        if i + 1 < len(layers):  # scatterings in the last `shift` of the layer land below it
            nxt = float(layers[i + 1].thickness_mm)
            # a shift longer than the next layer (thin layers, small σs′) stops at its bottom face: sources
            # never leave the layer that holds them (past it the closed-form depth integrals overflow)
            off = np.minimum(sh - np.minimum(sh, d), nxt)
            carry = np.minimum(np.minimum(sh, d), nxt - off)
            segs[i + 1].append((off, s, carry, left * w * np.exp(-s * own)))
        left = left * np.exp(-s * (d if i + 1 < len(layers) else own))
    return segs, left


@one_blas_thread
def layered_spectra_beam(stack, k: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Beam diffusion through the whole stack at once: R̂(k), T̂(k) (C, N) and collimated T (C,).

    Adding independent layer responses restarts the light as a new beam at
    every interface, which measurably steepens the tail (a homogeneous
    half-space cut in two comes out 35–50 % low beyond 6ℓ). Here the
    diffusion equation is solved per k in all layers together, with the
    interface conditions of Kienle et al. (1998) — fluence/n² and flux
    D ∂φ/∂z continuous — and φ = 0 at the extrapolated outer boundaries
    (2AD beyond the faces, the images of :func:`slab_spectra_beam`). In
    each layer the field is ``a e^{−q(z−z_top)} + b e^{−q(z_bot−z)} + P(z)``
    (z_top/z_bot include the extrapolation distance of outer faces), so the
    2L × 2L system stays well conditioned; P is the beam's particular
    solution ``∫ρ(c) e^{−q|z−c|}/(2Dq) dc``, in closed form at the faces.
    """
    k = np.asarray(k, dtype=float)
    L = len(stack.layers)
    C, N = stack.n_channels, k.size
    M = np.zeros((C, N, 2 * L, 2 * L))
    rhs = np.zeros((C, N, 2 * L))
    segs, segs_left = _source_segments(stack, np.ones((C, 1)))
    n_top, n_bot = stack.boundary_etas(0)[0], stack.boundary_etas(L - 1)[1]
    last_inf = stack.layers[-1].is_semi_infinite
    fields = []
    for i, layer in enumerate(stack.layers):
        c = beam_coefficients(layer.sigma_a, layer.sigma_s_reduced, layer.g)
        q = np.sqrt(np.asarray(c["sigma_tr"])[:, None] ** 2 + k[None, :] ** 2)
        # σa = 0 and k = 0: the fluence diverges but the exitance does not; q ≥ 1e-7 σt′ changes it by ~1e-7
        q = np.maximum(q, Q_FLOOR * np.asarray(c["sigma_t_reduced"])[:, None])
        D = np.asarray(c["diffusion"])[:, None]
        d = float(layer.thickness_mm)
        ext_top = 2 * boundary_terms(n_top)[0] * D if i == 0 else 0.0 * D
        ext_bot = 2 * boundary_terms(n_bot)[0] * D if (i == L - 1 and not last_inf) else 0.0 * D
        # P and the decay factors at the physical faces; P′ = +qP at the top, −qP at the bottom
        p_top = sum(w / (2 * D * q) * _near(off, s, ln, q) for off, s, ln, w in segs[i])
        p_bot = 0.0 * q if math.isinf(d) else sum(w / (2 * D * q) * _far(d - off, s, ln, q) for off, s, ln, w in segs[i])
        span = np.inf if math.isinf(d) else d + ext_top + ext_bot
        e = np.zeros_like(q) if math.isinf(d) else np.exp(-q * span)
        fields.append(dict(q=q, D=D, d=d, et=ext_top, eb=ext_bot, e=e, pt=p_top, pb=p_bot))

    def value(f, z_from_top: str):
        """(coefficient of a, coefficient of b, P, and the same for φ′) at the top or bottom physical face."""
        q = f["q"]
        if z_from_top == "top":
            ea = np.exp(-q * f["et"])
            eb = np.zeros_like(q) if math.isinf(f["d"]) else np.exp(-q * (f["d"] + f["eb"]))
            return ea, eb, f["pt"], -q * ea, q * eb, q * f["pt"]
        ea = np.exp(-q * (f["d"] + f["et"]))
        eb = np.exp(-q * f["eb"])
        return ea, eb, f["pb"], -q * ea, q * eb, -q * f["pb"]

    # top: φ(−z_b) = 0, i.e. a + b e + P(0) e^{−q z_b} = 0
    f = fields[0]
    M[..., 0, 0], M[..., 0, 1] = 1.0, f["e"]
    rhs[..., 0] = -f["pt"] * np.exp(-f["q"] * f["et"])
    row = 1
    for i in range(L - 1):
        fa, fb = fields[i], fields[i + 1]
        na, nb = stack.layers[i].eta ** 2, stack.layers[i + 1].eta ** 2
        aa, ab, pa, daa, dab, dpa = value(fa, "bottom")
        ba, bb, pb, dba, dbb, dpb = value(fb, "top")
        ja, jb = 2 * i, 2 * i + 2
        M[..., row, ja], M[..., row, ja + 1], M[..., row, jb], M[..., row, jb + 1] = aa / na, ab / na, -ba / nb, -bb / nb
        rhs[..., row] = pb / nb - pa / na
        Da, Db = fa["D"], fb["D"]
        M[..., row + 1, ja], M[..., row + 1, ja + 1] = Da * daa, Da * dab
        M[..., row + 1, jb], M[..., row + 1, jb + 1] = -Db * dba, -Db * dbb
        rhs[..., row + 1] = Db * dpb - Da * dpa
        row += 2
    f, j = fields[-1], 2 * (L - 1)
    if last_inf:
        M[..., row, j + 1] = 1.0
    else:  # φ(Z + z_b) = 0
        M[..., row, j], M[..., row, j + 1] = f["e"], 1.0
        rhs[..., row] = -f["pb"] * np.exp(-f["q"] * f["eb"])
    x = np.linalg.solve(M, rhs[..., None])[..., 0]

    _, cp0, ce0 = boundary_terms(n_top)
    ca, cb, p, da, db, dp = value(fields[0], "top")
    phi0 = ca * x[..., 0] + cb * x[..., 1] + p
    dphi0 = da * x[..., 0] + db * x[..., 1] + dp
    D0 = fields[0]["D"]
    R = cp0 * phi0 + ce0 * D0 * dphi0
    # Habel's κ near the entry point (top layer's own sources, as in :func:`slab_spectra_beam`)
    top = beam_coefficients(stack.layers[0].sigma_a, stack.layers[0].sigma_s_reduced, stack.layers[0].g)
    st = np.asarray(top["sigma_t_reduced"])[:, None]
    q2 = np.sqrt((np.asarray(top["sigma_tr"])[:, None] + 2 * st) ** 2 + k[None, :] ** 2)
    zb0 = fields[0]["et"]
    depth = 0.0
    for i, layer in enumerate(stack.layers):  # every source, seen with the top layer's constants
        for off, s, ln, w in segs[i]:
            R = R - _kappa(depth + off, s, ln, w, st, q2, D0, zb0, cp0, ce0)
        depth += float(layer.thickness_mm)
    if last_inf:
        return R, np.zeros_like(R), np.zeros(C)
    # the unscattered beam leaves through the bottom face (normal incidence Fresnel)
    left = segs_left[:, 0] * (1.0 - ((n_bot - 1.0) / (n_bot + 1.0)) ** 2)
    _, cp1, ce1 = boundary_terms(n_bot)
    ca, cb, p, da, db, dp = value(fields[-1], "bottom")
    phi1 = ca * x[..., j] + cb * x[..., j + 1] + p
    dphi1 = da * x[..., j] + db * x[..., j + 1] + dp
    T = cp1 * phi1 - ce1 * fields[-1]["D"] * dphi1
    return R, T, left


def single_scattering(sigma_a: float, sigma_s: float, g: float, eta: float, thickness_mm: float,
                      r_mm: np.ndarray, n: int = 48, sigma_t: float | None = None, roughness: float = 0.0,
                      reach: float = 60.0) -> np.ndarray:
    """Exact once-scattered exitance R_ss(r) (1/mm²) of the top layer, per unit entering flux (0 at r ≤ 0).

    The beam enters at normal incidence, scatters once at depth t ≤ d
    (Henyey–Greenstein phase function, real σs and g) and leaves through the
    top face at distance r (Fresnel transmission out, relative index η):
    R_ss(r) = ∫ σs e^{−σt (t + ρ)} p(cos θ) (1 − F(cos θ)) cos θ / ρ² dt with ρ = √(r² + t²), cos θ = t/ρ, over
    t_c ≤ t ≤ d, t_c = r√(η² − 1) being the depth above which the way out is totally internally reflected. With
    t = r sinh s (so dt/ρ² = ds/ρ) both the 1/ρ² peak of the light leaving near the entry point (t ≲ r) and the
    exponential tail (t ~ 1/σt) are smooth in s, far below and far above a mean free path alike: ``n``
    Gauss–Legendre nodes in s up to the bottom or to where the path's attenuation e^{−σt r eˢ} (t + ρ = r eˢ) has
    fallen by e^{−36}, in s = s_c + (s_hi − s_c)u² under a smooth face, which makes the √ of the Fresnel
    transmission at the critical angle analytic (against adaptive quadrature: 3e-13 where the uniform nodes were
    2.5e-4 off). (Exponential depth sampling, as in pbrt-v3's
    ``BeamDiffusionSS``, missed the peak: 128 samples were > 1 % low below r σt = 0.03, −94 % at 10⁻⁴.)
    ``sigma_t`` replaces the attenuation σa + σs (the δ-M-scaled σt* of the transport model's TMS correction,
    Nakajima & Tanaka 1988); the source stays σs·p. ``roughness`` > 0: a rough (GGX) top face, whose internal
    reflectance (:func:`.fresnel.rough_exit_reflectance`) lets part of the light above t_c out too: the depths
    0…t_c get ``n`` nodes of their own. 0 from ``reach`` mean free paths out (every path below e^{−reach}).
    """
    r_all = np.asarray(r_mm, dtype=float)
    st = sigma_a + sigma_s if sigma_t is None else sigma_t
    out = np.zeros(r_all.size)
    if st <= 0 or sigma_s <= 0:
        return out
    near = (r_all * st < reach) & (r_all > 0)  # beyond ``reach`` mean free paths every path is < e^{−reach}
    r = r_all[near][:, None]
    x_r = st * r  # the entry distance in mean free paths
    s_c = math.asinh(math.sqrt(max(eta * eta - 1.0, 0.0)))  # t_c = r sinh s_c
    s_d = np.arcsinh(thickness_mm / r)  # the layer's bottom
    x, w = _gauss_legendre(n)
    u, w_u = 0.5 * (x + 1.0), 0.5 * w

    def part(s_lo: np.ndarray, s_up: np.ndarray, square: bool) -> np.ndarray:
        span = s_up - s_lo
        if square:  # s = s_lo + span u²: the √ of 1 − F(cos θ) at the critical cosine becomes analytic in u
            s, ds = s_lo + span * u * u, span * 2.0 * u * w_u
        else:
            s, ds = s_lo + span * u, span * w_u
        e = np.exp(s)  # t = r sinh s, ρ = r cosh s, cos θ = tanh s, t + ρ = r eˢ: one exponential for all four
        dist, cos_o = 0.5 * r * (e + 1.0 / e), (e * e - 1.0) / (e * e + 1.0)
        # scattering angle between the beam (down) and the way out (up, towards r): cos θ = −t/dist
        denom = 1 + g * g + 2 * g * cos_o
        phase = (1 - g * g) / (4 * np.pi * denom * np.sqrt(denom))
        trans = 1.0 - (rough_exit_reflectance(cos_o, eta, roughness) if roughness > 0
                       else fresnel_unpolarised(cos_o, eta))
        f = sigma_s * np.exp(-x_r * e) / dist * phase * trans * cos_o
        return np.where(span > 0, (f * ds).sum(axis=1)[:, None], 0.0)[:, 0]

    def cut(s_lo: float) -> np.ndarray:
        """Where the path's attenuation e^{−σt r eˢ} has fallen by e^{−SS_CUT} from its value at s_lo."""
        return np.log(math.exp(s_lo) + SS_CUT / x_r)

    total = part(np.full_like(r, s_c), np.minimum(s_d, cut(s_c)), square=roughness <= 0)
    if roughness > 0 and eta > 1.0:
        total = total + part(np.zeros_like(r), np.minimum(np.minimum(s_d, s_c), cut(0.0)), square=False)
    out[near] = total
    return out


#: How far (in e-folds of the path's attenuation) :func:`single_scattering` integrates past the shortest way out.
SS_CUT = 36.0


#: Nodes per decade of x = σt r, over :data:`SS_TABLE_RANGE`, at which :func:`single_scattering_fast` evaluates
#: :func:`single_scattering` exactly before interpolating: against the exact values at 2000 radii within 5.2e-4
#: relative where R_ss is above 1e-12 of its value at one mean free path (the fitzpatrick presets' epidermis
#: under the default rough face, worst 3–18 mean free paths out, re-measured 2026-12), 3.3e-5 under a smooth face
#: (a half-space; tests).
SS_PER_DECADE = 32
SS_TABLE_RANGE = (1e-6, 59.5)
#: Below SS_NEAR_FIELD mean free paths r R_ss tends to a constant (R_ss ∝ 1/r), smooth in ln r: SS_NEAR_PER_DECADE
#: nodes per decade there (the same accuracy, tests; 29 % fewer exact evaluations per table).
SS_NEAR_FIELD, SS_NEAR_PER_DECADE = 1e-3, 8


#: :func:`_single_scattering_tables` by their layer (the most recent SS_TABLES_KEPT); one lock for both memos of
#: single scattering (these tables, :func:`single_scattering_totals`' values).
SS_TABLES_KEPT = 256
_SS_TABLES: OrderedDict = OrderedDict()
_SS_LOCK = threading.Lock()


def _table_runs(sigma_a: float, sigma_s: float, g: float, eta: float, thickness_mm: float, sigma_t: float | None,
                roughness: float):
    """(runs, σt) of a layer's table, or None where R_ss vanishes beyond r_cut (:func:`_single_scattering_tables`)."""
    st = sigma_a + sigma_s if sigma_t is None else sigma_t
    lo, mid, hi = (math.log(x / st) for x in (SS_TABLE_RANGE[0], SS_NEAR_FIELD, SS_TABLE_RANGE[1]))
    cut = thickness_mm / math.sqrt(eta * eta - 1.0) if eta > 1.0 and math.isfinite(thickness_mm) else math.inf
    if roughness <= 0.0 and cut < math.exp(hi):
        return None
    ends = sorted({lo, mid, hi} | ({math.log(cut)} if lo < math.log(cut) < hi else set()))
    return uniform_runs(ends, [SS_NEAR_PER_DECADE if b <= mid else SS_PER_DECADE for b in ends[1:]]), st


def _single_scattering_tables(layers: list[tuple]) -> list:
    """Per layer (each of ``layers`` the arguments (σa, σs, g, η, d, σt or None, roughness)), for
    :func:`single_scattering_fast`: ln(r R_ss) on runs of nodes uniform in x = ln r (:class:`.lagrange.UniformRuns`),
    from 10⁻⁶ mean free paths at :data:`SS_NEAR_PER_DECADE` per decade, from :data:`SS_NEAR_FIELD` at
    :data:`SS_PER_DECADE`, one run ending and the next starting at r_cut = d/√(η² − 1) (a smooth face: beyond it the
    film's once-scattered light is totally internally reflected, a kink), up to :data:`SS_TABLE_RANGE`'s end; None
    where R_ss is 0 at a node (it cannot be interpolated in the log): beyond r_cut under a smooth face, or anywhere
    for a non-scattering layer. Remembered per layer. The missing ones under a rough face (τ in
    :data:`SS_TAU_RANGE`) are read from the dimensionless rows together, one vectorised pass per face
    (:func:`_dimensionless_ln_xfs`); the others are integrated at their nodes."""
    keys = [tuple(args) for args in layers]
    with _SS_LOCK:
        found = {key: _SS_TABLES[key] for key in keys if key in _SS_TABLES}
    todo = [key for key in dict.fromkeys(keys) if key not in found]
    runs_of = {key: _table_runs(*key) for key in todo}
    from_rows: dict = {}  # (g, η, roughness) → the layers read from that face's rows
    for key in todo:
        sa, ss, g, eta, d, _, rough = key
        if runs_of[key] is not None and rough > 0.0 and ss > 0.0 \
                and SS_TAU_RANGE[0] <= runs_of[key][1] * d <= SS_TAU_RANGE[1]:
            from_rows.setdefault((g, eta, rough), []).append(key)
    ln_rf_of: dict = {}
    for face, members in from_rows.items():
        queries = [(run_nodes(runs_of[key][0]) - math.log(key[4]), math.log(runs_of[key][1] * key[4]))
                   for key in members]
        for key, ln_xf in zip(members, _dimensionless_ln_xfs(*face, queries)):
            if ln_xf is not None:
                ln_rf_of[key] = ln_xf + math.log(key[1])
    made = {}
    for key in todo:
        if runs_of[key] is None:
            made[key] = None
            continue
        runs = runs_of[key][0]
        ln_rf = ln_rf_of.get(key)
        if ln_rf is None:
            x = run_nodes(runs)
            sa, ss, g, eta, d, st, rough = key
            f = single_scattering(sa, ss, g, eta, d, np.exp(x), sigma_t=st, roughness=rough)
            if np.any(f <= 0.0):
                made[key] = None
                continue
            ln_rf = np.log(np.exp(x) * f)
        made[key] = UniformRuns.on(runs, ln_rf)
    with _SS_LOCK:
        for key, table in made.items():
            _SS_TABLES[key] = found[key] = table
        while len(_SS_TABLES) > SS_TABLES_KEPT:
            _SS_TABLES.popitem(last=False)
    return [found[key] for key in keys]


def clear_single_scattering_tables() -> None:
    """Forget :func:`_single_scattering_tables`' tables (the bench's cold timings)."""
    with _SS_LOCK:
        _SS_TABLES.clear()


#: A finite layer's once-scattered light depends on r and d only through X = σt r and τ = σt d (σt the
#: attenuation): R_ss = σs σt F(X; τ; g, η, roughness), so ln(r R_ss) = ln σs + ln(X F). Under a rough face, with
#: τ in SS_TAU_RANGE, :func:`_single_scattering_tables` reads ln(X F) from rows of a table in u = ln(r/d) = ln X − ln τ
#: (the face's kink, r = d/√(η² − 1), at a fixed u) at SS_TAU_PER_DECADE values of ln τ per decade, cubic in both,
#: instead of integrating at each of its nodes. The rows do not depend on the skin (only on g, η and roughness) and
#: are made on first use (:func:`_dimensionless_row`, one integral per node, like one layer's table) and kept for the
#: process, like the half-space table. Above τ = 100 the bottom is beyond every path the integral counts.
SS_TAU_RANGE = (1e-3, 100.0)
SS_TAU_PER_DECADE = 16
#: The rows' u-lattice: from 10⁻⁶ mean free paths at the largest τ to 60 at the smallest, SS_PER_DECADE per decade,
#: each row integrated where X lies in SS_ROW_REACH (NaN elsewhere; no query's stencil reaches there).
_U_RANGE = (math.log(SS_TABLE_RANGE[0] / SS_TAU_RANGE[1]) - 0.3, math.log(SS_TABLE_RANGE[1] / SS_TAU_RANGE[0]) + 0.3)
SS_ROW_REACH = (1e-7, 150.0)


@lru_cache(maxsize=64)
def _u_runs(eta: float) -> tuple[tuple[float, float, int], ...]:
    """The rows' runs (u₀, h, nodes) uniform in u, one ending and the next starting at the kink u_c = −ln√(η² − 1)."""
    lo, hi = _U_RANGE
    ends = [lo, hi]
    if eta > 1.0:
        u_c = -0.5 * math.log(eta * eta - 1.0)
        if lo < u_c < hi:
            ends = [lo, u_c, hi]
    return uniform_runs(ends, [SS_PER_DECADE] * (len(ends) - 1))


@lru_cache(maxsize=2048)
def _dimensionless_row(g: float, eta: float, roughness: float, j: int) -> UniformRuns:
    """ln(X F(X; τ_j)) + X on :func:`_u_runs` at ln τ_j = ln SS_TAU_RANGE[0] + j ln 10 / SS_TAU_PER_DECADE (NaN where X
    is outside :data:`SS_ROW_REACH`): :func:`single_scattering` of a layer with σs = σt = 1 and d = τ_j."""
    tau = SS_TAU_RANGE[0] * 10.0 ** (j / SS_TAU_PER_DECADE)
    runs = _u_runs(eta)
    u = run_nodes(runs)
    X = tau * np.exp(u)
    values = np.full(u.size, np.nan)
    band = (X >= SS_ROW_REACH[0]) & (X <= SS_ROW_REACH[1])
    f = single_scattering(0.0, 1.0, g, eta, tau, X[band], sigma_t=1.0, roughness=roughness, reach=SS_ROW_REACH[1])
    with np.errstate(divide="ignore"):  # + X: the attenuation of the shortest way out, e^{−X}, kept out of the cubics
        values[band] = np.where(f > 0.0, np.log(X[band] * np.where(f > 0.0, f, 1.0)) + X[band], np.nan)
    return UniformRuns.on(runs, values)


def _dimensionless_ln_xfs(g: float, eta: float, roughness: float, queries: list[tuple[np.ndarray, float]]) -> list:
    """ln(X F) at each query's u = ln(r/d) and v = ln τ, from the four rows around v (cubic in ln τ,
    :func:`_dimensionless_row`); None for a query whose stencil meets a node the rows leave out. The rows share
    their nodes in u, so each point's stencil in u (:func:`.lagrange.stencil`) serves all four of its rows: each
    point reads 4 × 4 values, where evaluating every needed row at every query's points (a profile's 21 channels
    need ~28 rows) had read 28 × 4."""
    last = int(round(math.log10(SS_TAU_RANGE[1] / SS_TAU_RANGE[0]) * SS_TAU_PER_DECADE))
    pos = np.array([(v - math.log(SS_TAU_RANGE[0])) * SS_TAU_PER_DECADE / math.log(10.0) for _, v in queries])
    first = np.minimum(np.maximum(np.floor(pos).astype(np.intp), 1), last - 2) - 1
    needed = sorted({int(j) + i for j in first for i in range(4)})
    rows = [_dimensionless_row(g, eta, roughness, j) for j in needed]
    sizes = [u.size for u, _ in queries]
    u_all = np.concatenate([u for u, _ in queries])
    of = np.repeat(np.arange(len(queries)), sizes)  # each point's query
    nodes, w_u = stencil(rows[0], u_all)  # every row lies on the same runs in u
    stacked = np.stack([r.values for r in rows])
    row = np.searchsorted(needed, first)[of][:, None] + np.arange(4)  # each point's four rows in τ
    at_u = np.einsum("pan,pn->pa", stacked[row[:, :, None], nodes[:, None, :]], w_u)
    v_all = np.repeat([v for _, v in queries], sizes)
    blend = np.einsum("pa,pa->p", at_u, cubic_weights(pos - first - 1)[of]) - np.exp(u_all + v_all)
    return [b if np.all(np.isfinite(b)) else None for b in np.split(blend, np.cumsum(sizes)[:-1])]


def single_scattering_fast(sigma_a: float, sigma_s: float, g: float, eta: float, thickness_mm: float,
                           r_mm: np.ndarray, sigma_t: float | None = None, roughness: float = 0.0) -> np.ndarray:
    """:func:`single_scattering` at any number of radii for the cost of :data:`SS_PER_DECADE` exact evaluations per
    decade (cached per layer): ln(r R_ss) is smooth in ln r (R_ss ∝ 1/r near the entry point, an exponential
    decay far out), so it is interpolated (local cubics, :mod:`.lagrange`) between exact nodes from 10⁻⁶ to 60
    mean free paths; inside, the 1/r law; beyond, 0 (the exact function stops at 60, below e^{−59} of the light).
    Exact evaluation where R_ss vanishes at a node. One layer of :func:`single_scattering_fast_layers`."""
    r = np.asarray(r_mm, dtype=float)
    layer = (sigma_a, sigma_s, g, eta, thickness_mm, sigma_t, roughness)
    return single_scattering_fast_layers([layer], r.ravel())[0].reshape(r.shape)


def single_scattering_fast_layers(layers: list[tuple], r_mm: np.ndarray) -> np.ndarray:
    """:func:`single_scattering_fast` of several layers at the same radii (L, Nr), 1/mm²; each of ``layers`` its
    arguments (σa, σs, g, η, d, σt or None, roughness). The tables are interpolated in one vectorised pass
    (:func:`.lagrange.evaluate_runs`): a profile's 21 channels cost one evaluation's overhead, not 21."""
    r = np.asarray(r_mm, dtype=float)
    out = np.zeros((len(layers), r.size))
    tables = _single_scattering_tables(layers)
    live = [i for i, t in enumerate(tables) if t is not None]
    for i, args in enumerate(layers):
        if tables[i] is None:  # R_ss vanishes at a node: exactly
            sa, ss, g, eta, d, st, rough = args
            out[i] = single_scattering(sa, ss, g, eta, d, r, sigma_t=st, roughness=rough)
    if live:
        x = np.log(np.where(r > 0, r, 1.0))
        tabs = [tables[i] for i in live]
        ln_rf = evaluate_runs(tabs, x)
        start = np.array([[t.start] for t in tabs])
        first = np.array([[t.values[0]] for t in tabs])
        inside = (r > 0) & (r <= np.exp(np.array([[t.end] for t in tabs])))
        # R_ss ∝ 1/r inside the first node: r R_ss constant there
        out[live] = np.where(inside, np.exp(np.where(x < start, first, ln_rf) - x), 0.0)
    return out


@lru_cache(maxsize=8)
def _gauss_legendre(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Gauss–Legendre nodes and weights on [−1, 1] (computed once per n)."""
    return np.polynomial.legendre.leggauss(n)


#: Gauss–Legendre nodes per interval of exit cosines in :func:`single_scattering_total` (stable to 1e-8 from 32 to
#: 128 on skin layers, smooth and rough faces).
SS_TOTAL_NODES = 32


def single_scattering_total(sigma_a: float, sigma_s: float, g: float, eta: float, thickness_mm: float,
                            sigma_t: float | None = None, roughness: float = 0.0) -> float:
    """∫ R_ss(r) 2πr dr (dimensionless): the once-scattered light of :func:`single_scattering` integrated over the
    exit direction instead of the surface (the same light, counted per direction μ = cos θ of the way out):

        R₁ = ∫₀¹ 2π σs p(−μ) (1 − F(μ)) (1 − e^{−σt d (1 + 1/μ)}) / (σt (1 + 1/μ)) dμ,

    the depth integral of σs e^{−σt t (1 + 1/μ)} done in closed form (Chandrasekhar's single-scattering reflection
    for a normal beam). Gauss–Legendre on [μ_c, 1] in u with μ = μ_c + (1 − μ_c)u², which smooths the √ kink of
    the Fresnel factor at the critical cosine μ_c; a rough face also lets light out below μ_c (its own interval).
    Exact where the surface integral it replaces stopped at 10⁻⁶ and 60 mean free paths (against it: within
    1e-4 on skin layers, 2e-3 for a film 10⁻³ mean free paths thick whose grazing light leaves beyond 60)."""
    return float(single_scattering_totals([(sigma_a, sigma_s, g, eta, thickness_mm, sigma_t, roughness)])[0])


#: Results of :func:`single_scattering_totals` by their layer (the most recent SS_TOTALS_KEPT).
SS_TOTALS_KEPT = 4096
_SS_TOTALS: OrderedDict = OrderedDict()


def single_scattering_totals(layers: list[tuple]) -> np.ndarray:
    """:func:`single_scattering_total` of several layers (L,), each of ``layers`` its arguments (σa, σs, g, η, d[,
    σt or None[, roughness]]); remembered per layer. The missing ones are integrated together, one vectorised pass
    per face (η, roughness), so a profile's channels cost one evaluation's overhead, not one each."""
    keys = []
    for args in layers:
        sa, ss, g, eta, d, *rest = (float(x) if x is not None else None for x in args)
        st = rest[0] if rest and rest[0] is not None else sa + ss
        keys.append((sa, ss, g, eta, d, st, rest[1] if len(rest) > 1 else 0.0))
    with _SS_LOCK:
        found = {key: _SS_TOTALS[key] for key in keys if key in _SS_TOTALS}
    faces: dict = {}
    for key in dict.fromkeys(k for k in keys if k not in found):
        faces.setdefault((key[3], key[6]), []).append(key)
    x, w = _gauss_legendre(SS_TOTAL_NODES)
    u, wu = 0.5 * (x + 1.0), 0.5 * w
    for (eta, roughness), members in faces.items():
        _, ss, g, _, d, st, _ = (np.array(v)[:, None] for v in zip(*members))
        mu_c = math.sqrt(1.0 - 1.0 / (eta * eta)) if eta > 1.0 else 0.0
        intervals = [(mu_c + (1.0 - mu_c) * u * u, 2.0 * (1.0 - mu_c) * u * wu)]
        if roughness > 0.0 and mu_c > 0.0:
            intervals.append((mu_c * u, mu_c * wu))
        live = (st > 0) & (ss > 0)
        st_live = np.where(live, st, 1.0)
        total = np.zeros(len(members))
        for mu, w_mu in intervals:
            out = 1.0 - (rough_exit_reflectance(mu, eta, roughness) if roughness > 0 else fresnel_unpolarised(mu, eta))
            denom = 1.0 + g * g + 2.0 * g * mu  # scattering angle between the beam (down) and the way out: cos = −μ
            phase = (1.0 - g * g) / (4.0 * np.pi * denom * np.sqrt(denom))
            a = st_live * (1.0 + 1.0 / mu)
            depth = -np.expm1(-a * d) / a  # 1/a for a half-space (d = inf)
            total += np.sum(2.0 * np.pi * ss * phase * out * depth * w_mu, axis=1)
        total = np.where(live[:, 0], total, 0.0)
        with _SS_LOCK:
            for key, value in zip(members, total.tolist()):
                _SS_TOTALS[key] = found[key] = value
            while len(_SS_TOTALS) > SS_TOTALS_KEPT:
                _SS_TOTALS.popitem(last=False)
    return np.array([found[key] for key in keys])


def clear_single_scattering_totals() -> None:
    """Forget :func:`single_scattering_totals`' results (the bench's cold timings)."""
    with _SS_LOCK:
        _SS_TOTALS.clear()
