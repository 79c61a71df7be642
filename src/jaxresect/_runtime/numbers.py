"""Command-line numbers checked once, before any work (NumPy only: ``track`` and ``--help``
load no JAX)."""

from __future__ import annotations

import numpy as np


def option_number(option: str, value, *, minimum: float | None = None,
                  maximum: float | None = None, strict: bool = False,
                  integer: bool = False) -> float | int | None:
    """A command-line number checked once, before any work: ``None`` stays ``None``; otherwise
    finite, ``>= minimum`` (``> minimum`` when ``strict``), ``<= maximum``, and whole when
    ``integer``.  ``ValueError`` names the option (``--fps``) and the range."""
    if value is None:
        return None
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"argument {option}: expected a number, got {value!r}") from None
    if not np.isfinite(v):
        raise ValueError(f"argument {option}: must be finite, got {value!r}")
    if integer and not v.is_integer():
        raise ValueError(f"argument {option}: must be a whole number, got {value!r}")
    if minimum is not None and (v <= minimum if strict else v < minimum):
        rel = "greater than" if strict else "at least"
        raise ValueError(f"argument {option}: must be {rel} {minimum:g}, got {value!r}")
    if maximum is not None and v > maximum:
        raise ValueError(f"argument {option}: must be at most {maximum:g}, got {value!r}")
    return int(v) if integer else v


MIN_FPS = 1e-3
"""The lowest frame rate accepted (one frame in 1000 s): below it the times overflow."""


def option_fps(option: str, value) -> float | None:
    """A frame rate (``--fps``): finite and at least :data:`MIN_FPS`."""
    return option_number(option, value, minimum=MIN_FPS)
