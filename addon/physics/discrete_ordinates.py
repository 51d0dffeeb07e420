"""Reflection and transmission of one homogeneous slab from the eigenmodes of the discrete-ordinates equations.

In a homogeneous layer, with L⁺ the downward and L⁻ the upward radiance on the N directions of one hemisphere
(quadrature weights in the operators), the transport equation per spatial frequency is

    dL⁺/dz = −α L⁺ + β L⁻ + m⁺ e^{−σt z},      dL⁻/dz = α L⁻ − β L⁺ − m⁻ e^{−σt z},

α = M⁻¹(σt + i k sx − σs P_same W), β = M⁻¹ σs P_opp W, m± the once-scattered normal beam. Mirror symmetry in z
(L⁺ ↔ L⁻) halves the eigenproblem (Stamnes & Swanson 1981, the DISORT reduction): X = L⁺ + L⁻ obeys
X″ = (α + β)(α − β) X, so its N eigenvalues λ² give the decaying modes X = x e^{−λz}, Y = L⁺ − L⁻ = λ(α + β)⁻¹ x.
Each mode has a mirror image decaying from the bottom face, and the slab's operators follow from two N × N
solves (:func:`slab_operators`); a half-space is the limit where the mirror images vanish. This is exact for the
discretised directions at any optical thickness, conservative media included, with no thin starting layer and no
doubling to depth (which lost ~Δ² of the light per unit optical depth and needed ~25 steps for a dermis).
Where the half-space's reflection R∞ and beam response u∞ of the medium are already known (a table), a finite
slab follows from them and one matrix exponential, with no eigenproblem (:func:`slab_from_halfspace`).

Units: 1/mm for the operators, mm for the thickness.
"""

from __future__ import annotations

import math

import numpy as np

from .expm import expm

#: Relative distance below which the beam's decay rate σt counts as one of the modes' (the particular solution is
#: then resonant): the beam's rate is moved by ten times this, an O(10⁻⁶) change in what the beam scatters.
RESONANCE = 1e-7


