"""The eccentricity of circular targets: an imaged circle's centroid is not its centre's image.

Under perspective a circle images as an ellipse whose centre is not the image of the circle's
centre.  A centroid or ellipse-fit tracker measures the first; the collinearity equations
model the second.  The difference, the *eccentricity* (perspective bias), grows with the
target's imaged radius, its radius over its depth and its tilt (``~ r_px (r / Z) sin(theta)
cos(theta)``): a few hundredths of a pixel for 10-20 px targets, but common to every frame
and so not removed by averaging or smoothing.  On the demo pontoon it is a 0.33 mm floor in
surge and sway (experiments/results/time.md).

:func:`circle_bias` computes it at given poses: each target's circle (centre, plane normal,
radius, from the targets file's optional ``nX,nY,nZ,radius`` columns) is sampled at
``vertices`` points, projected through the camera (distortion included), and the area
centroid of that polygon (shoelace formula) minus the projected centre is the bias.  With
128 vertices the inscribed polygon's centroid is off by ``(2 pi / 128)^2 / 6 = 4e-4`` of the
bias (~1e-5 px).
:func:`correct_eccentricity` removes it: the bias at each valid frame's pose is subtracted
from the observations, and the per-frame adjustment (:func:`jaxresect.resect`) repeated.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from .._runtime import compile as _compile
from .._runtime.decisions import all_known
from ..camera import Camera
from ..io.targets import TargetCircles
from .frames import Frames
from .options import AdjustmentOptions
from .solve import resect

__all__ = ["TargetCircles", "circle_bias", "correct_eccentricity", "EccentricityCorrection"]


def _axes(normals):
    """Two unit vectors spanning each plane (``(n, 3)`` each)."""
    ref = jnp.where(jnp.abs(normals[:, 2:3]) > 0.9, jnp.array([1.0, 0.0, 0.0]),
                    jnp.array([0.0, 0.0, 1.0]))
    e1 = jnp.cross(ref, normals)
    e1 = e1 / jnp.linalg.norm(e1, axis=-1, keepdims=True)
    return e1, jnp.cross(normals, e1)


def _shoelace_centroid(poly):
    """Area centroid of closed polygons ``(..., k, 2)`` (pass them relative to a point inside:
    in absolute pixels the cross terms, ~1e6, cancel to an area of ~1e2)."""
    x, y = poly[..., 0], poly[..., 1]
    xn, yn = jnp.roll(x, -1, -1), jnp.roll(y, -1, -1)
    cross = x * yn - xn * y
    area = 0.5 * jnp.sum(cross, -1)
    cx = jnp.sum((x + xn) * cross, -1) / (6.0 * area)
    cy = jnp.sum((y + yn) * cross, -1) / (6.0 * area)
    return jnp.stack([cx, cy], -1)


def _frame_bias(camera: Camera, R, t, centres, e1, e2, radii, theta):
    ring = (centres[:, None, :] + radii[:, None, None] *
            (jnp.cos(theta)[None, :, None] * e1[:, None, :]
             + jnp.sin(theta)[None, :, None] * e2[:, None, :]))  # (n, m, 3)
    outline = camera.project_camera(ring @ R.T + t)
    centre = camera.project_camera(centres @ R.T + t)
    return _shoelace_centroid(outline - centre[:, None, :])


_bias_frames = _compile.jit(jax.vmap(_frame_bias,
                                     in_axes=(None, 0, 0, None, None, None, None, None)))


def circle_bias(camera: Camera, R, t, centres, circles: TargetCircles, *,
                vertices: int = 128):
    """``(F, n, 2)`` pixels: each circular target's imaged centroid minus the image of its
    centre, at poses ``R (F, 3, 3)``, ``t (F, 3)`` (object -> camera); 0 for targets whose
    circle is not known (module docstring)."""
    known = circles.known
    normals = np.where(known[:, None], np.asarray(circles.normals, float), [0.0, 0.0, 1.0])
    normals = normals / np.linalg.norm(normals, axis=-1, keepdims=True)
    # an unknown circle gets a tiny one (no zero area), then a zero bias
    r = jnp.asarray(np.where(known, np.asarray(circles.radii, float), 1e-6))
    e1, e2 = _axes(jnp.asarray(normals))
    theta = jnp.linspace(0.0, 2 * jnp.pi, int(vertices), endpoint=False)
    C = jnp.asarray(centres, float)
    traced = not all_known((camera, R, t, C))
    xp = jnp if traced else np
    R, t = xp.asarray(R, float), xp.asarray(t, float)
    # the frames layer's chunks (the outlines of a long video would not fit at once), the
    # last one padded with its last pose, so that one shape is compiled
    frames = Frames((R, t), (camera, C, e1, e2, r, theta), traced=traced, chunk=_BLOCK)
    b = frames.apply(_bias_chunk, None, None)
    b = xp.zeros((0, C.shape[0], 2)) if b is None else b     # no frames
    return jnp.where(jnp.asarray(known)[None, :, None], jnp.asarray(b), 0.0)


def _bias_chunk(shared, poses):
    camera, *rest = shared
    R, t = poses
    return _bias_frames(camera, R, t, *rest)


_BLOCK = 256


@dataclasses.dataclass(frozen=True)
class EccentricityCorrection:
    """:func:`correct_eccentricity`'s answer.

    Attributes:
        resection: the per-frame adjustment of the corrected observations.
        image_points: ``(F, n, 2)`` the observations minus the bias (what every later stage
            should be given).
        bias: ``(F, n, 2)`` the bias subtracted (0 where not corrected).
        targets: how many targets' circles were known.
    """

    resection: object
    image_points: np.ndarray
    bias: np.ndarray
    targets: int

    def summary(self) -> dict:
        """What summary.json records (``eccentricity``)."""
        b = np.linalg.norm(self.bias, axis=-1)
        seen = np.isfinite(self.image_points[..., 0]) & (b > 0)
        return {"targets": self.targets,
                "rms_px": float(np.sqrt(np.mean(b[seen] ** 2))) if seen.any() else 0.0,
                "max_px": float(b[seen].max()) if seen.any() else 0.0,
                "model": "area centroid of the imaged circle minus the image of its centre, "
                         "at each frame's pose"}


def correct_eccentricity(camera: Camera, object_points, image_points, resection,
                         circles: TargetCircles, *, sigma_px=None,
                         options: AdjustmentOptions | None = None,
                         progress=None) -> EccentricityCorrection:
    """The observations corrected for the circles' eccentricity, and the per-frame solve
    repeated on them (module docstring).

    ``resection`` is :func:`jaxresect.resect` of ``image_points``; the bias is evaluated at
    its valid frames' poses (other frames are not corrected, so their answer is unchanged).
    One evaluation suffices: the bias changes with the pose far more slowly than the pose
    moves (at the demo's pose errors, by ~1e-6 px).  ``sigma_px``, ``options`` and ``progress``
    go to the repeated :func:`jaxresect.resect`.
    """
    X = jnp.asarray(object_points, float)
    if X.ndim != 2:
        raise ValueError("argument 'object_points': the eccentricity correction needs one "
                         "(n, 3) set of targets")
    xy = jnp.asarray(image_points, float)
    n = X.shape[0]
    if np.shape(circles.normals) != (n, 3) or np.shape(circles.radii) != (n,):
        raise ValueError(f"argument 'circles': expected normals ({n}, 3) and radii ({n},), got "
                         f"{np.shape(circles.normals)} and {np.shape(circles.radii)}")
    known = circles.known
    nrm = np.linalg.norm(np.asarray(circles.normals, float), axis=-1)
    bad = np.flatnonzero(known & ~((nrm > 0) & (np.asarray(circles.radii, float) > 0)))
    if bad.size:
        raise ValueError(f"argument 'circles': target {int(bad[0])} has a zero normal or a "
                         f"radius that is not positive")
    valid = resection.status == 0
    bias = circle_bias(camera, resection.R, resection.t, X, circles)
    # a target seen edge-on (or at zero depth) has no finite centroid: left uncorrected
    bias = jnp.where(valid[:, None, None] & jnp.isfinite(xy) & jnp.isfinite(bias), bias, 0.0)
    corrected = xy - bias
    again = resect(camera, X, corrected, sigma_px=sigma_px, options=options, progress=progress)
    if all_known((corrected, bias)):
        corrected, bias = np.asarray(corrected), np.asarray(bias)
    return EccentricityCorrection(resection=again, image_points=corrected, bias=bias,
                                  targets=int(circles.known.sum()))
