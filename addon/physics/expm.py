"""Matrix exponential of a stack of small matrices: a degree-18 Taylor polynomial with scaling and squaring.

Bader, Blanes & Casas (2019), "Computing the matrix exponential with an optimized Taylor polynomial
approximation", Mathematics 7(12), 1174: the Taylor polynomial T₁₈ of e^x is evaluated with five matrix
products (A², A³, A⁶ and two products of polynomials in them), and each matrix A is scaled by 2^−s so that
‖A‖₁ 2^−s ≤ θ₁₈ = 1.09, where T₁₈ is e^x to double precision (backward error ≤ 2⁻⁵³), then squared back s times.
The scaling is per matrix (each squares only as often as its own norm needs); the batch shares every product, and
the polynomials' linear combinations of (A, A², A³, A⁶) are one small matrix product over the whole stack.

Why not Padé 13 (Higham 2005, what ``scipy.linalg.expm`` uses, and this module before): its six products and one
solve with n right-hand sides cost about twelve products on these 25 × 25 stacks (LAPACK's LU of a small matrix
runs at a fifth of a product's rate), T₁₈'s five products and about two more squarings about seven: on
fitzpatrick_iii's 641 epidermis matrices 0.70–0.79× the Padé's time (one thread). And scipy's ``expm`` holds the
GIL, so the transport's worker threads serialised on it, where numpy's batched products release it. The tests hold
this to scipy's, to closed forms, and its Taylor step to the coefficients 1/k!.
"""

from __future__ import annotations

import numpy as np

#: Largest ‖A‖₁ at which T₁₈(A) is e^A to double precision (Bader, Blanes & Casas 2019).
THETA18 = 1.090863719290036

#: T₁₈(A) = B₁ + (B₂ + C) C with C = A₃ B₄ + B₃ (Bader, Blanes & Casas 2019, their evaluation of degree 18 with
#: the coefficients that minimise their 1-norm): A₃ = a₁A + a₂A² + a₃A³ and B_j = b_j0 I + b_j1 A + b_j2 A² +
#: b_j3 A³ + b_j6 A⁶. Rows: A₃, B₁ … B₄; columns: the coefficients of (I, A, A², A³, A⁶).
TAYLOR18 = np.array([
    [0.0, -0.10036558103014462001, -0.0080292464824115696012, -0.00089213849804572995569, 0.0],
    [0.0, 0.39784974949964507615, 1.3678377846041171992, 0.49828962252538267756, -0.00063789819459472330924],
    [-10.967639605296206259, 1.6801581387890619718, 0.057177984647886551270, -0.0069821012248805208429,
     0.000033497501708607053831],
    [-0.090431683239081056197, -0.067640451907138190756, 0.067596130177045964608, 0.029555257042931552743,
     -0.000013918025751606070112],
    [0.0, 0.0, -0.092336461936711859276, -0.016936493900208171719, -0.000014008679818203615979],
])


def expm(A: np.ndarray) -> np.ndarray:
    """e^A for finite A (..., n, n), real or complex."""
    A = np.asarray(A)
    shape = A.shape
    n = shape[-1]
    A = A.reshape(-1, shape[-2], n)
    K = A.shape[0]
    norm = np.abs(A).sum(axis=-2).max(axis=-1)  # ‖A‖₁ per matrix
    s = np.ceil(np.log2(np.maximum(norm, THETA18) / THETA18)).astype(int)
    order = np.argsort(-s, kind="stable")  # most squarings first: each step squares a leading slice (a view)
    s = s[order]
    powers = np.empty((4, K, n, n), dtype=A.dtype)  # A, A², A³, A⁶ of the scaled matrices
    np.multiply(A[order], np.ldexp(1.0, -s)[:, None, None], out=powers[0])
    np.matmul(powers[0], powers[0], out=powers[1])
    np.matmul(powers[1], powers[0], out=powers[2])
    np.matmul(powers[2], powers[2], out=powers[3])
    combos = (TAYLOR18[:, 1:] @ powers.reshape(4, -1)).reshape(5, K, n, n)  # A₃, B₁ … B₄ less their I terms
    diagonal = np.arange(n)
    combos[:, :, diagonal, diagonal] += TAYLOR18[:, :1, None]
    C = combos[0] @ combos[4]
    C += combos[3]
    X = (combos[2] + C) @ C
    X += combos[1]
    # the squarings alternate between X and a spare buffer (A's, no longer needed), each step writing into the
    # other one's leading slice: a matrix squared s times ends in X for even s, in the spare buffer for odd s
    buffers = (X, powers[0])
    for j in range(int(s[0]) if s.size else 0):
        m = int(np.count_nonzero(s > j))
        np.matmul(buffers[j % 2][:m], buffers[j % 2][:m], out=buffers[1 - j % 2][:m])
    odd = s % 2 == 1
    X[odd] = buffers[1][odd]
    out = np.empty_like(X)
    out[order] = X
    return out.reshape(shape)
