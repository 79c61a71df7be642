"""Checks made once, at the public boundary, with errors that name the argument.

Inside jitted code nothing raises; data-dependent problems become per-frame status codes
(see :mod:`jaxresect.status`).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


def as_float_array(name: str, value, *, ndim: Sequence[int] | int | None = None,
                   last: int | None = None, allow_nan: bool = False) -> np.ndarray:
    """Convert ``value`` to a float64 NumPy array, checking shape and finiteness.

    Raises ``ValueError`` naming ``name`` on any problem.
    """
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(
            f"argument {name!r}: cannot be read as an array of numbers ({exc})") from None
    if ndim is not None:
        allowed = (ndim,) if isinstance(ndim, int) else tuple(ndim)
        if arr.ndim not in allowed:
            want = " or ".join(f"{d}-D" for d in allowed)
            raise ValueError(f"argument {name!r}: expected a {want} array, got shape {arr.shape}")
    if last is not None and (arr.ndim == 0 or arr.shape[-1] != last):
        raise ValueError(
            f"argument {name!r}: last axis must have length {last}, got shape {arr.shape}")
    if not allow_nan and not np.all(np.isfinite(arr)):
        bad = np.argwhere(~np.isfinite(arr))[0]
        raise ValueError(
            f"argument {name!r}: non-finite value at index {tuple(int(i) for i in bad)}")
    if allow_nan and np.any(np.isinf(arr)):
        bad = np.argwhere(np.isinf(arr))[0]
        raise ValueError(f"argument {name!r}: infinite value at index {tuple(int(i) for i in bad)}")
    return arr


def positive(name: str, value: float) -> float:
    """A strictly positive finite float, or ``ValueError`` naming ``name``."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"argument {name!r}: expected a number, got {value!r}") from None
    if not np.isfinite(v) or v <= 0:
        raise ValueError(f"argument {name!r}: must be a positive number, got {value!r}")
    return v


def concrete(x) -> np.ndarray | None:
    """``x`` as a NumPy array, or ``None`` when its value is not known (a tracer inside ``jit``
    or ``vmap``; under ``grad``/``jvp`` alone the primal value is known and returned)."""
    import jax

    if isinstance(x, jax.core.Tracer):
        value = getattr(x, "to_concrete_value", lambda: None)()
        return None if value is None else np.asarray(value)
    return np.asarray(x)
