"""The robust losses of the per-frame adjustment and the smoother, written once.

``rho(s)`` of a squared residual norm ``s`` (px^2) with scale ``c`` (px): least squares
(``None``: ``rho = s``), Huber (``s`` up to ``c^2``, then ``2 c sqrt(s) - c^2``) or Cauchy
(``c^2 log(1 + s / c^2)``).  Both branches stay finite at ``s = 0`` and so do their
derivatives (no square root of zero is differentiated).
"""

from __future__ import annotations

import jax.numpy as jnp

__all__ = ["rho"]


def rho(kind: str | None, s, c):
    """``(rho(s), drho/ds)`` elementwise (module docstring); ``kind`` is ``None``,
    ``"huber"`` or ``"cauchy"``."""
    if kind is None:
        return s, jnp.ones_like(s)
    c2 = c * c
    if kind == "huber":
        root = jnp.sqrt(jnp.where(s > c2, s, c2))
        return jnp.where(s <= c2, s, 2.0 * c * root - c2), jnp.where(s <= c2, 1.0, c / root)
    if kind == "cauchy":
        return c2 * jnp.log1p(s / c2), 1.0 / (1.0 + s / c2)
    raise ValueError(f"robust loss: expected None, 'huber' or 'cauchy', got {kind!r}")
