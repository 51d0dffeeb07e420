"""Radiative transport of a layer stack per spatial frequency: discrete ordinates, eigenmodes and adding.

The diffusion models fail where a layer is only one or two mean free paths
thick (the epidermis). This module solves the radiative transfer equation
itself, with no diffusion step, in the spatial-frequency domain: a pencil beam
at normal incidence, Fourier-transformed across the surface, gives for each
transverse frequency k (along x, the problem being rotationally symmetric)

    μ ∂L/∂z + (σt + i k sinθ cosφ) L = σs ∫ p(ω·ω′) L(ω′) dω′ + beam source,

a one-dimensional slab problem with a complex extinction. Directions are a
product quadrature: Gauss–Legendre in μ on each hemisphere (double Gauss) and
the midpoint rule in φ (mirror symmetry φ → −φ keeps [0, π]). Each layer's
reflection and transmission matrices come from the eigenmodes of its
discrete-ordinates equations (:mod:`.discrete_ordinates`, the DISORT reduction,
with the transverse phase e^{−ikx} in the extinction): exact for the
discretised directions at any optical thickness, a half-space in one step.
Layers are then added (van de Hulst 1980), bottom-up onto a half-space (at the default setting under the
default skin's face, the half-space's operators come from a table in (albedo, k/σt), :mod:`.halfspace_table`, and
a finite layer's from its medium's tabulated half-space carried down by a matrix exponential,
:func:`.discrete_ordinates.slab_from_halfspace`: no eigenproblem; at k below min(0.1 σt, 0.5/d) a finite layer's
operators, analytic and even or odd in k, are interpolated from four solves at Chebyshev nodes, :func:`layer_slabs`;
above that the top layer of such a stack never forms its own R and T: its half-space form and the body below meet
in one boundary-value solve under the face, :func:`propagated_layer`, :func:`.discrete_ordinates.upward_under_face`).
Both faces reflect with the Fresnel factor of each direction (total
internal reflection included); the beam bounces between them. A rough top face
(``Stack.roughness``, GGX) reflects each direction with its rough internal
reflectance into the mirror direction (:func:`_face`): what it lets out is
exact per direction, the spread of what it reflects back is left out (measured
against the Monte Carlo, which samples microfacets: totals within 0.1 %).

The totals come from the same equations at k = 0 with the azimuthal average
only (a normal beam's light there is azimuthally symmetric): N_μ = 24
directions per hemisphere at Legendre order 47 for the cost of one small
frequency (:func:`converged_totals`); the multiply scattered spectra of the
product quadrature are scaled to them, so the angular setting decides the
shape of R(r) and not its energy.

Anisotropy uses δ-M scaling (Wiscombe 1977): the phase function's Legendre
series is kept to the order the product quadrature carries
(:func:`legendre_order`), and the forward peak g^{order+1} stays in the beam. The once-scattered
light of the top layer is then replaced by its exact value with the real
Henyey–Greenstein phase function (Nakajima & Tanaka 1988), evaluated in r by
:func:`.beam_diffusion.single_scattering_fast_layers`. The spectra returned here are the
multiply scattered part only.

Units: mm, 1/mm. All layers must share one refractive index (no refraction
between quadrature sets inside the stack); the outside media may differ.
"""

from __future__ import annotations

import math
import os
import threading
from collections import OrderedDict
from contextlib import contextmanager
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from ..errors import InputError
from . import halfspace_table
from .beam_diffusion import single_scattering_fast_layers, single_scattering_total
from .beam_diffusion import single_scattering_totals as _layers_single_scattering_totals
from .blas import one_blas_thread
from .discrete_ordinates import halfspace_propagator, slab_from_halfspace, slab_operators, upward_under_face
from .fresnel import fresnel_unpolarised
from .layers import Layer, Stack

#: (tolerance floor, N_μ polar nodes per hemisphere, N_φ azimuth nodes on [0, π], spatial frequencies per decade
#: at which the transport is solved, a degree-7 spline in ln k between (:func:`spectrum_interpolant`)): the first row
#: whose floor is ≤ the requested tolerance. The totals come from :func:`converged_totals` at every row; against
#: 8 × 10 on fitzpatrick_i/iii/vi at 21 wavelengths (README "Physics", transport) 4 × 6 shapes R(r) within 1.1 %
#: from 0.05 mm to 2ℓ of the dermis and 1 % beyond, 6 × 8 within 1 % (~3.5× the time), 8 × 10 ~26×; under the
#: skin's rough face (roughness 0.4) 4 × 6 is within 1.7 % from 2ℓ out (:func:`_rough_face_reflectance`).
#: The default row's 8 per decade: against 32 per decade on every lattice node (all six Fitzpatrick presets, 21
#: wavelengths) R(r) within 0.24 % from 0.05 mm out where R is above 10⁻³ of R(0.05 mm) and within 0.85 % down to
#: 10⁻⁵, with 30 solves per wavelength where 16 per decade and a cubic spline took 56 for 0.15 % and 0.83 %
#: (a cubic spline at 8 per decade was 28 % off in the darkest preset's far tail; 6 per decade with degree 7, 8 %).
SETTINGS = ((1e-5, 4, 6, 8), (1e-7, 6, 8, 16), (0.0, 8, 10, 24))


#: N_μ of the azimuth-averaged solve (:func:`converged_totals`) that gives the totals at each angular setting
#: (N_μ, N_φ): at k = 0 a normal beam's light is azimuthally symmetric, so N_μ directions carry what N_μ × N_φ
#: do, and the Legendre order is 2N_μ − 1 (the forward peak g^(2N_μ) is negligible). Measured against
#: adding-doubling and Chandrasekhar's H-function (tests): ~1e-4 at 24, and R = 1 for a conservative half-space.
TOTALS_MU = {(4, 6): 24, (6, 8): 32, (8, 10): 48}

#: Range of the factor by which a profile's multiply scattered spectrum may be scaled to the converged totals; a
#: setting further off (an optically thin layer whose total is nearly all single scattering) keeps its own
#: totals, and the profile says so (:func:`totals_note`).
SCALE_RANGE = (0.8, 1.25)


@dataclass(frozen=True)
class Quadrature:
    """Directions of one hemisphere: |μ|, sinθ cosφ, weight (Σ w = 2π sr)."""

    mu: np.ndarray
    sx: np.ndarray
    w: np.ndarray
    phi: np.ndarray
    n_mu: int
    n_phi: int


def _splits(mu_c) -> tuple[float, ...]:
    """The critical cosines strictly inside (0, 1), sorted and distinct."""
    values = mu_c if isinstance(mu_c, tuple) else (mu_c,)
    return tuple(sorted({float(m) for m in values if 0.0 < float(m) < 1.0}))


