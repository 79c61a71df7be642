"""Small dense linear algebra written out element by element.

The whole-video solve works on millions of tiny matrices (3x3 rotations, 6x6 to 18x18 normal
equations).  XLA's CPU backend sends batched ``jnp.linalg`` calls to LAPACK kernels that map over
the batch on a shared thread pool; for these sizes that is slower than straight-line code and,
in jaxlib 0.10, two such kernels running concurrently can deadlock (an intermittent hang in
``block_until_ready``, reproduced here with ``inv`` beside ``cholesky`` on 20,000 matrices).
Everything in this module is plain arithmetic, unrolled at trace time: it vectorises under
``vmap``, differentiates, and never calls LAPACK.

Sizes are static; the unrolled graphs grow as n^3 / 6, fine up to n ~ 20.  XLA's compile time
grows with them.  ``loop=True`` computes the same arithmetic in a ``fori_loop`` over columns
(or rows), one small body each.  Factoring EPnP's 12x12 normal matrix and the DLT's 11x11
system that way once halved the compile of the candidates' kernel at the same warm speed (the
first call of ``jr.resect`` on the 9x6 board video: 20.9 s -> 9.4 s,
experiments/results/hard_scenes.md); both are now solved by their blocks
(``jaxresect.resection.starts.epnp._block_inverse``,
``jaxresect.resection.starts.dlt._solve_normal``).  The
Levenberg-Marquardt steps, run tens of times per frame, and the per-frame report stay
unrolled.

Three factorisations run once per frame, per frequency or per derivative and are
differentiated again in every traced gradient through ``jr.smooth``, so they use
``loop=True``: Whittle's 6x6 spectral matrices (:func:`jaxresect.smoothing.learning.whittle`), the
implicit derivative at a per-frame minimum (:func:`jaxresect.resection.adjustment.at_optimum`) and
the
block-tridiagonal solve of the MAP states' implicit derivative
(``jaxresect.smoothing.map._map_states``).  The first ``jax.grad`` of the last frame's heave
through ``jr.smooth`` at F = 100 (learned prior) compiled its tangent programs in 80-93 s
unrolled, 67 s with the first two in loops and 50 s with all three (61 s for the first two in
the same hour; first gradient 102-118 s -> 67 s; the gradients agree to 1e-10 relative).
Looping the measurements' 6x6 whitening and the block-tridiagonal solve's D x D pivots
everywhere (the eager MAP iterations too) made the eager smoothing of 60,000 frames
0.91-0.95x as fast (in-process A/Bs), so those stay unrolled.
"""

from __future__ import annotations

import equinox.internal as eqxi
import jax
import jax.flatten_util
import jax.numpy as jnp
import lineax as lx
from jaxtyping import Array, Float

__all__ = ["sym", "gram", "cholesky", "cho_solve", "spd_inverse", "det3", "inv3", "eigh3", "rq3",
           "polar3", "NormalCholesky"]


def sym(M: Float[Array, "*b n n"]) -> Float[Array, "*b n n"]:
    """The symmetric part ``(M + M^T) / 2`` (of each matrix of a batch)."""
    return 0.5 * (M + jnp.swapaxes(M, -1, -2))


def gram(A: Float[Array, "m k"], w: Float[Array, " m"] | None = None,
         B: Float[Array, "m l"] | None = None) -> Float[Array, "k l"]:
    """``A^T diag(w) B`` (default ``B = A``, ``w = 1``) of a tall ``A``, summed over the rows as
    the last, contiguous axis of the transposed factors.  Under ``vmap`` on a CPU this is
    2-3 times faster than ``A.T @ A`` or a sum over the leading axis of ``A[:, :, None] *
    A[:, None, :]`` for the short rows of the per-frame problems (9x6 board, 2048 frames x 108
    rows x 6: 2.1 against 3.8 and 5.5 us per frame)."""
    AT = A.T if w is None else A.T * w
    BT = A.T if B is None else B.T
    if BT.ndim == 1:
        return jnp.sum(AT * BT, -1)
    return jnp.sum(AT[:, None, :] * BT[None, :, :], -1)


