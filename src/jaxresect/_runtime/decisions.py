"""Host decisions of a solve, the one rule for every solve that makes them.

A solve that chooses from values -- which frames are valid, which targets are outliers, which
candidate start wins, where a learned prior starts, which calibration views are rejected --
is written in two parts:

1. a **decision step**: a host function of NumPy values that returns the choices as a typed,
   fixed-shape pytree (an equinox Module of arrays), and
2. one **pure JAX solve** given those choices, with the implicit-function theorem at each
   inner minimum (:func:`jaxresect._numerics.implicit.at_minimum`).

:func:`decide` runs the decision step: on the values themselves when they are concrete (an
eager call), and through :func:`jax.pure_callback` when they are traced (``jit``, ``vmap``,
``grad``, ``hessian``: the choices are then made when the program runs, on the values it
runs with).  The choices carry no derivative (the inputs reach the host through
:func:`jax.lax.stop_gradient`); the derivative of the answer is the solve's.  So ``jit``,
``vmap``, ``grad`` and their compositions work on every solve alike.
"""

from __future__ import annotations

from collections.abc import Callable

import jax
import numpy as np

__all__ = ["all_known", "decide", "values_of"]

_TRACED = (jax.errors.TracerArrayConversionError, jax.errors.ConcretizationTypeError,
           jax.errors.TracerBoolConversionError, jax.errors.TracerIntegerConversionError)


def all_known(tree) -> bool:
    """Whether every leaf of ``tree`` has its value now (NumPy arrays and numbers, and JAX
    arrays that hold their data), not a tracer's (a value known only when the program runs);
    nothing is copied."""
    for leaf in jax.tree.leaves(tree):
        if isinstance(leaf, jax.Array):
            try:
                leaf.addressable_shards
            except _TRACED:
                return False
    return True


def values_of(tree):
    """``tree`` with every array leaf as a NumPy array, or ``None`` when any is traced (its
    value is known only when the program runs)."""
    if not all_known(tree):
        return None
    try:
        return jax.tree.map(np.asarray, tree)
    except _TRACED:
        return None


def decide(step: Callable, like, *args):
    """``step(*args)`` on the host: the decisions of a solve.

    Args:
        step: a function of ``args`` (their values: the arrays as given in an eager call,
            NumPy arrays when traced) returning a pytree of arrays with the structure, shapes
            and dtypes of ``like``.
        like: the decisions' pytree of :class:`jax.ShapeDtypeStruct` (fixed by the inputs'
            shapes, never by their values).
        args: pytrees of arrays, concrete or traced.

    Concrete ``args``: ``step`` runs now.  Traced: through :func:`jax.pure_callback` when the
    program runs (``vmap``: once per batch element); either way the decisions carry no
    derivative.
    """
    if all_known(args):       # an eager call: the values as they are (NumPy or JAX)
        return _conform(step(*args), like)
    leaves, treedef = jax.tree.flatten(jax.lax.stop_gradient(args))

    def host(*flat):
        out = step(*jax.tree.unflatten(treedef, [np.asarray(a) for a in flat]))
        return _conform(out, like)

    return jax.pure_callback(host, like, *leaves, vmap_method="sequential")


def _conform(out, like):
    """``out`` as NumPy arrays of ``like``'s shapes and dtypes (a decision step that returns
    anything else is a bug: said in one line)."""
    def one(o, spec):
        a = np.asarray(o, dtype=spec.dtype)
        if a.shape != tuple(spec.shape):
            raise ValueError(f"a decision has shape {a.shape}, expected {tuple(spec.shape)}")
        return a
    return jax.tree.map(one, out, like)