def mu_intervals(n_mu: int, mu_c: float | tuple[float, ...] = 0.0
                 ) -> tuple[tuple[float, float, np.ndarray, np.ndarray], ...]:
    """The polar rule of :func:`quadrature` as its Gauss rules between the critical cosines: (lo, hi, nodes,
    weights) per interval of [0, 1], ascending (one interval where there is no split or too few nodes)."""
    splits = _splits(mu_c)
    if not (splits and n_mu >= len(splits) + 1):
        return ((0.0, 1.0, *_gauss_on(0.0, 1.0, n_mu)),)
    edges = (0.0, *splits, 1.0)
    parts = len(edges) - 1
    counts = [n_mu // parts] * parts
    for j in range(n_mu - sum(counts)):
        counts[-1 - j] += 1
    return tuple((lo, hi, *_gauss_on(lo, hi, n)) for lo, hi, n in zip(edges[:-1], edges[1:], counts))


def _gauss_on(lo: float, hi: float, n: int) -> tuple[np.ndarray, np.ndarray]:
    """(nodes, weights) of the n-point Gauss–Legendre rule on [lo, hi]."""
    x, w = np.polynomial.legendre.leggauss(n)
    return lo + 0.5 * (hi - lo) * (x + 1.0), 0.5 * (hi - lo) * w


@lru_cache(maxsize=32)
def quadrature(n_mu: int, n_phi: int, mu_c: float | tuple[float, ...] = 0.0) -> Quadrature:
    """Double-Gauss μ × midpoint φ on [0, π] (each node stands for ±φ); ``n_phi`` 0: the azimuthal average only
    (N_μ directions, exact for the azimuthally symmetric light of a normal beam at k = 0).

    With critical cosines 0 < μ_c < 1 (total internal reflection at the top face, and at the bottom face where
    its index differs; a float or a tuple) the μ nodes are split into Gauss rules between them, so that every
    kink of a Fresnel factor falls between nodes (as Prahl's adding-doubling does at its one face): one split
    gives N_μ/2 nodes on each side, two give N_μ/3 each (the rest to the intervals nearest the normal).
    """
    rows = mu_intervals(n_mu, mu_c)
    mu, wmu = np.concatenate([r[2] for r in rows]), np.concatenate([r[3] for r in rows])
    if n_phi == 0:  # the azimuthal average (m = 0): one node per μ standing for the whole circle (k = 0 only)
        return Quadrature(mu, np.zeros_like(mu), 2.0 * np.pi * wmu, np.full_like(mu, 0.5 * np.pi), n_mu, 0)
    phi = (np.arange(n_phi) + 0.5) * np.pi / n_phi
    wphi = np.full(n_phi, 2.0 * np.pi / n_phi)
    M, P = np.meshgrid(mu, phi, indexing="ij")
    W = np.outer(wmu, wphi)
    sx = np.sqrt(1.0 - M**2) * np.cos(P)
    return Quadrature(M.ravel(), sx.ravel(), W.ravel(), P.ravel(), n_mu, n_phi)


@lru_cache(maxsize=32)
def real_basis(n_mu: int, n_phi: int) -> np.ndarray:
    """Unitary V (N, N) in which every operator of the problem is real.

    k along x makes the solution satisfy L(π − φ) = conj L(φ) (mirror x → −x
    combined with k → −k). With e⁺ = (δ_b + δ_b′)/√2 and e⁻ = i(δ_b − δ_b′)/√2
    for each mirror pair of azimuth nodes b, b′ = n_φ − 1 − b, Vᴴ A V is real:
    the eigenproblems and the adding run in real arithmetic (measured 1.7–3× faster than complex).
    """
    if n_phi == 0:  # the azimuthal average is real already
        return np.eye(n_mu, dtype=complex)
    N = n_mu * n_phi
    V = np.zeros((N, N), dtype=complex)
    col = 0
    for m in range(n_mu):
        for b in range(n_phi):
            bb = n_phi - 1 - b
            i, j = m * n_phi + b, m * n_phi + bb
            if b == bb:
                V[i, col] = 1.0
                col += 1
            elif b < bb:
                V[i, col], V[j, col] = 1 / math.sqrt(2), 1 / math.sqrt(2)
                V[i, col + 1], V[j, col + 1] = 1j / math.sqrt(2), -1j / math.sqrt(2)
                col += 2
    return V


def to_real(A: np.ndarray, V: np.ndarray) -> np.ndarray:
    """Vᴴ A V for matrices (…, N, N), Vᴴ a for vectors (…, N); the imaginary part is round-off."""
    if A.ndim == 3:
        return (V.conj().T @ A @ V).real
    return (A @ V.conj()).real


def critical_cosine(eta: float) -> float:
    """cos θ_c inside a medium of relative index η > 1 (0 when η ≤ 1: no total internal reflection)."""
    return math.sqrt(1.0 - 1.0 / (eta * eta)) if eta > 1.0 else 0.0


def peak_fraction(g: float, order: int) -> float:
    """f = g^{order+1}: the forward peak δ-M keeps in the beam."""
    return g ** (order + 1) if g != 0.0 else 0.0


def delta_m(g: float, order: int) -> tuple[float, np.ndarray]:
    """(f, χ_l for l ≤ order): δ-M truncation of Henyey–Greenstein, χ_l = (g^l − f)/(1 − f), f = g^{order+1}."""
    f = peak_fraction(g, order)
    ls = np.arange(order + 1)
    return f, (g**ls - f) / (1.0 - f)


def legendre_order(n_mu: int, n_phi: int) -> int:
    """Highest Legendre order of the δ-M phase function the quadrature carries.

    2N_μ − 1 is what Gauss integrates in μ; the azimuth rule aliases orders
    above 2N_φ − 5 (measured: 8 × 8 at order 15 is 4 % off, at order 11 or with
    N_φ = 12 within 0.5 %). The azimuthal average (N_φ = 0) has no azimuth rule: 2N_μ − 1.
    """
    if n_phi == 0:
        return 2 * n_mu - 1
    return max(1, min(2 * n_mu - 1, 2 * n_phi - 5))


def _legendre_phase(cos_t: np.ndarray, chi: np.ndarray) -> np.ndarray:
    """p(cos θ) = Σ (2l+1)/(4π) χ_l P_l(cos θ) (1/sr)."""
    coef = (2 * np.arange(chi.size) + 1) * chi / (4.0 * np.pi)
    return np.polynomial.legendre.legval(cos_t, coef)


def phase_matrices(q: Quadrature, chi: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(P_same, P_opposite, p_beam_same, p_beam_opposite) on the quadrature (1/sr).

    P_same[i, j]: from direction j into i in the same hemisphere, averaged over
    the node pair ±φ_j; P_opposite: into the other hemisphere. p_beam_*: from
    the normal beam direction. Both matrices are symmetric (reciprocity: p depends on the angle between the two
    directions only). A quadrature integrates the truncated series only approximately (after a split at a
    critical angle each sub-rule has N_μ/2 nodes: columns summed to 0.992–1.012 at 4 × 6, g 0.8–0.9), so the
    matrices are scaled as D P D with the diagonal D that makes every column scatter exactly unit probability
    (:func:`_reciprocal_scaling`): energy is conserved and the scaled matrices stay symmetric, where dividing each
    column by its own sum broke the symmetry.
    """
    if q.n_phi == 0:  # azimuthal average: Σ (2l+1)/(4π) χ_l P_l(μ) P_l(±μ′) (the addition theorem's m = 0 term)
        lv = np.polynomial.legendre.legvander(q.mu, chi.size - 1)  # (N, L) P_l(μ_i)
        coef = (2 * np.arange(chi.size) + 1) * chi / (4.0 * np.pi)
        same, opp = (lv * coef) @ lv.T, (lv * coef * (-1.0) ** np.arange(chi.size)) @ lv.T
    else:
        same, opp = _azimuth_pairs(q, chi)
    d = _reciprocal_scaling(same + opp, q.w)
    same, opp = d[:, None] * same * d[None, :], d[:, None] * opp * d[None, :]
    b_same, b_opp = _legendre_phase(q.mu, chi), _legendre_phase(-q.mu, chi)
    b_norm = float((b_same + b_opp) @ q.w)
    return same, opp, b_same / b_norm, b_opp / b_norm


def _azimuth_pairs(q: Quadrature, chi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(same, opposite hemisphere) phase matrices on a product quadrature, each node standing for ±φ (1/sr)."""
    s = np.sqrt(1.0 - q.mu**2)
    mm = np.outer(q.mu, q.mu)
    ss = np.outer(s, s)
    cm = np.cos(q.phi[:, None] - q.phi[None, :])
    cp = np.cos(q.phi[:, None] + q.phi[None, :])
    same = 0.5 * (_legendre_phase(mm + ss * cm, chi) + _legendre_phase(mm + ss * cp, chi))
    opp = 0.5 * (_legendre_phase(-mm + ss * cm, chi) + _legendre_phase(-mm + ss * cp, chi))
    return same, opp


def _reciprocal_scaling(P: np.ndarray, w: np.ndarray, tol: float = 1e-14, max_iter: int = 500) -> np.ndarray:
    """Positive d with Σ_i d_i P_ij d_j w_i = 1 for every j, for a symmetric P with positive column sums.

    The symmetric Sinkhorn–Knopp iteration d ← d / √(d ⊙ Pᵀ(w d)) (Knight 2008), which converges for the
    nearly normalised matrices a quadrature gives in a few dozen steps (the last iterate is returned if
    ``max_iter`` steps do not reach ``tol``).
    """
    d = 1.0 / np.sqrt(np.maximum(P.T @ w, 1e-300))
    for _ in range(max_iter):
        col = d * (P.T @ (w * d))
        if np.max(np.abs(col - 1.0)) < tol:
            return d
        d = d / np.sqrt(np.maximum(col, 1e-300))
    return d


@dataclass
class Slab:
    """Transport operators of a homogeneous slab, per element (leading axis: a frequency, or a channel and a
    frequency), lit from either face (symmetric).

    R, T: (K, N, N) radiance → radiance (quadrature weights included); T holds the
    unscattered diagonal. u, d: (K, N) radiance leaving the top (up) and the bottom
    (down) for a unit-flux normal beam entering the top; e (K,): the beam left at the bottom.
    """

    R: np.ndarray
    T: np.ndarray
    u: np.ndarray
    d: np.ndarray
    e: np.ndarray


def _one_minus_exp_over(x: np.ndarray, dz: float) -> np.ndarray:
    """(1 − e^{−xΔ})/x, Re x ≥ 0; Δ at x = 0."""
    y = x * dz
    small = np.abs(y) < 1e-8
    with np.errstate(divide="ignore", invalid="ignore"):
        out = -np.expm1(-y) / x
    return np.where(small, dz * (1.0 - 0.5 * y), out)


def _mv(A: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Batched matrix–vector product (K, N, N) · (K, N)."""
    return np.einsum("kij,kj->ki", A, v)


def _streaming_of(q: Quadrature) -> tuple[np.ndarray, np.ndarray]:
    """(1/μ, i sx/μ per unit k) in the real basis (N, N): the extinction and transverse parts of the generator."""
    V = real_basis(q.n_mu, q.n_phi)
    return ((V.conj().T @ np.diag(1.0 / q.mu) @ V).real, (V.conj().T @ np.diag(1j * q.sx / q.mu) @ V).real)


@lru_cache(maxsize=32)
def _streaming(n_mu: int, n_phi: int, mu_c) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_streaming_of` the quadrature (n_μ, n_φ, μ_c) (cached)."""
    return _streaming_of(quadrature(n_mu, n_phi, mu_c))


def _scattering_operators(phases, q: Quadrature) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per unit σs, in the real basis: (P_same W/μ, P_opp W/μ, beam → down /μ, beam → up /μ)."""
    same, opp, b_same, b_opp = phases
    V = real_basis(q.n_mu, q.n_phi)
    to = lambda A: (V.conj().T @ (A * q.w[None, :] / q.mu[:, None]) @ V).real  # noqa: E731
    return to(same), to(opp), ((b_same / q.mu) @ V.conj()).real, ((b_opp / q.mu) @ V.conj()).real


@lru_cache(maxsize=256)
def _scattering_of(n_mu: int, n_phi: int, mu_c, g: float):
    """:func:`_scattering_operators` of the δ-M Henyey–Greenstein g on that quadrature (cached)."""
    return _scattering_operators(_phases(n_mu, n_phi, mu_c, g), quadrature(n_mu, n_phi, mu_c))


def _slab_elements(k: np.ndarray, sigma_t: np.ndarray, sigma_s: np.ndarray, ops, streaming, q: Quadrature,
                   thickness_mm: float) -> Slab:
    """Operators of one slab for a batch of elements, each its own (k, σt, σs) (1/mm), all with the phase function
    whose scattering operators are ``ops`` (:func:`_scattering_operators`) on ``q`` (whose :func:`_streaming_of`
    is ``streaming``)."""
    k, st, ss = (np.asarray(x, dtype=float) for x in (k, sigma_t, sigma_s))
    scatters = ss > 0.0
    if not np.all(scatters):  # attenuation only, then the scattering elements filled in
        out = _clear_slab(k, st, q, thickness_mm)
        if np.any(scatters):
            sub = _slab_elements(k[scatters], st[scatters], ss[scatters], ops, streaming, q, thickness_mm)
            for name in ("R", "T", "u", "d", "e"):
                getattr(out, name)[scatters] = getattr(sub, name)
        return out
    R, T, u, d = slab_operators(*_generator(k, st, ss, ops, streaming), st, thickness_mm)
    return Slab(R, T, u, d, np.exp(-st * thickness_mm) if math.isfinite(thickness_mm) else np.zeros_like(st))


def _generator(k: np.ndarray, sigma_t: np.ndarray, sigma_s: np.ndarray, ops, streaming
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(α, β, m⁺, m⁻) of :mod:`.discrete_ordinates` for a batch of elements (k, σt, σs each (E,), 1/mm)."""
    S, B, b_down, b_up = ops
    inv_mu, transverse = streaming
    col = lambda x: x[:, None, None]  # noqa: E731
    alpha = col(sigma_t) * inv_mu[None]  # σt/μ − σs S + k i sx/μ, in place
    alpha -= col(sigma_s) * S[None]
    alpha += col(k) * transverse[None]
    return alpha, col(sigma_s) * B[None], sigma_s[:, None] * b_down[None], sigma_s[:, None] * b_up[None]


def _clear_slab(k: np.ndarray, sigma_t: np.ndarray, q: Quadrature, thickness_mm: float) -> Slab:
    """A layer that does not scatter: attenuation only."""
    K, N = len(k), q.mu.size
    zeros = np.zeros((K, N, N))
    if math.isinf(thickness_mm):
        return Slab(zeros, zeros.copy(), np.zeros((K, N)), np.zeros((K, N)), np.zeros(K))
    a = (sigma_t[:, None] + 1j * np.asarray(k, dtype=float)[:, None] * q.sx[None, :]) / q.mu[None, :]
    T = np.zeros((K, N, N), dtype=complex)
    T[:, np.arange(N), np.arange(N)] = np.exp(-a * thickness_mm)
    T = to_real(T, real_basis(q.n_mu, q.n_phi))
    return Slab(zeros, T, np.zeros((K, N)), np.zeros((K, N)), np.exp(-sigma_t * thickness_mm))


def slab(k: np.ndarray, sigma_t: float, sigma_s: float, phases, q: Quadrature, thickness_mm: float) -> Slab:
    """Operators of a homogeneous slab of any thickness (``inf``: a half-space) on frequencies ``k`` (1/mm), with
    the phase matrices ``phases`` on the quadrature ``q``."""
    k = np.asarray(k, dtype=float)
    return _slab_elements(k, np.full(k.size, float(sigma_t)), np.full(k.size, float(sigma_s)),
                          _scattering_operators(phases, q), _streaming_of(q), q, thickness_mm)


#: Layers (one channel, one angular setting) whose operators :func:`layer_slabs` keeps, per frequency, so a slider
#: or a lookup sample re-solves only the layer it changes. A 21-wavelength skin holds 84 (both layers at the
#: profile's setting and at the totals'); 256 keep a bake's own layers through its four melanin samples, so the
#: hemoglobin samples after them reuse its epidermis (128 had evicted it: 711 epidermis solves in the hemoglobin
#: map instead of 70, that map 17 % slower). Measured 20 MB full (an epidermis at 30 frequencies ~0.3 MB).
LAYER_CACHE_SIZE = 256
_LAYER_CACHE: OrderedDict = OrderedDict()
_LAYER_LOCK = threading.Lock()


#: A finite layer's operators are analytic in the frequency k, and even or odd in it (R(−k) = S R(k) S, S the
#: mirror signs of the real basis, :func:`_mirror_signs`), with their nearest singularities a few tenths of σt and
#: of 1/d away. So below LOW_K = min(LOW_KAPPA σt, LOW_DEPTH / d) they are interpolated from LOW_NODES exact solves
#: at the non-negative Chebyshev nodes of [−LOW_K, LOW_K] (k = 0 one of them; the negative ones by the symmetry,
#: a polynomial of degree 2·LOW_NODES − 2): about half of an epidermis's frequencies. Measured on the stack it builds
#: (the multiply scattered R̂(k) under the rough face; fitzpatrick_i/iii/vi, epidermis 0.05–3 mm): within 2.2e-6,
#: the operators within 3e-5 of their largest entry (0.2 σt or no 1/d bound: 1e-4–5e-3 off; 3 nodes: 2e-4).
LOW_KAPPA, LOW_DEPTH, LOW_NODES = 0.1, 0.5, 4


def low_frequency_reach(sigma_t, thickness_mm: float):
    """LOW_K = min(LOW_KAPPA σt, LOW_DEPTH / d) (1/mm; σt a float or an array): up to where a finite layer's
    operators are interpolated (at the settings where :func:`_interpolates_low` holds)."""
    return np.minimum(LOW_KAPPA * sigma_t, LOW_DEPTH / thickness_mm)


def _interpolates_low(q: Quadrature) -> bool:
    """Whether a finite layer's low frequencies are interpolated on this quadrature: not for the azimuthal average
    (k = 0 only) nor at the finest setting (the converged reference solves every frequency)."""
    return q.n_phi > 0 and (q.n_mu, q.n_phi) != SETTINGS[-1][1:3]


def low_frequency_nodes(sigma_t: float, thickness_mm: float) -> np.ndarray:
    """The non-negative Chebyshev nodes (1/mm, ascending, 0 first) from which :func:`layer_slabs` interpolates a
    finite layer's operators at 0 < k ≤ LOW_K (its last entry, not a node, is LOW_K itself)."""
    top = float(low_frequency_reach(sigma_t, thickness_mm))
    n = 2 * LOW_NODES - 1
    x = top * np.cos(np.pi * (np.arange(LOW_NODES) + 0.5) / n)[::-1]  # the non-negative half, ascending
    x[0] = 0.0  # cos(π/2), round-off
    return np.append(x, top)


def _low_frequency_weights(x: np.ndarray, k: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(a, b) (K, LOW_NODES): the Lagrange weights at ``k`` (K,) of the non-negative Chebyshev nodes x_p (0 first;
    the first LOW_NODES of :func:`low_frequency_nodes`; (LOW_NODES,), or (K, LOW_NODES): each k its own medium's)
    and of −x_p (b₀ = 0: k = 0 is one node), so that f(k) = Σ a_p f(x_p) + S (Σ b_p f(x_p)) S. Barycentric, with
    the Chebyshev points' own weights (−1)^j sin((2j + 1)π/2n) (Berrut & Trefethen 2004, eq. 5.1)."""
    x = np.broadcast_to(x, (k.size, x.shape[-1]))
    P = x.shape[1] - 1
    n = 2 * P + 1
    full = np.concatenate([-x[:, :0:-1], x], axis=1)  # −x_P … −x_1, 0, x_1 … x_P: cos((2j + 1)π/2n) descending
    j = np.arange(n)[::-1]
    w = (-1.0) ** j * np.sin((2 * j + 1) * np.pi / (2 * n))
    lag = w[None, :] / (k[:, None] - full)
    lag /= lag.sum(axis=1, keepdims=True)
    return lag[:, P:], np.concatenate([np.zeros((k.size, 1)), lag[:, P - 1::-1]], axis=1)


@lru_cache(maxsize=32)
def _mirror_signs(n_mu: int, n_phi: int) -> np.ndarray:
    """Signs s (N,) of the real basis under the mirror x → −x (:func:`real_basis`: +1 for e⁺, −1 for e⁻), with which
    every operator at −k is S A(k) S, S = diag(s)."""
    n = n_mu * n_phi
    mirror = np.zeros((n, n))
    for m in range(n_mu):
        for b in range(n_phi):
            mirror[m * n_phi + b, m * n_phi + n_phi - 1 - b] = 1.0
    V = real_basis(n_mu, n_phi)
    return np.round(np.diag((V.conj().T @ mirror @ V).real))


def layer_slabs(k: np.ndarray, sigma_t: np.ndarray, sigma_s: np.ndarray, g: np.ndarray, q: Quadrature, mu_c,
                thickness_mm: float) -> Slab:
    """Operators of one layer for a batch of elements (k, σt, σs, g each (E,): the δ-M-scaled medium of a channel
    at a frequency), each frequency's operators remembered per medium, so a stack that changes one layer (a lookup
    sample, a slider) re-solves only that layer at the frequencies both share. The missing elements of every
    medium are solved in one batch; with a :mod:`.halfspace_table` for the medium's phase function and directions
    a half-space is read from it, and a finite slab built from its tabulated half-space (:func:`_slab_from_table`).
    A finite layer's low frequencies (below :data:`LOW_KAPPA` σt and :data:`LOW_DEPTH`/d) are interpolated from its
    :func:`low_frequency_nodes`, except at the finest setting (the converged reference solves every one).
    """
    k, st, ss, gg = (np.asarray(x, dtype=float) for x in (k, sigma_t, sigma_s, g))
    semi = math.isinf(thickness_mm)
    if k.size == 0:  # nothing asked (every element of the batch in another form: :func:`propagated_layer`)
        N = q.mu.size
        return Slab(np.zeros((0, N, N)), np.zeros((0, N, N)), np.zeros((0, N)), np.zeros((0, N)), np.zeros(0))
    media = list(zip(st.tolist(), ss.tolist(), gg.tolist()))
    with _LAYER_LOCK:
        nodes_of = _media_entries(_LAYER_CACHE, media, lambda m: (*m, thickness_mm, q.n_mu, q.n_phi, mu_c))
        kk = k.tolist()
        missing = [i for i, (m, x) in enumerate(zip(media, kk)) if x not in nodes_of[m]]
        interpolates = not semi and _interpolates_low(q)
    low: dict = {}  # medium → the missing frequencies interpolated from its low-frequency nodes
    jobs: dict = {}  # (medium, k) → solved exactly
    reach: dict = {}  # medium → (LOW_K, its nodes as floats), or None where it is solved at every frequency
    for i in missing:
        m, x = media[i], kk[i]
        if m not in reach:
            nodes = low_frequency_nodes(m[0], thickness_mm).tolist() if interpolates and m[1] > 0 else None
            reach[m] = None if nodes is None else (nodes[-1], nodes[:-1])
        if reach[m] is not None and 0.0 < x <= reach[m][0] and x not in reach[m][1]:
            if m not in low:
                low[m] = []
                jobs.update(((m, n), None) for n in reach[m][1] if n not in nodes_of[m])
            low[m].append(x)
        else:
            jobs[(m, x)] = None
    if jobs:
        groups = {}  # elements of the same g share the scattering operators (a skin's layers: one g)
        if len({m[2] for m in nodes_of}) == 1:  # (every job's medium is one of the batch's)
            groups[next(iter(jobs))[0][2]] = list(jobs)
        else:
            for m, x in jobs:
                groups.setdefault(m[2], []).append((m, x))
        for g_value, members in groups.items():
            kj, sj, ssj = np.array([(x, m[0], m[1]) for m, x in members]).T.copy()
            key = (q.n_mu, q.n_phi, mu_c, g_value)
            ops, streaming = _scattering_of(q.n_mu, q.n_phi, mu_c, g_value), _streaming(q.n_mu, q.n_phi, mu_c)
            tab = halfspace_table.table(key, halfspace_solver(key))  # the default skin's g and face
            if tab is None and q.n_phi == 0 and q.n_mu == TOTALS_MU[SETTINGS[0][1:3]]:  # its totals' solve
                tab = halfspace_table.azimuthal_table(key, halfspace_solver(key))
            if tab is not None and semi:
                new = _halfspace_from_table(tab, kj, sj, ssj, ops, streaming, q)
            elif tab is not None:
                new = _slab_from_table(tab, kj, sj, ssj, ops, streaming, q, thickness_mm)
            else:
                new = _slab_elements(kj, sj, ssj, ops, streaming, q, thickness_mm)
            _keep(nodes_of, members, (new.R, None if semi else new.T, new.u, None if semi else new.d))
    if low:  # every medium's interpolated frequencies in one pass
        s = _mirror_signs(q.n_mu, q.n_phi)
        flip = np.outer(s, s)
        wanted = [(m, x) for m, xs in low.items() for x in xs]
        which = np.repeat(np.arange(len(low)), [len(xs) for xs in low.values()])  # each one's medium
        nodes = np.array([reach[m][1] for m in low])  # (media, LOW_NODES)
        a, b = _low_frequency_weights(nodes[which], np.array([x for _, x in wanted]))
        at = _gather([nodes_of[m][n] for m in low for n in reach[m][1]], 4)  # the nodes' operators
        # f(k) = Σ a_p f(x_p) + S (Σ b_p f(x_p)) S = [a | b] · [f(x_p); S f(x_p) S] per medium: the four operators
        # side by side as columns, every medium's elements (consecutive in ``wanted``) padded to the most any
        # medium has, so that one batched product interpolates them all
        N, M = q.mu.size, len(low)
        cols = np.concatenate([A.reshape(M, LOW_NODES, -1) for A in at], axis=2)  # (media, nodes, 2N² + 2N)
        signs = np.concatenate([flip.ravel(), flip.ravel(), s, s])
        counts = np.bincount(which, minlength=M)
        slot = np.arange(which.size) - np.repeat(np.cumsum(counts) - counts, counts)  # its row in its medium
        weights = np.zeros((M, int(counts.max()), 2 * LOW_NODES))
        weights[which, slot] = np.concatenate([a, b], axis=1)
        out = (weights @ np.concatenate([cols, cols * signs], axis=1))[which, slot]
        R, T = (out[:, j * N * N:(j + 1) * N * N].reshape(-1, N, N) for j in (0, 1))
        u, d = out[:, 2 * N * N:2 * N * N + N], out[:, 2 * N * N + N:]
        _keep(nodes_of, wanted, (R, T, u, d))
    R, T, u, d = _gather([nodes_of[m][x] for m, x in zip(media, kk)], 2 if semi else 4)
    if semi:
        return Slab(R, np.zeros_like(R), u, np.zeros_like(u), np.zeros(k.size))
    return Slab(R, T, u, d, np.exp(-st * thickness_mm))


def _keep(nodes_of: dict, members: list, block: tuple) -> None:
    """Remember the j-th element of ``block`` (R, T, u, d: (E, …) arrays, read-only from here on; T, d None for a
    half-space) as medium m's operators at frequency x, for each (m, x) = members[j] (:func:`layer_slabs`)."""
    for A in block:
        if A is not None:
            A.flags.writeable = False
    with _LAYER_LOCK:
        for j, (m, x) in enumerate(members):
            nodes_of[m][x] = (block, j)


def _gather(rows: list, fields: int) -> tuple:
    """(R, T, u, d) (each (E, …), T and d None where ``fields`` is 2: a half-space) of the remembered elements
    ``rows`` = [(block, j), …] (:func:`_keep`): one gather per block they come from; the block's own arrays where
    the rows are all of one block in order (a layer solved in one batch)."""
    blocks = {id(b): b for b, _ in rows}
    names = [0, 2] if fields == 2 else [0, 1, 2, 3]
    js = np.fromiter((j for _, j in rows), dtype=np.intp, count=len(rows))
    if len(blocks) == 1:
        block = next(iter(blocks.values()))
        whole = js.size == block[0].shape[0] and np.array_equal(js, np.arange(js.size))
        parts = [block[f] if whole else block[f][js] for f in names]
    else:
        index = {key: n for n, key in enumerate(blocks)}
        which = np.fromiter((index[id(b)] for b, _ in rows), dtype=np.intp, count=len(rows))
        first = next(iter(blocks.values()))
        parts = [np.empty((js.size, *first[f].shape[1:])) for f in names]
        for n, block in enumerate(blocks.values()):
            sel = np.flatnonzero(which == n)
            for out, f in zip(parts, names):
                out[sel] = block[f][js[sel]]
    return (parts[0], None, parts[1], None) if fields == 2 else tuple(parts)


def _table_variables(k: np.ndarray, sigma_t: np.ndarray, sigma_s: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(ω, κ = k/σt, which elements the table covers) of a batch of elements."""
    omega = np.divide(sigma_s, sigma_t, out=np.zeros(k.size), where=sigma_t > 0)
    kappa = np.divide(k, sigma_t, out=np.full(k.size, np.inf), where=sigma_t > 0)
    return omega, kappa, halfspace_table.covered(omega, kappa)


def _halfspace_from_table(tab: dict, k: np.ndarray, sigma_t: np.ndarray, sigma_s: np.ndarray, ops, streaming,
                          q: Quadrature) -> Slab:
    """Half-space operators (R, u; T, d, e unused) of a batch of elements from a :mod:`.halfspace_table` table, the
    elements outside its range solved directly."""
    omega, kappa, hit = _table_variables(k, sigma_t, sigma_s)
    if hit.all():  # the usual case: no copy into a result filled piecewise
        R, u = halfspace_table.lookup(tab, omega, kappa)
        return Slab(R, None, u, None, None)
    R, u = np.zeros((k.size, q.mu.size, q.mu.size)), np.zeros((k.size, q.mu.size))
    if hit.any():
        R[hit], u[hit] = halfspace_table.lookup(tab, omega[hit], kappa[hit])
    direct = _slab_elements(k[~hit], sigma_t[~hit], sigma_s[~hit], ops, streaming, q, math.inf)
    R[~hit], u[~hit] = direct.R, direct.u
    return Slab(R, None, u, None, None)


def _slab_from_table(tab: dict, k: np.ndarray, sigma_t: np.ndarray, sigma_s: np.ndarray, ops, streaming,
                     q: Quadrature, thickness_mm: float) -> Slab:
    """Finite-slab operators of a batch of elements from their media's half-space reflection in a
    :mod:`.halfspace_table` table (:func:`.discrete_ordinates.slab_from_halfspace`: no eigenproblem); the elements
    outside the table's range solved directly."""
    omega, kappa, covered = _table_variables(k, sigma_t, sigma_s)
    e = np.exp(-sigma_t * thickness_mm)
    hit = np.flatnonzero(covered)
    if hit.size:
        R_inf, u_inf = halfspace_table.lookup(tab, omega[hit], kappa[hit])
        alpha, beta, m_down, _ = _generator(k[hit], sigma_t[hit], sigma_s[hit], ops, streaming)
        tabled = slab_from_halfspace(alpha, beta, m_down, sigma_t[hit], R_inf, u_inf, thickness_mm)
        if hit.size == k.size:  # the usual case: every element from the table
            return Slab(*tabled, e)
    N = q.mu.size
    out = Slab(np.empty((k.size, N, N)), np.empty((k.size, N, N)), np.empty((k.size, N)), np.empty((k.size, N)), e)
    rest = ~covered
    direct = _slab_elements(k[rest], sigma_t[rest], sigma_s[rest], ops, streaming, q, thickness_mm)
    for j, name in enumerate(("R", "T", "u", "d")):
        if hit.size:
            getattr(out, name)[hit] = tabled[j]
        getattr(out, name)[rest] = getattr(direct, name)
    return out


@lru_cache(maxsize=32)
def halfspace_solver(key):
    """solve(ω, κ) → (R, u) of half-spaces at σt = 1 for ``key`` = (N_μ, N_φ, μ_c, g), in chunks over the worker
    threads: what :mod:`.halfspace_table` tabulates. Its attributes ``balance`` (√(μw) of each real-basis
    direction: the weights are the same for a mirror pair, so diag(μw) stays diagonal in that basis) and ``mirror``
    (:func:`_mirror_signs`) are the reciprocity under which :func:`.halfspace_table.pack` keeps one triangle of R.
    Made once per key (it holds nothing that depends on a skin)."""
    n_mu, n_phi, mu_c, g = key
    q, ops, streaming = quadrature(n_mu, n_phi, mu_c), _scattering_of(*key), _streaming(n_mu, n_phi, mu_c)

    def solve(omega: np.ndarray, kappa: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        chunks = np.array_split(np.arange(omega.size), max(1, omega.size // 512))
        parts = in_parallel(lambda i: _slab_elements(kappa[i], np.ones(i.size), omega[i], ops, streaming, q,
                                                     math.inf), chunks)
        return np.concatenate([p.R for p in parts]), np.concatenate([p.u for p in parts])

    # diag(Vᴴ diag(μw) V): each real-basis column's share |V|² of its directions' μw
    solve.balance = np.sqrt((np.abs(real_basis(n_mu, n_phi)) ** 2).T @ (q.mu * q.w))
    solve.mirror = _mirror_signs(n_mu, n_phi) if n_phi > 0 else np.ones(q.mu.size)
    return solve


def clear_layer_cache() -> None:
    """Forget :func:`layer_slabs`' and :func:`propagated_layer`'s operators (the bench's cold timings)."""
    with _LAYER_LOCK:
        _LAYER_CACHE.clear()
        _PROPAGATOR_CACHE.clear()


#: :func:`propagated_layer`'s half-space forms, per medium and frequency (the same bound as :data:`_LAYER_CACHE`).
_PROPAGATOR_CACHE: OrderedDict = OrderedDict()


def _media_entries(cache: OrderedDict, media: list, key_of) -> dict:
    """{medium: its per-frequency dict in ``cache``} (created where missing, moved to the cache's recent end; the
    oldest dropped beyond :data:`LAYER_CACHE_SIZE`); call with :data:`_LAYER_LOCK` held."""
    nodes_of = {}
    for medium in dict.fromkeys(media):
        key = key_of(medium)
        nodes = cache.pop(key, None)
        if nodes is None:  # (not ``or {}``: a medium another thread is still solving has an empty dict here,
            nodes = {}     # and replacing it would lose that thread's results)
        cache[key] = nodes_of[medium] = nodes
    while len(cache) > LAYER_CACHE_SIZE:
        cache.popitem(last=False)
    return nodes_of


def propagated_layer(k: np.ndarray, sigma_t: np.ndarray, sigma_s: np.ndarray, g: np.ndarray, q: Quadrature, mu_c,
                     thickness_mm: float) -> tuple[np.ndarray, tuple | None]:
    """(P, (R∞, G, u∞, L⁺(d))): for the elements P (indices into the batch) of a finite layer that
    :func:`layer_slabs` would build from its medium's tabulated half-space and solve exactly (above its
    :func:`low_frequency_nodes`), the half-space form :func:`.discrete_ordinates.upward_under_face` takes — the
    table's R∞ and u∞ and :func:`.discrete_ordinates.halfspace_propagator`'s G and L⁺(d) — instead of the slab's R
    and T; remembered per medium and frequency like :func:`layer_slabs`' operators. P is empty where the layer has
    no table (another g, face or setting, the finest setting, several g in one batch)."""
    none = (np.zeros(0, dtype=np.intp), None)
    gg = np.asarray(g, dtype=float)
    if not math.isfinite(thickness_mm) or not _interpolates_low(q) or gg.size == 0 or np.any(gg != gg[0]):
        return none
    key = (q.n_mu, q.n_phi, mu_c, float(gg[0]))
    tab = halfspace_table.table(key, halfspace_solver(key))
    if tab is None:
        return none
    k, st, ss = (np.asarray(x, dtype=float) for x in (k, sigma_t, sigma_s))
    omega, kappa, covered = _table_variables(k, st, ss)
    idx = np.flatnonzero(covered & (k > low_frequency_reach(st, thickness_mm)))  # (covered: ω ≥ 0.3, so σs > 0)
    if not idx.size:
        return none
    media, kk = list(zip(st[idx].tolist(), ss[idx].tolist())), k[idx].tolist()
    with _LAYER_LOCK:
        nodes_of = _media_entries(_PROPAGATOR_CACHE, media,
                                  lambda m: (*m, key[3], thickness_mm, q.n_mu, q.n_phi, mu_c))
        missing = [i for i, (m, x) in enumerate(zip(media, kk)) if x not in nodes_of[m]]
    if missing:
        j = idx[missing]
        R_inf, u_inf = halfspace_table.lookup(tab, omega[j], kappa[j])
        alpha, beta, m_down, _ = _generator(k[j], st[j], ss[j], _scattering_of(*key), _streaming(*key[:3]))
        G, down = halfspace_propagator(alpha, beta, m_down, st[j], R_inf, u_inf, thickness_mm)
        _keep(nodes_of, [(media[i], kk[i]) for i in missing], (R_inf, G, u_inf, down))
    return idx, _gather([nodes_of[m][x] for m, x in zip(media, kk)], 4)


@dataclass
class Interior:
    """A stack of slabs between its two faces, lit from either side (all per element, real basis).

    Rt, Tt: diffuse light arriving at the top (reflected up, transmitted to the bottom);
    Rb, Tb: the same from the bottom. ut, dt: radiance leaving the top (up) and the bottom
    (down) for a unit beam entering the top going down; ub, db: leaving the bottom (down)
    and the top (up) for a unit beam entering the bottom going up; e (K,): beam transmission.
    """

    Rt: np.ndarray
    Tt: np.ndarray
    Rb: np.ndarray
    Tb: np.ndarray
    ut: np.ndarray
    dt: np.ndarray
    ub: np.ndarray
    db: np.ndarray
    e: np.ndarray

    @staticmethod
    def of(s: Slab) -> "Interior":
        """A homogeneous slab, the same from both sides."""
        return Interior(s.R, s.T, s.R, s.T, s.u, s.d, s.u, s.d, s.e)


def _cover(a: Interior, R_b: np.ndarray, u_b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(R, u) of ``a`` on top of a body lit from the top only (reflection R_b, beam response u_b).

    Half of :func:`_add` (one inverse instead of two): what a stack on a half-space needs, since nothing lights it
    from below.
    """
    Xu = np.linalg.inv(np.eye(a.Rt.shape[-1])[None] - R_b @ a.Rb)  # upward light at the interface, all bounces
    U = _mv(Xu, a.e[:, None] * u_b + _mv(R_b, a.dt))
    return a.Rt + a.Tb @ Xu @ R_b @ a.Tt, a.ut + _mv(a.Tb, U)


@lru_cache(maxsize=64)
def _face(n_mu: int, n_phi: int, mu_c: float | tuple[float, ...], eta: float, roughness: float = 0.0
          ) -> tuple[np.ndarray, np.ndarray, float, np.ndarray]:
    """(Fresnel reflection operator, flux leaving per unit radiance — real basis —, F at normal incidence, flux
    leaving per direction) of a face of relative index η on that quadrature (cached). ``roughness`` > 0: a rough
    (GGX) face, each direction reflected back with the rough surface's internal reflectance
    (:func:`.fresnel.rough_internal_reflectance`, moment-matched to the rule: :func:`_rough_face_reflectance`) into
    its mirror direction (the spread of the reflected light over directions is left out)."""
    q, V = quadrature(n_mu, n_phi, mu_c), real_basis(n_mu, n_phi)
    if roughness > 0.0:
        F, F0 = _rough_face_reflectance(n_mu, mu_c, eta, roughness)
        F = np.repeat(F, max(n_phi, 1))  # each polar node's value in all its azimuths (quadrature's order)
    else:
        F = fresnel_unpolarised(q.mu, eta)
        F0 = float(fresnel_unpolarised(np.array([1.0]), eta)[0])
    leave = (1.0 - F) * q.mu * q.w  # flux through the face per unit radiance in each direction
    return to_real(np.diag(F).astype(complex)[None], V)[0], (leave @ V).real, F0, leave


#: Half-range moments ∫ μ^p (1 − F(μ)) dμ, p = 1 … ROUGH_FACE_MOMENTS, that a rough face's discrete escape
#: reproduces on each interval of the polar rule (:func:`_rough_face_reflectance`), and the Gauss nodes per interval
#: that integrate them.
ROUGH_FACE_MOMENTS, ROUGH_FACE_NODES = 2, 64


def _rough_face_reflectance(n_mu: int, mu_c, eta: float, roughness: float) -> tuple[np.ndarray, float]:
    """(F at each polar node of :func:`quadrature` (N_μ,), F at normal incidence) of a rough (GGX) face seen from
    inside: the rough internal reflectance at each node, changed as little as possible (least squares) so that on
    each interval of the rule the nodes' escape e_i = 1 − F_i reproduces the exact half-range moments

        Σ_i w_i μ_i^p e_i = ∫ μ^p (1 − F(μ)) dμ,   p = 1, 2,

    i.e. the flux the face lets out of radiance that is linear in μ — the diffusive light whose boundary condition
    (the extrapolation length, from these two moments) shapes R(r) far from the entry point. A smooth face's
    escape is 0 beyond the critical angle and smooth before it, where the Gauss nodes integrate it already; a
    rough face's rises steeply through the critical cosine, and two nodes there mis-integrated it (the first moment
    of [0, μ_c] 0.0240 for 0.0320 at roughness 0.4): fitzpatrick_i/iii/vi under roughness 0.4, 4 × 6 directions,
    R(r) was 2.2–3.9 % off the converged 8 × 10 from 2ℓ of the dermis out (to 10⁻³…10⁻⁵ of R(0.05 mm)), 0.9–1.7 %
    with the moments matched (a smooth face: 0.65–1.06 %); totals move < 1e-4. A node whose escape would leave
    [0, 1] is held at the bound and the others match the first moments they can (the skin's face at 4 × 6: the
    grazing node of [0, μ_c] lets nothing out, the other the interval's whole first moment)."""
    from .fresnel import rough_internal_reflectances

    rows = mu_intervals(n_mu, mu_c)
    fine = [_gauss_on(lo, hi, ROUGH_FACE_NODES) for lo, hi, _, _ in rows]
    nodes = np.concatenate([mu for _, _, mu, _ in rows])
    values = rough_internal_reflectances(eta, roughness, np.concatenate([nodes, *(xs for xs, _ in fine), [1.0]]))
    F_nodes, F_fine = values[:nodes.size], values[nodes.size:-1].reshape(len(rows), -1)
    out, at = [], 0
    for (_, _, mu, wmu), (xs, ws), F_x in zip(rows, fine, F_fine):
        e = 1.0 - F_nodes[at:at + mu.size]
        at += mu.size
        powers = np.arange(1, min(mu.size, ROUGH_FACE_MOMENTS) + 1)[:, None]
        A = wmu[None, :] * mu[None, :] ** powers
        exact = (ws[None, :] * xs[None, :] ** powers * (1.0 - F_x)[None, :]).sum(axis=1)
        free = np.ones(mu.size, dtype=bool)
        for _ in range(mu.size):  # a node whose escape would leave [0, 1] is held there, the rest matched again
            k = min(int(free.sum()), powers.size)
            B = A[:k][:, free]
            e[free] += B.T @ np.linalg.solve(B @ B.T, exact[:k] - A[:k] @ e)
            off = free & ((e < 0.0) | (e > 1.0))
            if not off.any():
                break
            e[off] = np.clip(e[off], 0.0, 1.0)
            free &= ~off
            if not free.any():
                break
        out.append(1.0 - e)
    return np.concatenate(out), float(values[-1])


def _add(a: Interior, b: Interior) -> Interior:
    """``a`` on top of ``b`` (the adding equations, both directions and both beams)."""
    eye = np.eye(a.Rt.shape[-1])[None]
    ea, eb = a.e[:, None], b.e[:, None]
    Xd = np.linalg.inv(eye - a.Rb @ b.Rt)  # downward light between the two, all bounces
    Xu = np.linalg.inv(eye - b.Rt @ a.Rb)  # upward light between the two, all bounces
    D = _mv(Xd, a.dt + ea * _mv(a.Rb, b.ut))  # beam from the top
    U = ea * b.ut + _mv(b.Rt, D)
    U2 = _mv(Xu, b.db + eb * _mv(b.Rt, a.ub))  # beam from the bottom
    D2 = eb * a.ub + _mv(a.Rb, U2)
    return Interior(
        Rt=a.Rt + a.Tb @ Xu @ b.Rt @ a.Tt,
        Tt=b.Tt @ Xd @ a.Tt,
        Rb=b.Rb + b.Tt @ Xd @ a.Rb @ b.Tb,
        Tb=a.Tb @ Xu @ b.Tb,
        ut=a.ut + _mv(a.Tb, U),
        dt=ea * b.dt + _mv(b.Tt, D),
        ub=b.ub + _mv(b.Tt, D2),
        db=eb * a.db + _mv(a.Tb, U2),
        e=a.e * b.e,
    )


@lru_cache(maxsize=256)
def _phases(n_mu: int, n_phi: int, mu_c: float | tuple[float, ...], g: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """:func:`phase_matrices` of the δ-M-scaled Henyey–Greenstein g on that quadrature (cached: skin layers
    share one g, so every channel and layer reuses it)."""
    return phase_matrices(quadrature(n_mu, n_phi, mu_c), delta_m(g, legendre_order(n_mu, n_phi))[1])


def _delta_m_media(layer: Layer, order: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(σt*, σs*, g, fσs) per channel of a layer under δ-M at that order: f = g^{order+1} of the scattering is a
    forward peak that stays in the beam (:meth:`.Layer.scattering`'s σs and g; σs′ only: g = 0)."""
    sa, ss, g = (np.array(x) for x in zip(*(layer.scattering(c) for c in range(layer.sigma_a.size))))
    f = np.array([peak_fraction(float(x), order) for x in g])
    ss_m = ss * (1.0 - f)
    return sa + ss_m, ss_m, g, f * ss


def stack_spectra_channel(stack: Stack, c: int, k: np.ndarray, n_mu: int, n_phi: int
                          ) -> tuple[np.ndarray, np.ndarray, float, np.ndarray, float]:
    """(R̂_ms(k), T̂(k), T_collimated, R̂_ss(k), R_collimated) of channel c, per unit flux entering the top
    (:func:`stack_spectra_batch` for one channel)."""
    k = np.asarray(k, dtype=float)
    ms, T, coll, R_ss, r_coll = stack_spectra_batch(stack, np.full(k.size, c), k, n_mu, n_phi)
    return ms, T, float(coll[0]), R_ss, float(r_coll[0])


def stack_spectra_batch(stack: Stack, chans: np.ndarray, k: np.ndarray, n_mu: int, n_phi: int
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(R̂_ms, T̂, T_collimated, R̂_ss, R_collimated), each (E,), of a batch of elements: channel ``chans[e]`` at
    frequency ``k[e]`` (1/mm), per unit flux entering the top. One set of batched linear algebra for all of them
    (a profile's channels and frequencies together: the per-call overhead of small matrices is paid once).

    R̂_ms excludes the top layer's δ-M single scattering R̂_ss (returned for tests);
    T̂ is diffuse and includes the δ-M forward peak that left the beam. The beam
    bounces between the faces (Fresnel at normal incidence); the truly unscattered
    part of what leaves the top after such a bounce is ``R_collimated`` (a δ at
    r = 0, like T_collimated, and not in R̂_ms); the δ-M forward peak's share of
    it is near-axis diffuse light and stays in R̂_ms.
    """
    eta_top, eta_bot = stack.boundary_etas(0)[0], stack.boundary_etas(len(stack.layers) - 1)[1]
    faces = (eta_top,) if stack.layers[-1].is_semi_infinite else (eta_top, eta_bot)
    mu_c = _splits(tuple(round(critical_cosine(eta), 12) for eta in faces))  # every face's TIR kink
    q = quadrature(n_mu, n_phi, mu_c)
    order = legendre_order(n_mu, n_phi)
    chans = np.asarray(chans, dtype=int)
    k = np.asarray(k, dtype=float)
    E, N = k.size, q.mu.size
    parts = []
    ss = None
    log_ratio = np.zeros(E)  # ln(δ-M beam / true unscattered beam) = Σ f σs d
    on_halfspace = stack.layers[-1].is_semi_infinite and len(stack.layers) > 1
    top = None  # the top layer's elements in half-space form (:func:`propagated_layer`) and the rest; the top
    # layer of a stack on a half-space is finite (only the last layer may be semi-infinite)
    for i, layer in enumerate(stack.layers):
        st_m, ss_m, g, peak = (x[chans] for x in _delta_m_media(layer, order))
        d = float(layer.thickness_mm)
        if math.isfinite(d):
            log_ratio += peak * d
        if i == 0 and on_halfspace:
            p_idx, p_ops = propagated_layer(k, st_m, ss_m, g, q, mu_c, d)
            rest = np.setdiff1d(np.arange(E), p_idx)
            top = (p_idx, p_ops, np.exp(-st_m[p_idx] * d), rest)
            parts.append(Interior.of(layer_slabs(k[rest], st_m[rest], ss_m[rest], g[rest], q, mu_c, d))
                         if rest.size else None)
        else:
            parts.append(Interior.of(layer_slabs(k, st_m, ss_m, g, q, mu_c, d)))
        if i == 0:  # δ-M single scattering of the top layer, leaving the top face directly
            b_opp = np.stack([_phases(n_mu, n_phi, mu_c, float(x))[3] for x in g]) if len(set(g.tolist())) > 1 \
                else _phases(n_mu, n_phi, mu_c, float(g[0]))[3][None]
            a = (st_m[:, None] + 1j * k[:, None] * q.sx[None, :]) / q.mu[None, :]
            src = ss_m[:, None] * (b_opp / q.mu[None, :])
            ss = src * _one_minus_exp_over(a + st_m[:, None], d) if math.isfinite(d) else src / (a + st_m[:, None])
    F_t, out_t, F_t0, leave_t = _face(n_mu, n_phi, mu_c, eta_top, stack.roughness)
    R_ss = (ss @ leave_t).real
    zeros = np.zeros(E)
    if stack.layers[-1].is_semi_infinite:  # lit from the top only: fold the layers onto the half-space
        R_in, u_in = parts[-1].Rt, parts[-1].ut
        for part in reversed(parts[1:-1]):
            R_in, u_in = _cover(part, R_in, u_in)
        f = np.diag(F_t)  # the face's reflection is diagonal in the real basis (one Fresnel value per cosine)

        def under_face(R: np.ndarray, u: np.ndarray) -> np.ndarray:
            return np.linalg.solve(np.eye(N)[None] - R * f[None, None, :], u[..., None])[..., 0]  # R F: columns

        if not on_halfspace:
            U = under_face(R_in, u_in)
        else:
            p_idx, p_ops, e_p, rest = top
            U = np.empty((E, N))
            if rest.size:
                U[rest] = under_face(*_cover(parts[0], R_in[rest], u_in[rest]))
            if p_idx.size:
                R_inf, G, u_inf, down = p_ops
                U[p_idx] = upward_under_face(R_inf, u_inf, G, down, e_p, R_in[p_idx], u_in[p_idx], f)
        return U @ out_t - R_ss, zeros, zeros.copy(), R_ss, zeros.copy()
    inner = parts[0]
    for part in parts[1:]:
        inner = _add(inner, part)
    F_b, out_b, F_b0, _ = _face(n_mu, n_phi, mu_c, eta_bot)
    e = inner.e
    beam_down = 1.0 / (1.0 - F_t0 * F_b0 * e * e)  # the beam bouncing between the faces
    beam_up = F_b0 * e * beam_down
    s_top = beam_down[:, None] * inner.ut + beam_up[:, None] * inner.db
    s_bot = beam_down[:, None] * inner.dt + beam_up[:, None] * inner.ub
    # diffuse light between the faces: U (up, at the top face), D (down, at the bottom face)
    eye = np.eye(N)[None]
    f_t, f_b = np.diag(F_t)[None, None, :], np.diag(F_b)[None, None, :]  # diagonal faces: column scalings
    A = np.block([[eye - inner.Rt * f_t, -inner.Tb * f_b], [-inner.Tt * f_t, eye - inner.Rb * f_b]])
    X = np.linalg.solve(A, np.concatenate([s_top, s_bot], axis=1)[..., None])[..., 0]
    U, D = X[:, :N], X[:, N:]
    R_hat = U @ out_t + (1.0 - F_t0) * e * beam_up
    T_hat = D @ out_b
    # the δ-M beam keeps the forward peak: that part is near-axis diffuse light
    e_true = e * np.exp(-log_ratio)  # underflows to 0, never overflows
    bounce = 1.0 / (1.0 - F_t0 * F_b0 * e_true * e_true)
    coll = (1.0 - F_b0) * e_true * bounce
    r_coll = (1.0 - F_t0) * F_b0 * e_true * e_true * bounce
    T_hat = T_hat + ((1.0 - F_b0) * e * beam_down - coll)
    return R_hat - R_ss - r_coll, T_hat, coll, R_ss, r_coll


def _layer_key(layer: Layer, c: int) -> tuple[float, float, float, float, float]:
    """Channel c of a layer as a hashable (σa, σs, g, thickness, η)."""
    return (*layer.scattering(c), float(layer.thickness_mm), float(layer.eta))


class _ResultCache:
    """Per-channel results (R̂_ms, T̂, T_collimated, R_collimated) keyed by the channel's layers, faces,
    frequencies and setting; the most recent :data:`CHANNEL_CACHE_SIZE` kept."""

    def __init__(self, size: int):
        self.size, self.data, self.lock = size, OrderedDict(), threading.Lock()

    def get(self, key):
        with self.lock:
            value = self.data.pop(key, None)
            if value is not None:
                self.data[key] = value
            return value

    def put(self, key, value) -> None:
        with self.lock:
            self.data[key] = value
            while len(self.data) > self.size:
                self.data.popitem(last=False)

    def cache_clear(self) -> None:
        with self.lock:
            self.data.clear()


CHANNEL_CACHE_SIZE = 2048
_channel_cached = _ResultCache(CHANNEL_CACHE_SIZE)


def _channel_key(stack: Stack, c: int, k: tuple, n_mu: int, n_phi: int) -> tuple:
    return (tuple(_layer_key(layer, c) for layer in stack.layers), float(stack.outside_eta), float(stack.below_eta),
            tuple(np.asarray(k, dtype=float).tolist()), n_mu, n_phi, float(stack.roughness))


def _channels(stack: Stack, requests: list[tuple[int, tuple]], n_mu: int, n_phi: int, meanwhile=None) -> list:
    """(R̂_ms, T̂, T_collimated, R_collimated) for each request (channel, frequencies), memoised by the channel's
    values; the missing ones solved together (:func:`stack_spectra_batch`), split over up to :data:`MAX_WORKERS`
    threads by element count (the batched LAPACK calls release the GIL)."""
    keys = [_channel_key(stack, c, k, n_mu, n_phi) for c, k in requests]
    found = [_channel_cached.get(key) for key in keys]
    todo = [i for i, f in enumerate(found) if f is None]
    if todo:
        sizes = np.array([len(requests[i][1]) for i in todo])
        workers = _workers(len(todo))
        cuts = np.searchsorted(np.cumsum(sizes), np.arange(1, workers) * sizes.sum() / workers)
        groups = [g for g in np.split(np.array(todo), cuts) if g.size]

        def solve(group):
            chans = np.concatenate([np.full(len(requests[i][1]), requests[i][0]) for i in group])
            k = np.concatenate([np.asarray(requests[i][1], dtype=float) for i in group])
            ms, T, coll, _, r_coll = stack_spectra_batch(stack, chans, k, n_mu, n_phi)
            at = np.cumsum([0] + [len(requests[i][1]) for i in group])
            for j, i in enumerate(group):
                a, b = at[j], at[j + 1]
                value = (ms[a:b], T[a:b], float(coll[a]), float(r_coll[a]))
                _channel_cached.put(keys[i], value)
                found[i] = value

        in_parallel(solve, groups, meanwhile)
    elif meanwhile is not None:
        meanwhile()
    return found


def _channel(stack: Stack, c: int, k: tuple, n_mu: int, n_phi: int):
    """(R̂_ms, T̂, T_collimated, R_collimated) of channel c on frequencies ``k``, memoised by the layers' values."""
    return _channels(stack, [(c, k)], n_mu, n_phi)[0]


#: Where the spectra carry their structure, per channel: from DENSE_FROM / L (L the longest diffusion length or
#: thickness) to DENSE_TO · σt (the largest extinction of the layers), solved at every lattice frequency; outside,
#: where the spectra are flat (k L ≪ 1) or a smooth decay (k ≫ σt), at every SPARSE_EVERY-th. Measured against the
#: full lattice on fitzpatrick_i/iii/vi at 21 wavelengths: R(r) within 0.44 % (0.17 % in RGB) from 0.01 mm out,
#: with 40 % fewer frequencies; every 8th node outside was 1.1 % off, every 16th (one per decade) 12 %, and sparse
#: from 0.5/L (not 0.1/L) up 3.6 % in the far tail of blue wavelengths.
DENSE_FROM, DENSE_TO, SPARSE_EVERY = 0.1, 2.0, 4


def coarse_frequencies(stack: Stack, c: int, k_max: float, per_decade: int, sparse: bool = True) -> np.ndarray:
    """0 plus channel c's frequencies (1/mm) from 0.02/L (L the longest diffusion length or thickness) to ``k_max``,
    on the lattice 10^(j/per_decade): every node from :data:`DENSE_FROM`/L to :data:`DENSE_TO`·σt and every
    :data:`SPARSE_EVERY`-th outside (all of them when ``sparse`` is false)."""
    longest, sigma_t = 0.0, 0.0
    for layer in stack.layers:
        sa, ss, g = layer.scattering(c)
        s_tr = math.sqrt(3.0 * sa * (sa + ss * (1.0 - g)))
        L = 1.0 / s_tr if s_tr > 0 else 1e4 / max(sa + ss, 1e-300)
        longest = max(longest, L if layer.is_semi_infinite else max(min(L, 1e4), layer.thickness_mm))
        sigma_t = max(sigma_t, sa + ss)
    # nodes on the fixed lattice 10^(j/per_decade), from the one at or below 0.02/L to the one at or above k_max:
    # stacks that differ in one layer share the other layer's frequencies, so its operators are reused
    # (:func:`layer_slabs`; a lookup varies the melanin or the blood only)
    j_lo = math.floor(math.log10(0.02 / longest) * per_decade + 1e-9)
    j_hi = max(math.ceil(math.log10(k_max) * per_decade - 1e-9), j_lo + 3)
    j = np.arange(j_lo, j_hi + 1)
    if sparse:
        dense_lo = math.floor(math.log10(DENSE_FROM / longest) * per_decade)
        dense_hi = math.ceil(math.log10(DENSE_TO * max(sigma_t, 1e-300)) * per_decade)
        j = j[((j >= dense_lo) & (j <= dense_hi)) | (j % SPARSE_EVERY == 0) | (j == j_lo) | (j == j_hi)]
    return np.concatenate([[0.0], 10.0 ** (j / per_decade)])


#: Largest δ-M forward-peak fraction f = g^{order+1} a setting may leave in the beam: g = 0.9 at
#: order 7 (f = 0.43) is 7 % low in R against adding-doubling, at order 11 (f = 0.28) within 0.5 %.
MAX_PEAK = 0.3


def settings_for(tolerance: float, g_max: float = 0.0) -> tuple[int, int, int]:
    """(N_μ, N_φ, frequencies per decade) for a profile tolerance and the stack's largest |g|.

    The first row of :data:`SETTINGS` whose floor is ≤ ``tolerance`` and whose
    Legendre order keeps the forward peak below :data:`MAX_PEAK`; the finest row otherwise.
    """
    for floor, n_mu, n_phi, per_decade in SETTINGS:
        if tolerance >= floor and abs(g_max) ** (legendre_order(n_mu, n_phi) + 1) <= MAX_PEAK:
            return n_mu, n_phi, per_decade
    return SETTINGS[-1][1:]


def setting_warning(stack: Stack, tolerance: float) -> str | None:
    """What the profile should say when no angular setting keeps the δ-M forward peak below :data:`MAX_PEAK`
    (g ≳ 0.93: :func:`settings_for` then uses its finest row), or None."""
    g = max_anisotropy(stack)
    n_mu, n_phi, _ = settings_for(tolerance, g)
    f = g ** (legendre_order(n_mu, n_phi) + 1)
    if f <= MAX_PEAK:
        return None
    return (f"anisotropy g = {g:.3g}: even transport's finest directions ({n_mu} × {n_phi}) leave a δ-M forward peak "
            f"f = {f:.2f} above {MAX_PEAK:g}, so the totals can be off by several % whatever the tolerance (g = 0.9 "
            "at f = 0.43 measured 7 % low in R)")


#: Where R(r) of each angular setting (N_μ, N_φ) is within 5 % of the finest setting's, in mean free paths
#: 1/σt of the top layer (shortest over channels). Measured on fitzpatrick_i/iii/vi at 40 nm steps: 4 × 6 is
#: 8–10 % off at r ≈ 0.3–0.5 mean free paths (the multiply scattered near field, which its few directions
#: resolve poorly) and within 4.2 % from one mean free path out; 6 × 8 within 2.9 % at every radius.
NEAR_FIELD_RESOLVED = {(4, 6): 1.0, (6, 8): 0.0, (8, 10): 0.0}


def near_field_resolved_from(stack: Stack, tolerance: float) -> float:
    """Radius (mm) from which transport's R(r) at this tolerance's angular setting is within 5 % of the finest
    setting's (:data:`NEAR_FIELD_RESOLVED`); 0 where it is at every radius. Single scattering, the largest part
    of R(r) inside it, is exact at any setting."""
    n_mu, n_phi, _ = settings_for(tolerance, max_anisotropy(stack))
    top = stack.layers[0]
    ell = min((1.0 / (sa + ss) for sa, ss, _ in (top.scattering(c) for c in range(stack.n_channels)) if sa + ss > 0),
              default=0.0)
    return float(NEAR_FIELD_RESOLVED.get((n_mu, n_phi), 0.0) * ell)


def _single_scattering_total(stack: Stack, c: int, order: int) -> float:
    """The top layer's exact once-scattered total of channel c, attenuated with the δ-M σt* of that Legendre order."""
    return single_scattering_total(*_top_single_scattering(stack, c, order))


def converged_totals(stack: Stack, c: int, n_mu: int) -> tuple[float, float]:
    """(R_total, T_total) of channel c from the azimuth-averaged discrete-ordinates solve with ``n_mu`` directions
    per hemisphere at k = 0 (:data:`TOTALS_MU`): single scattering exact, both collimated parts included."""
    ms, tt, coll, r_coll = _channel(stack, c, (0.0,), n_mu, 0)
    return (float(ms[0]) + _single_scattering_total(stack, c, legendre_order(n_mu, 0)) + r_coll,
            float(tt[0]) + coll)


def _all_totals_scales(stack: Stack, tolerance: float) -> list[tuple[float, float] | None]:
    """Per channel (ρ_R, ρ_T): the factors that make this setting's multiply scattered spectra (their k = 0 values)
    integrate to :func:`converged_totals`; None where either lies outside :data:`SCALE_RANGE`. Both solves' k = 0
    come from the channel cache (:func:`transport_spectra` solves them first, in two batches; a channel missing
    there is solved on its own); the single scattering of every channel is integrated in one pass."""
    n_mu, n_phi, _ = settings_for(tolerance, max_anisotropy(stack))
    n_tot = TOTALS_MU[(n_mu, n_phi)]
    ss_setting = _single_scattering_totals(stack, legendre_order(n_mu, n_phi))
    ss_converged = _single_scattering_totals(stack, legendre_order(n_tot, 0))
    out = []
    for c in range(stack.n_channels):
        ms0, tt0, coll, r_coll = _k0(stack, c, n_mu, n_phi)
        ms, tt, coll_tot, r_coll_tot = _channel(stack, c, (0.0,), n_tot, 0)
        want_r = float(ms[0]) + ss_converged[c] + r_coll_tot - ss_setting[c] - r_coll  # converged R less the rest
        want_t = float(tt[0]) + coll_tot - coll
        scales = []
        for want, have in ((want_r, ms0), (want_t, tt0)):
            if abs(want - have) <= 1e-12:
                scales.append(1.0)
            elif have > 0 and SCALE_RANGE[0] <= want / have <= SCALE_RANGE[1]:
                scales.append(want / have)
            else:
                break
        out.append((scales[0], scales[1]) if len(scales) == 2 else None)
    return out


def totals_note(stack: Stack, tolerance: float) -> str | None:
    """What the profile should say where a channel keeps its own setting's totals (:func:`_all_totals_scales`)."""
    n_mu, n_phi, _ = settings_for(tolerance, max_anisotropy(stack))
    off = [c for c, scales in enumerate(_all_totals_scales(stack, tolerance)) if scales is None]
    if not off:
        return None
    return (f"transport: {len(off)} channel(s) keep the totals of their {n_mu} × {n_phi} directions (scaling the "
            "multiply scattered spectrum to the converged azimuth-averaged total would take a factor outside "
            f"{SCALE_RANGE[0]:g}–{SCALE_RANGE[1]:g}, as in an optically thin layer): those totals can be off by the "
            "setting's angular error (a few %)")


def _k0(stack: Stack, c: int, n_mu: int, n_phi: int) -> tuple[float, float, float, float]:
    """(R̂_ms(0), T̂(0), T_collimated, R_collimated) of channel c at that setting."""
    ms, tt, coll, r_coll = _channel(stack, c, (0.0,), n_mu, n_phi)
    return float(ms[0]), float(tt[0]), coll, r_coll


@one_blas_thread
def angular_error_estimate(stack: Stack, tolerance: float) -> float:
    """Relative error estimate (largest over channels) of the total reflectance: the difference between the
    azimuth-averaged solve that gives the totals (:data:`TOTALS_MU` directions) and one with twice the directions.
    Where a channel keeps its own setting's totals (:func:`totals_note`), the difference between that setting's and
    the converged total. Cheap: one frequency (k = 0) per channel."""
    n_mu, n_phi, _ = settings_for(tolerance, max_anisotropy(stack))
    n_tot = TOTALS_MU[(n_mu, n_phi)]
    worst = 0.0
    for c, scales in enumerate(_all_totals_scales(stack, tolerance)):
        ms0, tt0, coll, r_coll = _k0(stack, c, n_mu, n_phi)
        fine = converged_totals(stack, c, 2 * n_tot)[0]
        if scales is None:
            have = ms0 + _single_scattering_total(stack, c, legendre_order(n_mu, n_phi)) + r_coll
        else:
            have = converged_totals(stack, c, n_tot)[0]
        if fine > 0:
            worst = max(worst, abs(have / fine - 1.0))
    return float(worst)


@one_blas_thread
def rough_surface_totals(stack: Stack, roughness: float, tolerance: float = 1e-4) -> tuple[np.ndarray, np.ndarray]:
    """(R_total, T_total) per channel (per unit flux entering) of ``stack`` under a top face of GGX ``roughness``
    (Blender's Roughness) in place of its own: the converged totals the profiles scale to."""
    from dataclasses import replace

    rough = replace(stack, roughness=roughness)  # validates the roughness
    n_mu = TOTALS_MU[settings_for(tolerance, max_anisotropy(stack))[:2]]
    _channels(rough, [(c, (0.0,)) for c in range(stack.n_channels)], n_mu, 0)  # all channels in one batch
    R, T = zip(*(converged_totals(rough, c, n_mu) for c in range(stack.n_channels)))
    return np.array(R), np.array(T)


def max_anisotropy(stack: Stack) -> float:
    """Largest |g| over layers and channels (0 for layers given with σs′ only)."""
    return max((float(np.max(np.abs(layer.g))) for layer in stack.layers if layer.g is not None), default=0.0)


#: Most worker threads a batch of solves is split over (:func:`_channels`; numpy's batched LAPACK calls release the
#: GIL: two threads ran 40 batched 24 × 24 eigenproblems 1.7× faster on two idle cores, where one small batch per
#: channel had given 1.1×, its per-call overhead holding the GIL). Threads block, they never spin, so on busy cores
#: they take their share and no more (measured: README, Speed against error).
MAX_WORKERS = 4


_IN_THIS_THREAD = threading.local()


@contextmanager
def solves_in_this_thread():
    """Within it, this thread's solves run in the thread itself (:func:`in_parallel`, one batch in
    :func:`_channels`): for callers that already keep the cores busy with work of their own, such as a bake's lookup
    samples on as many threads as cores (:func:`.lookup.build_lookups`)."""
    before = getattr(_IN_THIS_THREAD, "on", False)
    _IN_THIS_THREAD.on = True
    try:
        yield
    finally:
        _IN_THIS_THREAD.on = before


def _workers(items: int) -> int:
    """Threads for ``items`` pieces of work: one per core up to :data:`MAX_WORKERS`, one within
    :func:`solves_in_this_thread`."""
    return 1 if getattr(_IN_THIS_THREAD, "on", False) else min(MAX_WORKERS, os.cpu_count() or 1, items)


def in_parallel(fn, items, meanwhile=None) -> list:
    """[fn(x) for x in items], on up to :data:`MAX_WORKERS` threads (one per core: the calling thread and the
    others from a pool), in order; ``meanwhile()``, if given, runs in the calling thread while the others work."""
    items = list(items)
    workers = _workers(len(items))
    if workers <= 1:
        out = [fn(x) for x in items]
        if meanwhile is not None:
            meanwhile()
        return out
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(workers - 1, thread_name_prefix="multilayer-skin") as pool:
        rest = [pool.submit(fn, x) for x in items[1:]]
        if meanwhile is not None:
            meanwhile()
        first = fn(items[0])
        return [first] + [f.result() for f in rest]


@one_blas_thread
def transport_spectra(stack: Stack, k: np.ndarray, tolerance: float = 1e-4
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(R̂_ms, T̂) on ``k`` (C, K), T_collimated and R_collimated (C,); k[0] must be 0.

    The transport is solved on each channel's :func:`coarse_frequencies` and interpolated
    (:func:`spectrum_interpolant` in ln k; ∝ k² below the first frequency, where the spectra
    are flat), then scaled to the totals of :func:`converged_totals` (the angular setting decides the shape; its
    0.5–0.8 % error in the totals on skin was most of its 2–3.5 % error in R(r) far from the entry point).
    R̂_ms leaves out the top layer's single scattering (added exactly in r by the caller). Per-channel results
    are cached, so a second call for the same stack (a finer radial grid) costs nothing.
    """
    if len({layer.eta for layer in stack.layers}) > 1:
        raise InputError("the transport model needs one refractive index for all layers (use --model pbd)",
                         where="--model transport")
    n_mu, n_phi, per_decade = settings_for(tolerance, max_anisotropy(stack))
    k = np.asarray(k, dtype=float)
    C = stack.n_channels
    sparse = (n_mu, n_phi) != SETTINGS[-1][1:3]  # the finest row is the converged reference: every frequency
    kcs = [np.array([0.0]) if k.size == 1 else coarse_frequencies(stack, c, float(k[-1]), per_decade, sparse)
           for c in range(C)]
    R, T, coll, r_coll = np.zeros((C, k.size)), np.zeros((C, k.size)), np.zeros(C), np.zeros(C)

    # every channel's k = 0 (on its own: the totals' checks, :func:`totals_note`, then find it) and its frequencies
    # in one batch, and the totals' azimuth-averaged k = 0 in another
    requests = [(c, (0.0,)) for c in range(C)] + [(c, tuple(kcs[c][1:])) for c in range(C) if kcs[c].size > 1]
    _channels(stack, requests, n_mu, n_phi, meanwhile=lambda: _warm_single_scattering(stack, n_mu, n_phi))
    _channels(stack, [(c, (0.0,)) for c in range(C)], TOTALS_MU[(n_mu, n_phi)], 0)

    all_scales = _all_totals_scales(stack, tolerance)

    def solve(c: int):
        ms, tt, coll_c, r_coll_c = _channel(stack, c, (0.0,), n_mu, n_phi)
        if kcs[c].size > 1:
            rest = _channel(stack, c, tuple(kcs[c][1:]), n_mu, n_phi)
            ms, tt = np.concatenate([ms, rest[0]]), np.concatenate([tt, rest[1]])
        scales = all_scales[c]
        if scales is not None:  # the totals of the converged azimuth-averaged solve; this setting gives the shape
            ms, tt = ms * scales[0], tt * scales[1]
        return ms, tt, coll_c, r_coll_c

    results = [solve(c) for c in range(C)]
    shared: dict = {}  # channels on the same frequencies: one spline through all their spectra (values (n, m))
    for c, (ms, tt, coll[c], r_coll[c]) in enumerate(results):
        if kcs[c].size == 1:
            R[c], T[c] = ms[0], tt[0]
            continue
        for out, f in ((R, ms), (T, tt)):
            if f.any():  # a half-space transmits nothing: T stays 0, no spline
                shared.setdefault(kcs[c].tobytes(), (kcs[c], []))[1].append((out, c, f))
    for kc, members in shared.values():
        spline = spectrum_interpolant(np.log(kc[1:]), np.stack([f[1:] for _, _, f in members], axis=1))
        low, inside = k < kc[1], (k >= kc[1]) & (k <= kc[-1])
        values = spline(np.log(k[inside]))
        for j, (out, c, f) in enumerate(members):
            out[c, inside] = values[:, j]
            out[c, low] = f[0] + (f[1] - f[0]) * (k[low] / kc[1]) ** 2
            out[c, k > kc[-1]] = f[-1]  # held at the last frequency's value
    return R, T, coll, r_coll


def _warm_single_scattering(stack: Stack, n_mu: int, n_phi: int) -> None:
    """Make the top layer's single-scattering tables and totals that the profile asks for next (at this setting's
    δ-M order and the totals'; remembered per layer): the calling thread's work while the worker threads solve
    (:func:`transport_spectra`), where it had waited for them."""
    order = legendre_order(n_mu, n_phi)
    single_scattering_fast_layers([_top_single_scattering(stack, c, order) for c in range(stack.n_channels)],
                                  np.array([1.0]))
    _single_scattering_totals(stack, order)
    _single_scattering_totals(stack, legendre_order(TOTALS_MU[(n_mu, n_phi)], 0))


#: Degree of the spline through the solved frequencies (in ln k).
SPLINE_DEGREE = 7


def spectrum_interpolant(ln_k: np.ndarray, values: np.ndarray):
    """Interpolating B-spline of degree :data:`SPLINE_DEGREE` (lower, odd, where there are fewer nodes) in ln k.

    The spectra are analytic in ln k with their nearest singularities about π/2 off the real axis (k = ±i/L, the
    diffusion poles), far compared with the lattice spacing, so a high degree converges fast: at 8 nodes per decade
    degree 7 was within 0.24 % in R(r) where a cubic was 0.3 % off near the entry point and 28 % in the far tail
    (:data:`SETTINGS`)."""
    from scipy.interpolate import BSpline

    knots, to_coefficients, degree = _spline_basis(tuple(np.asarray(ln_k, dtype=float).tolist()))
    return BSpline.construct_fast(knots, to_coefficients @ values, degree)


@lru_cache(maxsize=128)
def _spline_basis(ln_k: tuple[float, ...]) -> tuple[np.ndarray, np.ndarray, int]:
    """(knots, the map from values at the nodes to B-spline coefficients, degree) of :func:`spectrum_interpolant`
    on these nodes: the interpolating spline is linear in the values, so scipy's is made once per node set, through
    the identity (the nodes lie on a fixed lattice, so profiles of different skins share them)."""
    from scipy.interpolate import make_interp_spline

    degree = min(SPLINE_DEGREE, len(ln_k) - 1)
    degree -= 1 - degree % 2  # odd: the not-a-knot-like knots of an interpolating spline sit on the nodes
    basis = make_interp_spline(np.array(ln_k), np.eye(len(ln_k)), k=max(degree, 1))
    return basis.t, basis.c, max(degree, 1)


def _setting_order(stack: Stack, tolerance: float) -> int:
    """Legendre order of the angular setting this tolerance picks for the stack."""
    return legendre_order(*settings_for(tolerance, max_anisotropy(stack))[:2])


def _top_single_scattering(stack: Stack, c: int, order: int) -> tuple[float, ...]:
    """Arguments of :func:`.beam_diffusion.single_scattering` for the TMS term of channel c at that δ-M order."""
    top = stack.layers[0]
    sa, sigma_s, g = top.scattering(c)
    f = peak_fraction(g, order)
    return sa, sigma_s, g, stack.boundary_etas(0)[0], float(top.thickness_mm), sa + (1.0 - f) * sigma_s, \
        stack.roughness


def single_scattering_profile(stack: Stack, r_mm: np.ndarray, tolerance: float = 1e-4) -> np.ndarray:
    """Once-scattered R(r) of the top layer (C, Nr), 1/mm², as the TMS correction needs it.

    The real Henyey–Greenstein phase function and σs, attenuated with the δ-M
    σt* = σa + (1 − f)σs: in the scaled problem light scattered into the
    forward peak is still "unscattered", so the once-scattered light that
    replaces the solver's own is the scaled problem's (Nakajima & Tanaka 1988).
    """
    order = _setting_order(stack, tolerance)
    return single_scattering_fast_layers([_top_single_scattering(stack, c, order) for c in range(stack.n_channels)],
                                         r_mm)


def single_scattering_totals(stack: Stack, tolerance: float = 1e-4) -> np.ndarray:
    """∫ of :func:`single_scattering_profile` per channel (C,)."""
    return _single_scattering_totals(stack, _setting_order(stack, tolerance))


def _single_scattering_totals(stack: Stack, order: int) -> np.ndarray:
    """:func:`_single_scattering_total` of every channel (C,), integrated in one pass (and remembered per channel)."""
    return _layers_single_scattering_totals([_top_single_scattering(stack, c, order) for c in range(stack.n_channels)])
