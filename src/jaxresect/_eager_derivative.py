"""Derivatives of a solve that makes host decisions, taken at its eager answer.

:func:`jaxresect.smooth` and :func:`jaxresect.calibration.calibrate` choose on the host (valid
frames, outliers, a learned prior; rejected views, blunders), so they cannot be traced
through.  With traced inputs they go through :func:`at_eager_answer`, one
:func:`jax.custom_jvp`:

* the **answer** is the eager call on the inputs' values, run in a worker thread: JAX's trace
  state is per thread, and under :func:`jax.grad` the rule runs inside a partial-evaluation
  trace that would stage out the effectful parts of the solve (equinox's runtime checks)
  instead of running them;
* the **tangent** is :func:`jax.jvp` of a JAX function of the inputs that reproduces the
  answer's outputs with its decisions held (each caller's ``resolve``).  Reverse mode
  transposes it.
"""

from __future__ import annotations

import concurrent.futures
from collections.abc import Callable, Sequence

import equinox as eqx
import jax
import jax.numpy as jnp

__all__ = ["at_eager_answer", "is_traced"]


def is_traced(*trees) -> bool:
    """Whether any leaf of ``trees`` is a JAX tracer."""
    return any(isinstance(leaf, jax.core.Tracer) for leaf in jax.tree_util.tree_leaves(trees))


def at_eager_answer(theta, host: Callable, resolve: Callable | None, fields: Sequence[str],
                    message: str, tangent: Callable | None = None):
    """``(answer, outputs)``: ``answer = host(theta's values)`` (the eager solve), and
    ``outputs`` the answer's ``fields`` (float arrays) carrying the derivatives with respect
    to ``theta``'s inexact arrays.

    ``resolve(answer, theta_values)`` returns a JAX function of ``theta`` giving those fields
    with the answer's decisions held; it is differentiated at ``theta``'s values.  Or
    ``tangent(answer, theta_values, dtheta)`` returns the fields' tangents itself (``dtheta``:
    ``theta``'s inexact arrays' tangents, ``None`` elsewhere): a caller whose tangent is one
    compiled function of stable identity lets reverse mode reuse its transpose.  Under
    :func:`jax.jit` / :func:`jax.vmap` (no values) ``ValueError(message)``.
    """
    dyn, static = eqx.partition(theta, eqx.is_inexact_array)
    box = {}

    @jax.custom_jvp
    def run(values):
        raise ValueError(message)

    @run.defjvp
    def _jvp(primals, tangents):
        (values,), (dvalues,) = primals, tangents
        if is_traced(values):
            raise ValueError(message)
        concrete = eqx.combine(values, static)
        with concurrent.futures.ThreadPoolExecutor(1) as pool:
            answer = pool.submit(host, concrete).result()
        box["answer"] = answer
        if tangent is not None:
            dout = tangent(answer, concrete, dvalues)
        else:
            of_theta = resolve(answer, concrete)
            _, dout = jax.jvp(lambda v: of_theta(eqx.combine(v, static)), (values,),
                              (dvalues,))
        return {k: jnp.asarray(getattr(answer, k), dtype=float) for k in fields}, dout

    outputs = run(dyn)
    return box["answer"], outputs
