"""A video's observations checked once, for every solve that takes them (``jr.resect``,
``jr.smooth``): the camera, the targets (shared or per frame), the pixels and the visibility,
each error one line naming the argument."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from .._runtime.decisions import all_known
from .._runtime.validate import check_resect_inputs

__all__ = ["CheckedObservations", "check_observations"]


class CheckedObservations:
    """The checked observations of ``F`` frames of ``n`` targets, as NumPy arrays when every
    input is concrete (a long video stays on the host until its blocks go to the devices), as
    JAX arrays when any is traced (``jit``/``grad``/``vmap``).

    Attributes:
        points: ``(n, 3)`` or ``(F, n, 3)`` target coordinates (m).
        pixels: ``(F, n, 2)`` pixels (NaN where not seen).
        visible: ``(F, n)`` boolean: finite pixels, and ``visible`` where given.
        traced: whether any input is traced.
    """

    def __init__(self, points, pixels, visible, traced: bool):
        self.points, self.pixels, self.visible, self.traced = points, pixels, visible, traced

    @property
    def frames(self) -> int:
        return self.pixels.shape[0]

    @property
    def xp(self):
        """The array module of the arrays: ``jax.numpy`` when traced, else NumPy."""
        return jnp if self.traced else np


def check_observations(camera, object_points, image_points, visible=None, *, sigma_px=None,
                       also=(), one_frame: bool = True, min_frames: int = 1
                       ) -> CheckedObservations:
    """``object_points``, ``image_points``, ``visible`` and ``sigma_px`` checked, each alone
    (:func:`~jaxresect._runtime.validate.check_resect_inputs`: real, finite, at least 4 targets) and
    against each other.

    ``one_frame``: an ``(n, 2)`` ``image_points`` is one frame; ``min_frames``: the fewest
    frames the solve needs; ``also``: further inputs whose tracing makes the whole traced.
    Raises ``ValueError`` naming the argument, its expected shape and what was given.
    """
    # each array alone: shapes, real finite numbers (NaN pixels allowed), n >= 4, and the same n
    check_resect_inputs(camera, object_points, image_points, sigma_px=sigma_px)
    traced = not all_known((object_points, image_points, camera, visible, sigma_px, *also))
    xp = jnp if traced else np
    X = xp.asarray(object_points, dtype=float)
    x = xp.asarray(image_points, dtype=float)
    if x.ndim == 2 and one_frame:
        x = x[None]
    if x.ndim != 3 or x.shape[-1] != 2:
        shapes = "(F, n, 2) or (n, 2)" if one_frame else "(F, n, 2)"
        raise ValueError(f"argument 'image_points': expected shape {shapes}, got {x.shape}")
    F, n = x.shape[:2]
    if X.ndim == 3 and X.shape[0] != F:
        raise ValueError(f"argument 'object_points': shape {X.shape} does not match "
                         f"image_points {x.shape} (expected ({n}, 3) or ({F}, {n}, 3))")
    if F < min_frames:
        raise ValueError(f"argument 'image_points': expected at least {min_frames} frames, "
                         f"got {F}")
    vis = xp.all(xp.isfinite(x), -1)
    if visible is not None:
        v = xp.asarray(visible)
        if v.dtype != bool or v.shape not in ((F, n), (n,)):
            raise ValueError(f"argument 'visible': expected a boolean array of shape {(F, n)}")
        vis = vis & xp.broadcast_to(v, (F, n))
    return CheckedObservations(X, x, vis, traced)