def cholesky(A: Float[Array, "n n"], loop: bool = False):
    """Lower Cholesky factor ``L`` of a symmetric positive definite ``A`` and a success flag.

    Non-positive pivots are replaced by a tiny positive number so the result stays finite;
    ``ok`` is then False.  ``loop``: one column per step of a ``fori_loop`` (see the module
    docstring).
    """
    n = A.shape[-1]
    tiny = jnp.finfo(A.dtype).tiny ** 0.5
    if loop:
        rows = jnp.arange(n)

        def column(j, carry):
            L, ok = carry
            s = A[:, j] - L @ L[j]       # L's columns j.. are still zero
            d = jnp.sqrt(jnp.where(s[j] > tiny, s[j], tiny))
            col = jnp.where(rows > j, s / d, jnp.where(rows == j, d, 0.0))
            return L.at[:, j].set(col), ok & (s[j] > 0)
        return jax.lax.fori_loop(0, n, column, (jnp.zeros_like(A), jnp.array(True)))
    L = [[None] * n for _ in range(n)]
    ok = jnp.array(True)
    for j in range(n):
        s = A[j, j]
        for k in range(j):
            s = s - L[j][k] * L[j][k]
        ok = ok & (s > 0)
        d = jnp.sqrt(jnp.where(s > tiny, s, tiny))
        L[j][j] = d
        inv_d = 1.0 / d
        for i in range(j + 1, n):
            s = A[i, j]
            for k in range(j):
                s = s - L[i][k] * L[j][k]
            L[i][j] = s * inv_d
    zero = jnp.zeros_like(A[0, 0])
    rows = [jnp.stack([L[i][j] if j <= i else zero for j in range(n)]) for i in range(n)]
    return jnp.stack(rows), ok


def solve_lower(L: Float[Array, "n n"], b: Float[Array, " n *k"],
                loop: bool = False) -> Float[Array, " n *k"]:
    """Solve ``L z = b`` for a lower-triangular ``L`` (forward substitution, unrolled, or a
    ``fori_loop`` over the rows with ``loop``)."""
    n = L.shape[-1]
    if loop:
        return jax.lax.fori_loop(
            0, n, lambda i, z: z.at[i].set((b[i] - L[i] @ z) / L[i, i]), jnp.zeros_like(b))
    z = [None] * n
    for i in range(n):
        s = b[i]
        for k in range(i):
            s = s - L[i, k] * z[k]
        z[i] = s / L[i, i]
    return jnp.stack(z)


def cho_solve(L: Float[Array, "n n"], b: Float[Array, " n *k"],
              loop: bool = False) -> Float[Array, " n *k"]:
    """Solve ``(L L^T) x = b`` given the lower Cholesky factor (``loop``: as
    :func:`solve_lower`)."""
    n = L.shape[-1]
    z = solve_lower(L, b, loop)
    if loop:
        def back(k, x):
            i = n - 1 - k
            return x.at[i].set((z[i] - L[:, i] @ x) / L[i, i])
        return jax.lax.fori_loop(0, n, back, jnp.zeros_like(z))
    x = [None] * n
    for i in reversed(range(n)):
        s = z[i]
        for k in range(i + 1, n):
            s = s - L[k, i] * x[k]
        x[i] = s / L[i, i]
    return jnp.stack(x)


def spd_inverse(A: Float[Array, "n n"], loop: bool = False):
    """Inverse of a symmetric positive definite matrix and a success flag (``loop``: as
    :func:`cholesky`)."""
    L, ok = cholesky(A, loop)
    return cho_solve(L, jnp.eye(A.shape[-1], dtype=A.dtype), loop), ok


def det3(M: Float[Array, "3 3"]) -> Float[Array, ""]:
    """Determinant of a 3x3 matrix."""
    return jnp.dot(M[0], jnp.cross(M[1], M[2]))


def inv3(M: Float[Array, "3 3"]) -> Float[Array, "3 3"]:
    """Inverse of a 3x3 matrix by cofactors."""
    c0, c1, c2 = jnp.cross(M[1], M[2]), jnp.cross(M[2], M[0]), jnp.cross(M[0], M[1])
    return jnp.stack([c0, c1, c2], -1) / jnp.dot(M[0], c0)