def _solve_right(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """B A⁻¹ for stacks of square matrices."""
    return np.swapaxes(np.linalg.solve(np.swapaxes(A, -1, -2), np.swapaxes(B, -1, -2)), -1, -2)


def _mode_arithmetic(lam2: np.ndarray, lam: np.ndarray, x: np.ndarray):
    """(X, rot): the modes ``x`` (K, N, modes) in the basis the operators are formed in, and rot(M, z), the matrix
    M diag(z) of a per-mode factor z (K, modes) in that basis.

    The generator is real, so its modes are real or come in complex-conjugate pairs (LAPACK returns a pair's two
    columns side by side, the one with positive imaginary part first, the second its exact conjugate). Every
    operator below is a product like Q P⁻¹ in which a change of the modes' basis cancels, so each pair's columns
    (c, c̄) are replaced by (Re c, Im c), and a factor (z, z̄) on them becomes the 2 × 2 rotation-scaling
    [[Re z, Im z], [−Im z, Re z]]: M diag(z) = M Re z − M_swapped Im z, with each pair's two columns swapped in
    M_swapped. The inverses and products then run in real arithmetic (~4× cheaper). Complex arithmetic where a
    real λ² has a non-real root (λ² < 0: a mode that does not decay), which has no such partner."""
    if np.any((lam2.imag == 0.0) & (lam.imag != 0.0)):
        return x, lambda M, z: M * z[:, None, :]
    first = lam2.imag > 0.0
    second = np.zeros_like(first)
    second[:, 1:] = first[:, :-1]
    partner = np.broadcast_to(np.arange(lam2.shape[-1]), lam2.shape) + first - second

    def rot(M: np.ndarray, z: np.ndarray) -> np.ndarray:
        swapped = np.take_along_axis(M, partner[:, None, :], axis=2)
        return M * z.real[:, None, :] - swapped * z.imag[:, None, :]

    return np.where(second[:, None, :], -x.imag, x.real), rot


def _mv(A: np.ndarray, v: np.ndarray) -> np.ndarray:
    """A v for stacks of matrices (K, N, N) and vectors (K, N)."""
    return (A @ v[..., None])[..., 0]


def _beam_particular(plus: np.ndarray, minus: np.ndarray, m_down, m_up, s: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray]:
    """(Z⁺, Z⁻) (K, N): the particular solution Z± e^{−s z} of the equations above for the beam's source, decaying
    at the rate ``s`` (K, 1) (1/mm; off resonance: s² not an eigenvalue of (α + β)(α − β))."""
    N = plus.shape[-1]
    m_sum = np.broadcast_to(m_down + m_up, (plus.shape[0], N))
    m_diff = np.broadcast_to(m_down - m_up, (plus.shape[0], N))
    rhs = _mv(plus, m_sum) + s * m_diff
    z_x = np.linalg.solve(plus @ minus - (s * s)[..., None] * np.eye(N)[None], rhs[..., None])[..., 0]
    z_y = (_mv(minus, z_x) - m_sum) / s
    return 0.5 * (z_x + z_y), 0.5 * (z_x - z_y)


def slab_operators(alpha: np.ndarray, beta: np.ndarray, m_down: np.ndarray, m_up: np.ndarray, sigma_t,
                   thickness_mm: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(R, T, u, d) of a slab lit from the top (the same from the bottom by symmetry); ``inf`` for a half-space.

    ``alpha`` (K, N, N), ``beta`` (N, N) or (K, N, N): the generator above in a basis where it is real.
    ``m_down``, ``m_up`` (N,) or (K, N): σs p(beam → direction)/μ for a unit-flux normal beam; ``sigma_t`` a
    float or (K,): the beam's extinction (1/mm). Each of the K problems may be another medium (a batch of
    channels and frequencies). R, T (K, N, N) map incident to leaving radiance (T with the unscattered
    diagonal); u, d (K, N): radiance leaving the top and the bottom for the beam, which is attenuated as
    e^{−σt z} (1/mm).
    """
    plus, minus = alpha + beta, alpha - beta
    lam2, x = np.linalg.eig(plus @ minus)
    lam = np.sqrt(lam2.astype(complex))  # principal root: Re λ ≥ 0, the modes decaying into the slab
    x, rot = _mode_arithmetic(lam2, lam, x)
    y = rot(np.linalg.inv(plus) @ x, lam)
    P, Q = 0.5 * (x + y), 0.5 * (x - y)  # downward and upward radiance of each mode at its own face
    # the beam: particular solution Z e^{−σt z} (off resonance), then the modes that cancel it at the faces
    # (per frequency, so that each frequency's result does not depend on which others are solved with it)
    st = np.broadcast_to(np.asarray(sigma_t, dtype=float), lam2.shape[:1])
    gap = np.min(np.abs(lam2 - (st * st)[:, None]), axis=-1)
    s = np.where(gap < RESONANCE * st * st, st * (1.0 + 10 * RESONANCE), st)[:, None]
    z_down, z_up = _beam_particular(plus, minus, m_down, m_up, s)
    if math.isinf(thickness_mm):  # only the modes decaying from the top: L⁻ = R L⁺ at the face
        R = _solve_right(P, Q)
        u = z_up - _mv(R, z_down)
        return R.real, np.zeros_like(R.real), u.real, np.zeros_like(u.real)
    # Amplitudes c⁺ (modes decaying from the top) and c⁻ (their mirror images, decaying from the bottom) for
    # downward x_top at the top and upward x_bot at the bottom: [P, QD; QD, P] [c⁺; c⁻] = [x_top; x_bot]. With
    # A± = (P ± QD)⁻¹ and B = A⁺ Q D A⁻ (= ½(A⁻ − A⁺), formed without that difference, which loses everything once
    # the slab is optically thick): c⁺ = (A⁺ + B) x_top − B x_bot, c⁻ = −B x_top + (A⁺ + B) x_bot.
    decay = np.exp(-lam * thickness_mm)
    PD, QD = rot(P, decay), rot(Q, decay)
    a_plus = np.linalg.inv(P + QD)
    B = a_plus @ QD @ np.linalg.inv(P - QD)
    keep = a_plus + B
    R = Q @ keep - PD @ B
    T = PD @ keep - Q @ B
    beam = np.exp(-s * thickness_mm)  # (K, 1)
    x_top, x_bot = -z_down, -z_up * beam
    c_top = _mv(keep, x_top) - _mv(B, x_bot)
    c_bot = _mv(keep, x_bot) - _mv(B, x_top)
    u = z_up + _mv(Q, c_top) + _mv(PD, c_bot)
    d = z_down * beam + _mv(PD, c_top) + _mv(Q, c_bot)
    return R.real, T.real, u.real, d.real


def slab_from_halfspace(alpha: np.ndarray, beta: np.ndarray, m_down: np.ndarray, sigma_t, R_inf: np.ndarray,
                        u_inf: np.ndarray, thickness_mm: float
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(R, T, u, d): :func:`slab_operators` of a finite slab from its medium's half-space reflection R∞ (K, N, N)
    and beam response u∞ (K, N), without an eigen-decomposition.

    In a half-space L⁻ = R∞ L⁺ + e^{−σt z} u∞ at every depth (what lies below z is again a half-space, lit by
    L⁺(z) and the beam), so the downward radiance obeys dL⁺/dz = −A L⁺ + w e^{−σt z}, A = α − β R∞,
    w = β u∞ + m⁺, and is carried to depth d by G = e^{−Ad}, the beam's part by ∫₀^d e^{−A(d−z)} w e^{−σt z} dz:
    both from one exponential of the bordered matrix [[−A, w], [0, −σt]] d (Van Loan 1978), which stays exact
    where σt is a mode's decay rate (a particular solution Z e^{−σt z} is singular there, and near it magnifies
    the table's error in R∞: 2 % in a very dark epidermis). By the mirror symmetry an upward solution decays
    from the bottom face with the same G; with H = 1 − R∞G R∞G,

        R = (R∞ − G R∞ G) H⁻¹,    T = (G − R∞ R∞ G) H⁻¹,

    and the slab is the half-space less the response of [0, d] to the upward light L⁻(d) the removed part sends
    back: u = u∞ − T L⁻(d), d = L⁺(d) − R L⁻(d). Exact for the discretised directions (a second way to the same
    operators: the tests hold the two within 10⁻⁸ of each operator's largest entry, 10⁻⁶ for τ = 10⁻⁴); one
    matrix exponential (:mod:`.expm`) and one inverse per element instead of the eigenproblem (fitzpatrick_iii's
    epidermis, 630 elements of 24 directions: 112 → 72 ms on one core, 61 → 40 ms on two, the table's lookup
    included)."""
    G, down = halfspace_propagator(alpha, beta, m_down, sigma_t, R_inf, u_inf, thickness_mm)
    return slab_from_propagator(R_inf, u_inf, G, down, sigma_t, thickness_mm)


def halfspace_propagator(alpha: np.ndarray, beta: np.ndarray, m_down: np.ndarray, sigma_t, R_inf: np.ndarray,
                         u_inf: np.ndarray, thickness_mm: float) -> tuple[np.ndarray, np.ndarray]:
    """(G, L⁺(d)): the half-space's downward propagator G = e^{−(α − βR∞)d} (K, N, N) through the depth d (mm) and
    the beam's diffuse downward radiance at d (K, N), from one exponential of the bordered matrix
    (:func:`slab_from_halfspace`)."""
    K, N = alpha.shape[0], alpha.shape[-1]
    st = np.broadcast_to(np.asarray(sigma_t, dtype=float), (K,))
    M = np.empty((K, N + 1, N + 1))
    top = M[:, :N, :N]  # −d (α − βR∞), formed in place
    np.matmul(beta, R_inf, out=top)
    top -= alpha
    top *= thickness_mm
    M[:, :N, N] = thickness_mm * (_mv(np.broadcast_to(beta, (K, N, N)), u_inf) + m_down)
    M[:, N, :N] = 0.0
    M[:, N, N] = -thickness_mm * st
    E = expm(M)
    return E[:, :N, :N], E[:, :N, N]


def slab_from_propagator(R_inf: np.ndarray, u_inf: np.ndarray, G: np.ndarray, down: np.ndarray, sigma_t,
                         thickness_mm: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(R, T, u, d) of the slab from its medium's half-space (R∞, u∞) and :func:`halfspace_propagator`'s (G, L⁺(d))
    (:func:`slab_from_halfspace`)."""
    K, N = G.shape[0], G.shape[-1]
    st = np.broadcast_to(np.asarray(sigma_t, dtype=float), (K,))
    RG = R_inf @ G
    H_inv = np.linalg.inv(np.eye(N)[None] - RG @ RG)
    R = (R_inf - G @ RG) @ H_inv
    T = (G - R_inf @ RG) @ H_inv
    up = _mv(R_inf, down) + np.exp(-st * thickness_mm)[:, None] * u_inf  # L⁻(d) of the half-space
    return R, T, u_inf - _mv(T, up), down - _mv(R, up)


def upward_under_face(R_inf: np.ndarray, u_inf: np.ndarray, G: np.ndarray, down: np.ndarray, e: np.ndarray,
                      R_b: np.ndarray, u_b: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Upward radiance (K, N) just inside the top face, for a unit beam entering it, of a slab given by its medium's
    half-space (R∞, u∞) and propagator (G, L⁺(d) = ``down``, beam transmission e (K,):
    :func:`halfspace_propagator`) lying on a body lit from the top only (reflection R_b, beam response u_b), under
    a face whose reflection is diagonal, f (N,) per direction — the skin's epidermis on its dermis, without the
    slab's own R and T.

    In the slab the light is the beam's half-space solution (L⁺ = 0 and L⁻ = u∞ at the top; L⁺ = L⁺(d),
    L⁻ = R∞L⁺(d) + e u∞ at the bottom) plus a downward family decaying from the top (L⁺ = a, L⁻ = R∞a there; G a
    and R∞G a at the bottom) and its mirror image decaying from the bottom (L⁻ = b, L⁺ = R∞b there; G b and R∞G b
    at the top). The face, L⁺(0) = f L⁻(0), and the body, L⁻(d) = R_b L⁺(d) + e u_b, give one 2N × 2N system

        (I − f R∞) a + (R∞ − f) G b = f u∞,
        (R∞ − R_b) G a + (I − R_b R∞) b = R_b L⁺(d) + e u_b − R∞L⁺(d) − e u∞,

    and the light leaving upward under the face is L⁻(0) = u∞ + R∞a + G b. Three products and one solve per
    element, where forming the slab's R and T (:func:`slab_from_propagator`), adding it onto the body and closing
    the face took nine products, two inverses and a solve (641 elements of 24 directions: 31.6 → 20.2 ms on one
    thread); equal to that route within round-off (tests)."""
    K, N = G.shape[0], G.shape[-1]
    diagonal = np.arange(N)
    RG = R_inf @ G
    A = np.empty((K, 2 * N, 2 * N))  # each block formed in place (the products written into it)
    top_left, top_right, bottom_left, bottom_right = A[:, :N, :N], A[:, :N, N:], A[:, N:, :N], A[:, N:, N:]
    np.multiply(-f[None, :, None], R_inf, out=top_left)
    top_left[:, diagonal, diagonal] += 1.0
    np.multiply(-f[None, :, None], G, out=top_right)
    top_right += RG
    np.matmul(R_b, G, out=bottom_left)
    np.subtract(RG, bottom_left, out=bottom_left)
    np.matmul(R_b, R_inf, out=bottom_right)
    np.negative(bottom_right, out=bottom_right)
    bottom_right[:, diagonal, diagonal] += 1.0
    e = np.asarray(e, dtype=float)[:, None]
    rhs = np.concatenate([f[None, :] * u_inf, _mv(R_b, down) + e * u_b - _mv(R_inf, down) - e * u_inf], axis=1)
    x = np.linalg.solve(A, rhs[..., None])[..., 0]
    return u_inf + _mv(R_inf, x[:, :N]) + _mv(G, x[:, N:])
