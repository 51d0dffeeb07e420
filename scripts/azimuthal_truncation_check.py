"""How far transport's spectra change when the directions are projected onto low azimuthal harmonics (README,
*Speed against error*: a speed lever measured, not built).

With the transverse frequency k along x, the m-th azimuthal harmonic cos(mφ) of the radiance is excited as
(k/σt)^m and the flux leaving the face is the m = 0 part, so at k ≪ σt the operators projected onto m ≤ m_max
(n_μ (m_max + 1) unknowns instead of n_μ n_φ) should give the same R̂(k). This script projects every operator of
the whole stack (layers, rough top face) onto those harmonics and prints the relative difference from the full
basis at a few k/σt (σt: the largest raw extinction of the layers).

    .venv/bin/python scripts/azimuthal_truncation_check.py [preset]
"""

from __future__ import annotations

import math
import sys

import numpy as np

from multilayer_skin.addon.physics import transport as tp
from multilayer_skin.addon.physics.discrete_ordinates import slab_operators
from multilayer_skin.addon.skin.presets import DEFAULT_ROUGHNESS, load_library
from multilayer_skin.addon.skin.spectral_profile import skin_stack

N_MU, N_PHI = 4, 6


def harmonics(m_max: int) -> np.ndarray:
    """Columns (in transport's real basis) of cos(mφ), m ≤ m_max, at each polar node; orthonormal."""
    phi = (np.arange(N_PHI) + 0.5) * np.pi / N_PHI
    cols = []
    for i in range(N_MU):
        for m in range(m_max + 1):
            v = np.zeros(N_MU * N_PHI, complex)
            f = np.cos(m * phi)
            v[i * N_PHI:(i + 1) * N_PHI] = (f if m % 2 == 0 else 1j * f) / np.linalg.norm(f)  # odd m: antisymmetric
            cols.append(v)
    W = tp.real_basis(N_MU, N_PHI).conj().T @ np.array(cols).T
    assert np.allclose(W.imag, 0.0, atol=1e-12)
    return W.real


def spectrum(stack, c: int, k: np.ndarray, W: np.ndarray | None = None) -> np.ndarray:
    """R̂(k) of channel c (without the top layer's δ-M single scattering), in the full basis or projected on W."""
    eta = stack.boundary_etas(0)[0]
    mu_c = tp._splits((round(tp.critical_cosine(eta), 12),))
    order = tp.legendre_order(N_MU, N_PHI)
    P = (lambda A: A) if W is None else (lambda A: W.T @ A @ W)  # noqa: E731
    p = (lambda v: v) if W is None else (lambda v: v @ W)  # noqa: E731
    parts = []
    for layer in stack.layers:
        sa, ss, g = layer.scattering(c)
        ss_m = ss * (1.0 - tp.delta_m(g, order)[0])
        st_m = sa + ss_m
        S, B, b_down, b_up = tp._scattering_of(N_MU, N_PHI, mu_c, g)
        inv_mu, transverse = tp._streaming(N_MU, N_PHI, mu_c)
        alpha = (st_m * P(inv_mu) - ss_m * P(S))[None] + k[:, None, None] * P(transverse)[None]
        n = alpha.shape[-1]
        R, T, u, d = slab_operators(alpha, np.broadcast_to(ss_m * P(B), alpha.shape).copy(),
                                    np.broadcast_to(ss_m * p(b_down), (k.size, n)).copy(),
                                    np.broadcast_to(ss_m * p(b_up), (k.size, n)).copy(), np.full(k.size, st_m),
                                    float(layer.thickness_mm))
        e = np.full(k.size, math.exp(-st_m * layer.thickness_mm) if math.isfinite(layer.thickness_mm) else 0.0)
        parts.append(tp.Interior.of(tp.Slab(R, T, u, d, e)))
    F_t, out_t, _, _ = tp._face(N_MU, N_PHI, mu_c, eta, stack.roughness)
    F_t, out_t = P(F_t), p(out_t)
    R_in, u_in = parts[-1].Rt, parts[-1].ut
    for part in reversed(parts[:-1]):
        R_in, u_in = tp._cover(part, R_in, u_in)
    U = np.linalg.solve(np.eye(R_in.shape[-1])[None] - R_in @ F_t[None], u_in[..., None])[..., 0]
    return U @ out_t


def main() -> None:
    preset = sys.argv[1] if len(sys.argv) > 1 else "fitzpatrick_iii"
    stack = skin_stack(load_library().get(preset).skin, (450.0, 550.0, 650.0), 1.0, DEFAULT_ROUGHNESS)
    for c, nm in enumerate((450, 550, 650)):
        sigma_t = max(sum(layer.scattering(c)[:2]) for layer in stack.layers)
        k = sigma_t * np.array([0.01, 0.02, 0.04, 0.08, 0.16, 0.3, 1.0])
        full = spectrum(stack, c, k)
        for m_max in (1, 2, 3):
            err = np.abs(spectrum(stack, c, k, harmonics(m_max)) / full - 1.0)
            print(f"{preset} {nm} nm, m ≤ {m_max} ({N_MU * (m_max + 1)} unknowns): "
                  + "  ".join(f"k/σt {x:g}: {e:.1e}" for x, e in zip(k / sigma_t, err)))


if __name__ == "__main__":
    main()
