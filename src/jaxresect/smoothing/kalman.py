"""Kalman filter and modified Bryson-Frazier smoother: the O(F) solve of one smoothing step.

One Gauss-Newton step of the smoothing pass minimises a quadratic: a linear-Gaussian Markov
prior on the states ``x_k`` (``D`` numbers per frame) plus, per frame, a quadratic measurement
term ``1/2 |nu_k - G_k x_k|^2`` with ``G_k = L_k^T C`` — the linearised reprojection residuals
of the frame compressed to six numbers (``H_k = J^T J / sigma^2 = L_k L_k^T`` its information
about the pose coordinates ``C x_k``, ``nu_k = L_k^-1 eta_k`` with the information vector
``eta_k``).  Its normal equations are block tridiagonal; a forward Kalman filter and the
modified Bryson-Frazier backward pass (Bierman 1977) solve them exactly in ``O(F D^3)``:

* The whitened measurement has unit noise, so its six rows are processed as six sequential
  scalar updates (``s = 1 + g^T P g``, ``P <- P - P g g^T P / s``): no matrix is ever inverted,
  not even ``H_k`` (which may be singular).
* The backward pass needs only the filtered covariances ``P_k`` and ``Hs_k = G_k^T G_k``
  (``C^T H_k C``), because with unit measurement noise ``K = P G^T``, ``S^-1 e = nu - G x``
  and ``S^-1 = I - G P G^T``::

      lt_k = Hs_k x_k - b_k + (I - P_k Hs_k)^T lh_k,      lh_{k-1} = A^T lt_k,   lh_{F-1} = 0
      Lt_k = Hs_k - Hs_k P_k Hs_k + (I - P_k Hs_k)^T Lh_k (I - P_k Hs_k),   Lh_{k-1} = A^T Lt_k A
      x_k|F = x_k - P_k lh_k,      P_k|F = P_k - P_k Lh_k P_k

  (``x_k, P_k`` filtered, ``b_k = G_k^T nu_k = C^T eta_k``).

The filter also gives the log marginal likelihood of the whitened measurements (the chain
rule over the scalar updates: ``sum -1/2 (e^2 / s + log s + log 2 pi)``).  With the same
``H_k`` and prior, new information vectors need only the cheap mean recursions
(:func:`resolve`).  References: Bierman, *Factorization Methods for Discrete Sequential
Estimation* (1977); Särkkä, *Bayesian Filtering and Smoothing* (2013), ch. 4 and 8.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float

from .._numerics import linalg as _la

__all__ = ["Model", "Gains", "Smoothed", "smooth", "resolve", "loglik", "predict"]


class Model(eqx.Module):
    """A linear-Gaussian Markov prior.

    Attributes:
        A: ``(D, D)`` transition; Q: ``(D, D)`` process noise covariance; or ``(F, D, D)``
            each, one per step (``A[k]``, ``Q[k]`` from frame ``k`` to ``k + 1``: frames at
            uneven times; the last only by :func:`predict` of the frame after the record);
        P0: ``(D, D)`` covariance of the first state; C: ``(6, D)`` pose coordinates;
        m0: ``(D,)`` mean of the first state (``None``: zero).  A long record smoothed in
            windows starts each window from the filter's prediction of its first state
            (``m0, P0``) given the frames before it (:func:`predict`).
    """

    A: Float[Array, "D D"]
    Q: Float[Array, "D D"]
    P0: Float[Array, "D D"]
    C: Float[Array, "6 D"]
    m0: Float[Array, " D"] | None = None

    def initial_mean(self):
        D = self.A.shape[-1]
        return jnp.zeros(D, self.A.dtype) if self.m0 is None else self.m0

    @property
    def per_step(self) -> bool:
        """Whether ``A`` and ``Q`` are given per step."""
        return self.A.ndim == 3

    def transitions(self):
        """Scan inputs ``(A_k, Q_k)`` of the forward recursions (``()`` when time-invariant)."""
        return (self.A, self.Q) if self.per_step else ()

    def previous(self):
        """Scan inputs ``(A_{k-1},)`` of the backward recursions, the step into frame ``k``
        (frame 0's is never used); ``()`` when time-invariant."""
        if not self.per_step:
            return ()
        return (jnp.concatenate([self.A[:1], self.A[:-1]], 0),)

    def at(self, inp):
        """``(A, Q)`` of one step, from the scan inputs' tail (:meth:`transitions`)."""
        return inp if self.per_step else (self.A, self.Q)


class Gains(eqx.Module):
    """What the filter keeps for the backward pass and for :func:`resolve`: the filtered
    covariances ``P (F, D, D)`` and ``Hs = C^T H C (F, D, D)`` (zero where unused)."""

    P: Float[Array, "F D D"]
    Hs: Float[Array, "F D D"]


class Smoothed(eqx.Module):
    """Output of :func:`smooth`.

    Attributes:
        mean: ``(F, D)`` posterior means of the states.
        loglik: log marginal likelihood of the whitened measurements (measured frames).
        frame_loglik: ``(F,)`` its terms per frame (0 where unused).
        ok: every innovation variance was positive.
        pose_cov: ``(F, 6, 6)`` posterior covariance of the pose coordinates ``C x`` (or None).
        state_var: ``(F, D)`` posterior variances of the states (or None).
        gains: the filter's :class:`Gains` (for :func:`resolve`).
    """

    mean: Float[Array, "F D"]
    loglik: Float[Array, ""]
    ok: Bool[Array, ""]
    frame_loglik: Float[Array, " F"] | None = None
    pose_cov: Float[Array, "F 6 6"] | None = None
    state_var: Float[Array, "F D"] | None = None
    gains: Gains | None = None


def _prepare(model: Model, L, nu, used):
    u = used.astype(L.dtype)
    G = jnp.einsum("fji,jd->fid", L, model.C) * u[:, None, None]   # (F, 6, D) = L^T C
    nu = nu * u[:, None]
    b = jnp.einsum("fid,fi->fd", G, nu)
    Hs = jnp.einsum("fid,fie->fde", G, G)
    return G, nu, b, Hs, u


def _filter(model: Model, G, nu, u, unroll):
    dtype = model.A.dtype
    log2pi = jnp.log(2.0 * jnp.pi)

    def step(carry, inp):
        x, P = carry
        Gk, nk, uk = inp[:3]
        A, Q = model.at(inp[3:])
        ll = jnp.zeros((), dtype)
        ok = jnp.array(True)
        for i in range(Gk.shape[0]):      # six scalar updates (unit noise)
            g = Gk[i]
            Pg = P @ g
            sv = 1.0 + g @ Pg
            e = nk[i] - g @ x
            ok = ok & (sv > 0)
            sv = jnp.where(sv > 0, sv, 1.0)
            x = x + Pg * (e / sv)
            P = P - jnp.outer(Pg, Pg) / sv
            ll = ll - 0.5 * (e * e / sv + jnp.log(sv) + log2pi)
        P = _la.sym(P)
        return (A @ x, _la.sym(A @ P @ A.T + Q)), (x, P, ll * uk, ok)

    init = (model.initial_mean().astype(dtype), model.P0)
    _, out = jax.lax.scan(step, init, (G, nu, u) + model.transitions(), unroll=unroll)
    return out


def predict(model: Model, L: Float[Array, "F 6 6"], nu: Float[Array, "F 6"],
            used: Bool[Array, " F"], k, unroll: int = 1):
    """``(mean, covariance)`` of the state of frame ``k`` (``1 <= k <= F``, may be traced)
    given the measurements of frames ``0 .. k-1``: the filter's prediction, the prior
    (``Model.m0, Model.P0``) of a window that starts at frame ``k``."""
    G, nu, _, _, u = _prepare(model, L, nu, used)
    xf, Pf, _, _ = _filter(model, G, nu, u, unroll)
    A, Q = model.A, model.Q
    if model.per_step:
        A = jax.lax.dynamic_index_in_dim(A, k - 1, keepdims=False)
        Q = jax.lax.dynamic_index_in_dim(Q, k - 1, keepdims=False)
    x = jax.lax.dynamic_index_in_dim(xf, k - 1, keepdims=False)
    P = jax.lax.dynamic_index_in_dim(Pf, k - 1, keepdims=False)
    return A @ x, _la.sym(A @ P @ A.T + Q)


def loglik(model: Model, L: Float[Array, "F 6 6"], nu: Float[Array, "F 6"],
           used: Bool[Array, " F"], unroll: int = 1) -> Float[Array, ""]:
    """The filter's log marginal likelihood of the whitened measurements alone."""
    G, nu, _, _, u = _prepare(model, L, nu, used)
    return jnp.sum(_filter(model, G, nu, u, unroll)[2])


def smooth(model: Model, L: Float[Array, "F 6 6"], nu: Float[Array, "F 6"],
           used: Bool[Array, " F"], covariance: bool = False, unroll: int = 1) -> Smoothed:
    """Posterior means (and covariances) of the states given the whitened measurements.

    Args:
        model: the prior (:class:`Model`).
        L: ``(F, 6, 6)`` per-frame factors of the measurement information ``H = L L^T``.
        nu: ``(F, 6)`` whitened measurements (``nu = L^-1 eta``, ``eta`` the information
            vector).
        used: ``(F,)`` frames with a measurement; the others are predicted by the prior only.
        covariance: also compute the posterior covariances.
        unroll: ``lax.scan`` unrolling.
    """
    D = model.A.shape[-1]
    dtype = model.A.dtype
    C = model.C
    G, nu, b, Hs, u = _prepare(model, L, nu, used)
    xf, Pf, ll, oks = _filter(model, G, nu, u, unroll)
    eye = jnp.eye(D, dtype=dtype)

    def backward(carry, inp):
        lh, Lh = carry
        xk, Pk, Hk, bk = inp[:4]
        A = inp[4] if model.per_step else model.A      # the step into frame k
        mean = xk - Pk @ lh
        lt = Hk @ xk - bk + lh - Hk @ (Pk @ lh)
        if covariance:
            IPH = eye - Pk @ Hk
            Ps = _la.sym(Pk - Pk @ Lh @ Pk)
            Lt = _la.sym(Hk - Hk @ Pk @ Hk + IPH.T @ Lh @ IPH)
            outs = (mean, C @ Ps @ C.T, jnp.diagonal(Ps))
            return (A.T @ lt, _la.sym(A.T @ Lt @ A)), outs
        return (A.T @ lt, Lh), (mean,)

    init_b = (jnp.zeros(D, dtype), jnp.zeros((D, D), dtype) if covariance else jnp.zeros(()))
    _, outs = jax.lax.scan(backward, init_b, (xf, Pf, Hs, b) + model.previous(), reverse=True,
                           unroll=unroll)
    ok = jnp.all(oks)
    gains = Gains(P=Pf, Hs=Hs)
    if covariance:
        return Smoothed(mean=outs[0], loglik=jnp.sum(ll), ok=ok, frame_loglik=ll,
                        pose_cov=outs[1], state_var=outs[2], gains=gains)
    return Smoothed(mean=outs[0], loglik=jnp.sum(ll), ok=ok, frame_loglik=ll, gains=gains)


def resolve(model: Model, gains: Gains, b: Float[Array, "F D"],
            unroll: int = 1) -> Float[Array, "F D"]:
    """Posterior means for new information vectors ``b = C^T eta (F, D)`` with the same
    ``H_k`` and prior: the filter's covariances are reused and only the (cheap) mean
    recursions run — the quasi-Newton refinement of the smoothing pass."""
    dtype = model.A.dtype
    D = model.A.shape[-1]

    def forward(x, inp):
        Pk, Hk, bk = inp[:3]
        A, _ = model.at(inp[3:])
        xf = x + Pk @ (bk - Hk @ x)
        return A @ xf, xf

    x0 = model.initial_mean().astype(dtype)
    _, xf = jax.lax.scan(forward, x0, (gains.P, gains.Hs, b) + model.transitions(),
                         unroll=unroll)

    def backward(lh, inp):
        xk, Pk, Hk, bk = inp[:4]
        A = inp[4] if model.per_step else model.A      # the step into frame k
        lt = Hk @ xk - bk + lh - Hk @ (Pk @ lh)
        return A.T @ lt, xk - Pk @ lh

    _, mean = jax.lax.scan(backward, jnp.zeros(D, dtype), (xf, gains.P, gains.Hs, b)
                           + model.previous(), reverse=True, unroll=unroll)
    return mean
