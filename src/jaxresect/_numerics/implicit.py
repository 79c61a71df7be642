"""Derivatives at a minimum: the implicit function theorem, to any order.

``u*(theta) = argmin_u Phi(u, theta)`` is found by a decision step or an iterative solve
(whose iterations carry no derivative); :func:`at_minimum` returns it with the derivative of
the minimum: ``g(u*, theta) = 0`` for the gradient ``g = grad_u Phi``, so

    du* = -H^-1 (d_theta g) dtheta,        H = d_u g  (the exact Hessian of Phi)

The rule evaluates ``H`` and ``d_theta g`` at :func:`at_minimum` itself, so differentiating it
again moves them with the minimum: second derivatives (``jax.hessian``) are exact too.  A
``custom_jvp``: ``jvp``, ``jacfwd``, ``grad``, ``jacrev``, ``jit`` and ``vmap`` all compose, and
a call that is not differentiated pays nothing.  optimistix's ``ImplicitAdjoint`` is the same
theorem for its own solvers.
"""

from __future__ import annotations

import functools
from collections.abc import Callable

import jax
import jax.numpy as jnp
import jax.scipy.linalg

__all__ = ["at_minimum", "dense_solve"]


def dense_solve(H, b):
    """``H^-1 b`` for a dense symmetric ``H`` by its Cholesky factor; zero where ``H`` is not
    positive definite or not finite (a degenerate minimum has no derivative: never NaN)."""
    eye = jnp.eye(H.shape[0], dtype=H.dtype)
    L = jnp.linalg.cholesky(jnp.where(jnp.all(jnp.isfinite(H)), H, eye))
    ok = jnp.all(jnp.isfinite(L))
    L = jnp.where(ok, L, eye)
    x = jax.scipy.linalg.cho_solve((L, True), jnp.where(ok, b, 0.0))
    return x


@functools.partial(jax.custom_jvp, nondiff_argnums=(0, 1))
def at_minimum(gradient: Callable, solve: Callable | None, u, theta):
    """``u`` (a minimum found elsewhere), carrying the derivative of the minimum with respect
    to ``theta``.

    Args:
        gradient: ``(u, theta) -> grad_u Phi`` (a pytree like ``u``; here ``u`` is one array).
        solve: ``(u, theta, b) -> H^-1 b`` with ``H`` the Hessian at ``(u, theta)``, or
            ``None``: dense, from :func:`jax.jacfwd` of ``gradient``
            (:func:`dense_solve`).  Written in JAX, so that it moves with ``u`` and
            ``theta`` under a second derivative.
        u: the minimum (any derivative it carries is ignored: it is a decision).
        theta: the pytree the minimum depends on: everything the functions use that may be
            traced goes through it (``gradient`` and ``solve`` must not close over traced
            values, a rule of :func:`jax.custom_jvp`).
    """
    return u


@at_minimum.defjvp
def _at_minimum_jvp(gradient, solve, primals, tangents):
    u, theta = primals
    _, dtheta = tangents
    # the minimum through this function again: a second derivative moves H and d_theta g with
    # it (the theorem differentiated once more)
    u = at_minimum(gradient, solve, u, theta)
    _, dg = jax.jvp(lambda th: gradient(u, th), (theta,), (dtheta,))
    if solve is None:
        H = jax.jacfwd(gradient)(u, theta)
        du = dense_solve(H, dg)
    else:
        du = solve(u, theta, dg)
    return u, -du
