"""The median of one frame's valid values, for ``vmap`` over a video: a bitonic sorting network.

The outlier test of every frame (``resection._flagged``) scales its threshold by the median of
the frame's residual norms.  ``jnp.nanmedian`` sorts, and XLA's CPU sort calls a comparator
per comparison: on the 9x6 board (2048 frames x 54 points, 2-core CPU) it cost 5.8 us per frame,
half of the whole report.  A bitonic network (Batcher 1968) sorts with a fixed pattern of
elementwise minima and maxima -- ``log2(m) (log2(m) + 1) / 2`` stages over the values padded to
``m = 2^p`` -- that vectorises across the frames like any other arithmetic.
"""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, Bool, Float

__all__ = ["sort", "median"]


def sort(x: Float[Array, " n"]) -> Float[Array, " n"]:
    """``x`` in ascending order (a bitonic network; NaN is not allowed: use ``inf``)."""
    n = x.shape[-1]
    m = 1 << max(n - 1, 0).bit_length()
    if m == 1:
        return x
    v = jnp.concatenate([x, jnp.full(x.shape[:-1] + (m - n,), jnp.inf, x.dtype)], -1)
    lead = v.shape[:-1]
    k = 2
    while k <= m:
        j = k // 2
        while j >= 1:
            # pairs (i, i + j) within blocks of 2j; a block sorts ascending where i & k == 0
            pairs = v.reshape(lead + (m // (2 * j), 2, j))
            lo = jnp.minimum(pairs[..., 0, :], pairs[..., 1, :])
            hi = jnp.maximum(pairs[..., 0, :], pairs[..., 1, :])
            asc = ((jnp.arange(m // (2 * j)) * 2 * j) & k) == 0
            asc = asc[:, None]
            first = jnp.where(asc, lo, hi)
            second = jnp.where(asc, hi, lo)
            v = jnp.stack([first, second], -2).reshape(lead + (m,))
            j //= 2
        k *= 2
    return v[..., :n]


def median(x: Float[Array, " n"], valid: Bool[Array, " n"]) -> Float[Array, ""]:
    """The median of ``x`` where ``valid`` and not NaN (the mean of the two middle values for
    an even count, as :func:`numpy.nanmedian`); NaN when nothing is valid."""
    valid = valid & ~jnp.isnan(x)
    count = jnp.sum(valid).astype(jnp.int32)
    s = sort(jnp.where(valid, x, jnp.inf))
    i = jnp.arange(x.shape[-1])
    lo = jnp.maximum((count - 1) // 2, 0)
    hi = jnp.maximum(count // 2, 0)
    mid = 0.5 * (jnp.sum(jnp.where(i == lo, s, 0.0)) + jnp.sum(jnp.where(i == hi, s, 0.0)))
    return jnp.where(count > 0, mid, jnp.nan)
