"""Matrix exponential of a stack of small matrices: the [13/13] Padé approximant with scaling and squaring.

Higham (2005), "The scaling and squaring method for the matrix exponential revisited", SIAM J. Matrix Anal. Appl.
26(4), algorithm 2.3, degree 13 only: each matrix A is scaled by 2^−s so that ‖A‖₁ 2^−s ≤ θ₁₃ = 5.37, the
approximant r₁₃ = (V − U)⁻¹(V + U) is formed with six products and one solve, and squared back s times. The
scaling is per matrix (each squares only as often as its own norm needs); the batch shares every product.

Why not ``scipy.linalg.expm``, which takes stacks too: it holds the GIL, so the transport's worker threads
serialise on it (measured on 2 cores, 640 matrices 24 × 24: 25 ms in one thread, 41 ms split over two), where
numpy's batched products and solves release it (this: ~9 ms in one thread). The tests hold the two equal.
"""

from __future__ import annotations

import numpy as np

#: Coefficients b₀ … b₁₃ of the [13/13] Padé approximant to e^x (Higham 2005, table 2.3's source).
PADE13 = (64764752532480000.0, 32382376266240000.0, 7771770303897600.0, 1187353796428800.0,
          129060195264000.0, 10559470521600.0, 670442572800.0, 33522128640.0, 1323241920.0, 40840800.0,
          960960.0, 16380.0, 182.0, 1.0)
#: Largest ‖A‖₁ at which r₁₃(A) is e^A to double precision (backward error ≤ 2⁻⁵³; Higham 2005, table 2.3).
THETA13 = 5.371920351148152


def expm(A: np.ndarray) -> np.ndarray:
    """e^A for finite A (..., n, n), real or complex."""
    A = np.asarray(A)
    shape = A.shape
    A = A.reshape(-1, shape[-2], shape[-1])
    norm = np.abs(A).sum(axis=-2).max(axis=-1)  # ‖A‖₁ per matrix
    s = np.ceil(np.log2(np.maximum(norm, THETA13) / THETA13)).astype(int)
    order = np.argsort(-s, kind="stable")  # most squarings first: each step squares a leading slice (a view)
    s = s[order]
    A = A[order] * np.ldexp(1.0, -s)[:, None, None]
    b = PADE13
    eye = np.eye(shape[-1], dtype=A.dtype)[None]
    A2 = A @ A
    A4 = A2 @ A2
    A6 = A4 @ A2

    def even(c13: float, c11: float, c9: float, c7: float, c5: float, c3: float, c1: float) -> np.ndarray:
        """A6 (c13 A6 + c11 A4 + c9 A2) + c7 A6 + c5 A4 + c3 A2 + c1 I (the Padé's two polynomials)."""
        return A6 @ (c13 * A6 + c11 * A4 + c9 * A2) + c7 * A6 + c5 * A4 + c3 * A2 + c1 * eye

    U = A @ even(b[13], b[11], b[9], b[7], b[5], b[3], b[1])
    V = even(b[12], b[10], b[8], b[6], b[4], b[2], b[0])
    X = np.linalg.solve(V - U, V + U)
    for j in range(int(s[0]) if s.size else 0):
        n = int(np.count_nonzero(s > j))
        X[:n] = X[:n] @ X[:n]
    out = np.empty_like(X)
    out[order] = X
    return out.reshape(shape)
