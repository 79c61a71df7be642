"""Symmetric positive definite block-tridiagonal systems: solve, log-determinant, marginals.

The normal equations of the smoothing pass (a Markov motion prior plus per-frame measurements)
are block tridiagonal in time::

    Lambda = [[A_0, B_0^T,               ],
              [B_0, A_1,   B_1^T,        ],
              [     B_1,   A_2,   ...    ],
              [            ...   A_{n-1} ]]      A_k, B_k: (D, D)

:func:`solve` returns ``x = Lambda^-1 b``, ``log det Lambda`` and, on request, the blocks of
``Lambda^-1`` on the diagonal and the first sub-diagonal (the smoother's marginal covariances
and lag-one cross-covariances) in **O(n D^3)** work, never forming the dense ``(nD, nD)``
matrix.

Two algorithms, the same answer to rounding:

* **block cyclic reduction** (odd-even elimination; Heller 1976, Gander & Golub 1997): the odd
  blocks are eliminated all at once, leaving a block-tridiagonal Schur complement on the even
  blocks, half the size; after ``levels`` halvings the rest is solved sequentially.  Every level
  is one batched operation over ``n / 2^l`` blocks (the parallel-in-time form: depth
  ``O(log n)``); for a symmetric positive definite ``Lambda`` it is a Cholesky factorisation in
  a nested-dissection order, hence as stable.
* **sequential block elimination** (``levels=0``; block Thomas / Cholesky, the information
  form of the Kalman filter and Rauch-Tung-Striebel smoother) with ``lax.scan``: forward Schur
  complements ``S_k = A_k - B_{k-1} S_{k-1}^-1 B_{k-1}^T``, back-substitution, and the selected
  inverse ``Sigma_kk = S_k^-1 + G_k Sigma_{k+1,k+1} G_k^T``, ``G_k = S_k^-1 B_k^T``.

Every small matrix operation uses the unrolled, LAPACK-free helpers of
:mod:`jaxresect._numerics.linalg`, so the solver vectorises, differentiates (forward and reverse
mode)
and never calls a batched LAPACK kernel.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float

from .._numerics import linalg as _la

__all__ = ["BlockTridiagonal", "Solution", "solve", "matvec", "to_dense", "default_levels"]


class BlockTridiagonal(eqx.Module):
    """A symmetric block-tridiagonal matrix by its lower blocks.

    Attributes:
        diag: ``(n, D, D)`` diagonal blocks ``Lambda[k, k]`` (symmetric).
        sub: ``(n - 1, D, D)`` sub-diagonal blocks ``Lambda[k + 1, k]``.
    """

    diag: Float[Array, "n D D"]
    sub: Float[Array, "m D D"]


class Solution(eqx.Module):
    """What :func:`solve` returns.

    Attributes:
        x: ``(n, D)`` the solution of ``Lambda x = b``.
        logdet: ``log det Lambda``.
        ok: whether every pivot block was positive definite.
        cov_diag: ``(n, D, D)`` diagonal blocks of ``Lambda^-1`` (or ``None``).
        cov_sub: ``(n - 1, D, D)`` blocks ``(Lambda^-1)[k + 1, k]`` (or ``None``).
    """

    x: Float[Array, "n D"]
    logdet: Float[Array, ""]
    ok: Bool[Array, ""]
    cov_diag: Float[Array, "n D D"] | None = None
    cov_sub: Float[Array, "m D D"] | None = None


def _t(M):
    return jnp.swapaxes(M, -1, -2)


def _mm(A, B):
    return jnp.einsum("...ij,...jk->...ik", A, B)


def _mv(A, x):
    return jnp.einsum("...ij,...j->...i", A, x)


def _inverse(A, loop: bool = False):
    """Batched SPD inverse, log-determinant and success flag (unrolled Cholesky, or in loops:
    :mod:`jaxresect._numerics.linalg`)."""
    def one(a):
        L, ok = _la.cholesky(a, loop)
        inv = _la.cho_solve(L, jnp.eye(a.shape[-1], dtype=a.dtype), loop)
        return _la.sym(inv), 2.0 * jnp.sum(jnp.log(jnp.diagonal(L))), ok

    f = one
    for _ in range(A.ndim - 2):
        f = jax.vmap(f)
    return f(A)


def matvec(T: BlockTridiagonal, x: Float[Array, "n D"]) -> Float[Array, "n D"]:
    """``Lambda @ x`` blockwise."""
    y = _mv(T.diag, x)
    if x.shape[0] > 1:
        y = y.at[1:].add(_mv(T.sub, x[:-1]))
        y = y.at[:-1].add(_mv(_t(T.sub), x[1:]))
    return y


def to_dense(T: BlockTridiagonal) -> Float[Array, "nD nD"]:
    """The dense ``(n D, n D)`` matrix (for tests on tiny problems only)."""
    n, D = T.diag.shape[0], T.diag.shape[1]
    M = jnp.zeros((n * D, n * D), T.diag.dtype)
    for k in range(n):
        M = M.at[k * D:(k + 1) * D, k * D:(k + 1) * D].set(T.diag[k])
        if k + 1 < n:
            M = M.at[(k + 1) * D:(k + 2) * D, k * D:(k + 1) * D].set(T.sub[k])
            M = M.at[k * D:(k + 1) * D, (k + 1) * D:(k + 2) * D].set(T.sub[k].T)
    return M


def default_levels(n: int, base: int = 256, most: int = 8) -> int:
    """Cyclic-reduction levels that leave at most ``base`` blocks to the sequential scan."""
    levels = 0
    while n > base and levels < most:
        n = (n + 1) // 2
        levels += 1
    return levels


# ---------------------------------------------------------------- sequential block elimination
def _sequential(A, B, b, marginals: bool, loop: bool = False):
    D = A.shape[-1]
    dtype = A.dtype
    Bnext = jnp.concatenate([B, jnp.zeros((1, D, D), dtype)], 0)  # Bnext[k] = Lambda[k+1, k]

    def step(carry, inp):
        K_prev, c_prev, B_prev = carry  # K_{k-1} = B_{k-1} S_{k-1}^-1
        A_k, B_k, b_k = inp
        S = A_k - _mm(K_prev, _t(B_prev))
        c = b_k - _mv(K_prev, c_prev)
        Sinv, logdet, ok = _inverse(S, loop)
        return (_mm(B_k, Sinv), c, B_k), (Sinv, c, logdet, ok)

    init = (jnp.zeros((D, D), dtype), jnp.zeros(D, dtype), jnp.zeros((D, D), dtype))
    _, (Sinv, c, logdets, oks) = jax.lax.scan(step, init, (A, Bnext, b))

    def backward(carry, inp):
        x_next, Sig_next = carry
        Sinv_k, c_k, B_k = inp  # B_k = Lambda[k+1, k]
        x = _mv(Sinv_k, c_k - _mv(_t(B_k), x_next))
        if marginals:
            G = _mm(Sinv_k, _t(B_k))
            cross = -_mm(Sig_next, _t(G))  # Sigma[k+1, k]
            Sig = _la.sym(Sinv_k - _mm(G, cross))
            return (x, Sig), (x, Sig, cross)
        return (x, Sig_next), (x,)

    init_b = (jnp.zeros(D, dtype), jnp.zeros((D, D), dtype))
    _, outs = jax.lax.scan(backward, init_b, (Sinv, c, Bnext), reverse=True)
    x = outs[0]
    logdet = jnp.sum(logdets)
    ok = jnp.all(oks)
    if marginals:
        return x, logdet, ok, outs[1], outs[2][:-1]
    return x, logdet, ok, None, None


# ------------------------------------------------------------------------ block cyclic reduction
def _reduce(A, B, b, levels: int, marginals: bool, loop: bool = False):
    n, D = A.shape[0], A.shape[-1]
    if levels == 0 or n <= 2:
        return _sequential(A, B, b, marginals, loop)
    dtype = A.dtype
    pad = n % 2 == 0
    if pad:  # a decoupled identity block at the end: every odd block gets two neighbours
        A = jnp.concatenate([A, jnp.eye(D, dtype=dtype)[None]], 0)
        B = jnp.concatenate([B, jnp.zeros((1, D, D), dtype)], 0)
        b = jnp.concatenate([b, jnp.zeros((1, D), dtype)], 0)
    Ae, Ao = A[0::2], A[1::2]           # m + 1 even, m odd blocks
    Bl, Br = B[0::2], B[1::2]           # Lambda[i, i-1], Lambda[i+1, i] for odd i
    be, bo = b[0::2], b[1::2]
    Ainv, logdet_o, ok_o = _inverse(Ao, loop)
    G1 = _mm(Ainv, Bl)                  # A_i^-1 Lambda[i, i-1]
    G2 = _mm(Ainv, _t(Br))              # A_i^-1 Lambda[i, i+1]
    zero = jnp.zeros((1, D, D), dtype)
    zero_v = jnp.zeros((1, D), dtype)
    A_red = Ae - jnp.concatenate([_la.sym(_mm(_t(Bl), G1)), zero], 0) \
        - jnp.concatenate([zero, _la.sym(_mm(Br, G2))], 0)
    B_red = -_mm(Br, G1)
    u = _mv(Ainv, bo)
    b_red = be - jnp.concatenate([_mv(_t(Bl), u), zero_v], 0) \
        - jnp.concatenate([zero_v, _mv(Br, u)], 0)
    xe, logdet_e, ok_e, Se, Se_sub = _reduce(A_red, B_red, b_red, levels - 1, marginals, loop)
    xo = u - _mv(G1, xe[:-1]) - _mv(G2, xe[1:])
    m = Ao.shape[0]
    x = jnp.stack([xe[:-1], xo], 1).reshape(2 * m, D)
    x = jnp.concatenate([x, xe[-1:]], 0)
    logdet = jnp.sum(logdet_o) + logdet_e
    ok = jnp.all(ok_o) & ok_e
    cov_diag = cov_sub = None
    if marginals:
        S11, S22 = Se[:-1], Se[1:]      # Sigma at the left and right even neighbours
        S21 = Se_sub                    # Sigma[right, left]
        C1 = -(_mm(G1, S11) + _mm(G2, S21))          # Sigma[i, i-1]
        C2 = -(_mm(G1, _t(S21)) + _mm(G2, S22))      # Sigma[i, i+1]
        So = _la.sym(Ainv - _mm(C1, _t(G1)) - _mm(C2, _t(G2)))
        cov_diag = jnp.concatenate([jnp.stack([S11, So], 1).reshape(2 * m, D, D), Se[-1:]], 0)
        cov_sub = jnp.stack([C1, _t(C2)], 1).reshape(2 * m, D, D)
    if pad:
        x = x[:-1]
        if marginals:
            cov_diag, cov_sub = cov_diag[:-1], cov_sub[:-1]
    return x, logdet, ok, cov_diag, cov_sub


def solve(T: BlockTridiagonal, b: Float[Array, "n D"], *, marginals: bool = False,
          levels: int | None = None, loop: bool = False) -> Solution:
    """Solve ``Lambda x = b`` for a symmetric positive definite block-tridiagonal ``Lambda``.

    Args:
        T: the matrix (:class:`BlockTridiagonal`).
        b: ``(n, D)`` right-hand side.
        marginals: also return the diagonal and first sub-diagonal blocks of ``Lambda^-1``.
        levels: cyclic-reduction levels before the sequential scan takes over (default
            :func:`default_levels`: at most 256 blocks left; 0 is the purely sequential
            block Thomas / RTS form).
        loop: factor the pivot blocks in ``fori_loop``s instead of unrolled (the same
            arithmetic; a smaller graph for programs that are compiled more often than they
            run, such as the implicit derivative of the MAP states).

    Returns:
        A :class:`Solution`.  A pivot that is not positive definite sets ``ok`` False (the
        numbers are then finite but meaningless); nothing raises inside ``jit``.
    """
    n = T.diag.shape[0]
    if T.diag.ndim != 3 or T.diag.shape[1] != T.diag.shape[2]:
        raise ValueError(f"argument 'T': diagonal blocks must be (n, D, D), got {T.diag.shape}")
    if T.sub.shape != (max(n - 1, 0),) + T.diag.shape[1:]:
        raise ValueError(f"argument 'T': sub-diagonal blocks must be {(n - 1,) + T.diag.shape[1:]}"
                         f", got {T.sub.shape}")
    if b.shape != T.diag.shape[:2]:
        raise ValueError(f"argument 'b': expected shape {T.diag.shape[:2]}, got {b.shape}")
    levels = default_levels(n) if levels is None else int(levels)
    x, logdet, ok, cd, cs = _reduce(T.diag, T.sub, b, levels, marginals, loop)
    return Solution(x=x, logdet=logdet, ok=ok, cov_diag=cd, cov_sub=cs)