def eigh3(A: Float[Array, "3 3"], sweeps: int = 6):
    """Eigen-decomposition of a symmetric 3x3 matrix by cyclic Jacobi rotations.

    Returns ``(w, V)`` with eigenvalues ``w`` in ascending order and eigenvectors in the
    columns of ``V`` (``A = V diag(w) V^T``).  Six sweeps reach machine precision; they run as a
    ``fori_loop`` (one sweep's three rotations per step: a sixth of the unrolled graph).
    """
    def sweep(_, carry):
        A, V = carry
        for p, q in ((0, 1), (0, 2), (1, 2)):
            apq = A[p, q]
            app, aqq = A[p, p], A[q, q]
            small = jnp.abs(apq) <= 1e-300
            theta = (aqq - app) / (2.0 * jnp.where(small, 1.0, apq))
            t = jnp.sign(theta) / (jnp.abs(theta) + jnp.sqrt(theta * theta + 1.0))
            t = jnp.where(theta == 0, 1.0, t)
            t = jnp.where(small, 0.0, t)
            c = 1.0 / jnp.sqrt(t * t + 1.0)
            s = t * c
            G = jnp.eye(3, dtype=A.dtype).at[p, p].set(c).at[q, q].set(c).at[p, q].set(s) \
                .at[q, p].set(-s)
            A = G.T @ A @ G
            V = V @ G
        return A, V

    A, V = jax.lax.fori_loop(0, sweeps, sweep, (A, jnp.eye(3, dtype=A.dtype)))
    w = jnp.diagonal(A)
    order = jnp.argsort(w)
    return w[order], V[:, order]


def rq3(M: Float[Array, "3 3"]):
    """RQ decomposition ``M = K R`` (``K`` upper triangular, ``R`` orthonormal) by Gram-Schmidt
    on the rows, bottom row first; ``diag(K) > 0`` and ``det R = sign(det M)``."""
    m1, m2, m3 = M[0], M[1], M[2]
    k33 = jnp.linalg.norm(m3)
    r3 = m3 / k33
    k23 = jnp.dot(m2, r3)
    v2 = m2 - k23 * r3
    k22 = jnp.linalg.norm(v2)
    r2 = v2 / k22
    k13, k12 = jnp.dot(m1, r3), jnp.dot(m1, r2)
    v1 = m1 - k12 * r2 - k13 * r3
    k11 = jnp.linalg.norm(v1)
    r1 = v1 / k11
    z = jnp.zeros_like(k11)
    K = jnp.stack([jnp.stack([k11, k12, k13]), jnp.stack([z, k22, k23]), jnp.stack([z, z, k33])])
    return K, jnp.stack([r1, r2, r3])


def polar3(M: Float[Array, "3 3"], iterations: int = 8):
    """Rotation factor of the polar decomposition of ``M`` (``det M > 0``) by scaled Newton
    iterations ``X <- (g X + X^-T / g) / 2`` (a ``fori_loop``), and the mean singular value of
    ``M``.

    The rotation is the nearest one to ``M`` in the Frobenius norm (as an SVD would give).
    """
    def newton(_, X):
        c0, c1, c2 = jnp.cross(X[1], X[2]), jnp.cross(X[2], X[0]), jnp.cross(X[0], X[1])
        det = jnp.dot(X[0], c0)
        Xit = jnp.stack([c0, c1, c2]) / det
        g = jnp.abs(det) ** (-1.0 / 3.0)
        return 0.5 * (g * X + Xit / g)

    X = jax.lax.fori_loop(0, iterations, newton, M)
    return X, jnp.trace(X.T @ M) / 3.0


class NormalCholesky(lx.AbstractLinearSolver):
    """Least-squares solves ``min |A x - b|`` of small, tall, full-rank operators through the
    normal equations ``A^T A x = A^T b`` with an unrolled Cholesky factorisation.

    A lineax solver for :func:`optimistix.least_squares`: Levenberg-Marquardt hands it the
    damped operator ``[J; sqrt(lambda) I]`` of each frame, a (2n + k) x k matrix with k <= 9.
    Materialising it, forming ``A^T A`` element by element and factoring it in straight-line
    code is several times faster under ``vmap`` than ``lx.Normal(lx.Cholesky())`` for these
    sizes, and calls no LAPACK kernel (see the module docstring).
    """

    def init(self, operator, options):
        del options
        A = operator.as_matrix()
        N = gram(A)
        L, ok = cholesky(N)
        zeros = jax.tree_util.tree_map(lambda s: jnp.zeros(s.shape, s.dtype),
                                       operator.in_structure())
        _, unravel = jax.flatten_util.ravel_pytree(zeros)
        return A, L, ok, eqxi.Static(unravel)

    def compute(self, state, vector, options):
        del options
        A, L, ok, unravel = state
        flat, _ = jax.flatten_util.ravel_pytree(vector)
        x = cho_solve(L, jnp.sum(A * flat[:, None], axis=0))
        result = lx.RESULTS.where(ok, lx.RESULTS.successful, lx.RESULTS.singular)
        return unravel.value(x), result, {}

    def transpose(self, state, options):
        raise NotImplementedError("NormalCholesky solves least-squares problems; its transpose "
                                  "(a minimum-norm problem) is not needed by jaxresect")

    def conj(self, state, options):
        return state, options

    def assume_full_rank(self):
        return True

