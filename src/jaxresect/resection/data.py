"""What the whole-video solve holds, one Module each: the arrays every frame shares
(:class:`Shared`), one video's per-frame inputs (:class:`FrameData`), and each frame's minimum
as the search decides it (:class:`Minimum`), which the report is taken at."""

from __future__ import annotations

import equinox as eqx
import jax
import numpy as np
from jaxtyping import Array

from . import adjustment as adj

__all__ = ["Shared", "FrameData", "Minimum", "points_of"]


class Shared(eqx.Module):
    """Arrays shared by every frame: the camera constants and the targets (when shared)."""

    k: adj.Constants
    dist: Array
    K: Array
    points: Array | None
    """``(n, 3)`` the targets, or ``None`` when they are per frame (:attr:`FrameData.points`)."""
    sigma_px: Array | None


class FrameData(eqx.Module):
    """One video's per-frame inputs (leading axis: frames); a kernel sees one frame of them."""

    points: Array | None
    """``(F, n, 3)`` targets per frame; ``None`` when shared (:attr:`Shared.points`)."""
    pixels: Array
    """``(F, n, 2)`` OpenCV pixels, 0 where not seen."""
    obs: Array
    """``(F, n, 2)`` photogrammetric image coordinates: relative to the principal point, y up."""
    weights: Array
    """``(F, n)`` 1 seen, 0 not."""
    R_init: Array | None = None
    """``(F, 3, 3)`` the user's starts (``init=``), else ``None``."""
    t_init: Array | None = None


def points_of(shared: Shared, fd: FrameData):
    """The targets of a frame (or of the frames), shared or per frame."""
    return shared.points if fd.points is None else fd.points


class Minimum(eqx.Module):
    """Per frame, the minimum the search decides on: the decisions of the whole-video solve
    (:func:`jaxresect._runtime.decisions.decide`), the report is computed there."""

    R: Array
    """``(F, 3, 3)`` object -> camera rotation at the minimum."""
    t: Array
    """``(F, 3)``."""
    interior: Array
    """``(F, 3)`` corrections to ``f, x0, y0`` (px; zero unless the interior is free)."""
    status: Array
    """``(F,)`` the search's :class:`~jaxresect.status.Status`."""
    steps: Array
    """``(F,)`` Levenberg-Marquardt evaluations spent."""
    planar: Array
    """``(F,)`` the targets were handled as a plane."""
    outliers: Array
    """``(F, n)`` flagged by the robust loss (and left out of :attr:`weights_fit`)."""
    weights_fit: Array
    """``(F, n)`` the weights of the final, plain adjustment."""
    starts: Array
    """``(F,)`` starts refined."""

    @classmethod
    def like(cls, F: int, n: int) -> Minimum:
        """The shapes and dtypes of the decisions for ``F`` frames of ``n`` targets."""
        def s(*shape, dtype=np.float64):
            return jax.ShapeDtypeStruct((F,) + shape, dtype)
        i32 = np.int32
        return cls(R=s(3, 3), t=s(3), interior=s(3), status=s(dtype=i32), steps=s(dtype=i32),
                   planar=s(dtype=bool), outliers=s(n, dtype=bool), weights_fit=s(n),
                   starts=s(dtype=i32))
