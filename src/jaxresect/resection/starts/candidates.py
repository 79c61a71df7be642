"""Closed-form starting poses of one frame for the adjustment (``vmap`` over the frames).

Every frame gets up to two candidate poses, each later refined by Levenberg-Marquardt in the
same batch; the frame keeps its lowest-cost valid solution:

* **non-coplanar targets:** the DLT (:mod:`jaxresect.resection.starts.dlt`, on undistorted
  normalised coordinates) and EPnP (:mod:`jaxresect.resection.starts.epnp`), an independent
  closed form that uses the known interior orientation;
* **coplanar targets:** both IPPE poses of the plane (:mod:`jaxresect.resection.starts.ippe`),
  the two-fold ambiguity of a plane solved exactly;
* **user starts** (``init=``): that pose alone.

Where every closed-form start of a non-coplanar frame fails (few points and much noise), the
whole-video solve falls back on :mod:`jaxresect.resection.starts.rotation_search`, which
needs no closed form.

Each candidate carries its closed-form reprojection cost (normalised image units, squared), so
the solver can skip a second candidate that cannot win.  Never raises: the initialisation's
:class:`~jaxresect.status.Status` is returned per frame.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, Int

from ...camera import undistort
from ...collinearity import normalised_cost
from ...status import Status
from .dlt import (
    COLLINEAR_TOL,
    PLANAR_TOL,
    _point_cloud_shape,
    _pose_from_P_normalised,
    dlt_matrix,
    homography,
)
from .epnp import epnp_pose
from .ippe import ippe_poses

__all__ = ["Candidates", "frame_candidates", "normalised"]


class Candidates(eqx.Module):
    """Starting poses of one frame (leading frame axis when batched)."""

    R1: Float[Array, "3 3"]
    """The best closed-form start (object -> camera, OpenCV)."""
    t1: Float[Array, 3]
    R2: Float[Array, "3 3"]
    """The second start (the other IPPE pose, or EPnP's); ``cost2`` is inf where none."""
    t2: Float[Array, 3]
    cost1: Float[Array, ""]
    """Closed-form reprojection cost of the first start (normalised units, squared)."""
    cost2: Float[Array, ""]
    status: Int[Array, ""]
    """Initialisation status (``OK``, too few points, degenerate, non-finite, no observations)."""
    planar: Bool[Array, ""]


def normalised(dist, K, uv, w, distorted=True):
    """Undistorted normalised image coordinates of the visible pixels (0 where not visible)."""
    uv = jnp.where(w[:, None] > 0, uv, 0.0)
    xn = jnp.stack([(uv[:, 0] - K[0, 2]) / K[0, 0], (uv[:, 1] - K[1, 2]) / K[1, 1]], -1)
    return undistort(dist, xn) if distorted else xn


def _cost(R, t, points, xn, w):
    c = normalised_cost(points @ R.T + t, xn, w)
    ok = jnp.all(jnp.isfinite(R)) & jnp.all(jnp.isfinite(t)) & jnp.isfinite(c)
    return jnp.where(ok, c, jnp.inf)


def frame_candidates(dist, K, points, uv, w, *, planar_tol=PLANAR_TOL, distorted=True,
                     geometry=None, branches="both", init=None) -> Candidates:
    """The candidate starts of one frame.

    ``uv`` pixels, ``w`` 0/1 visibility; ``geometry`` (0 general, 1 planar, 2 degenerate) when
    known beforehand, ``branches`` (``"general"``, ``"planar"``, ``"both"``) which closed forms
    are built (under ``vmap`` both cost time), ``init`` an ``(R, t)`` user start.
    """
    n_vis = jnp.sum(w)
    finite = jnp.all(jnp.isfinite(points)) & jnp.all(
        jnp.isfinite(jnp.where(w[:, None] > 0, uv, 0.0)))
    points = jnp.where(jnp.isfinite(points), points, 0.0)
    xn = normalised(dist, K, uv, w, distorted)
    c, s, Vt = _point_cloud_shape(points, w)
    s1 = jnp.maximum(s[0], 1e-300)
    geo_here = jnp.where(s[1] / s1 < COLLINEAR_TOL, 2, jnp.where(s[2] / s1 < planar_tol, 1, 0))
    geo = geo_here if geometry is None else geometry
    planar = geo == 1
    eye, z1 = jnp.eye(3, dtype=xn.dtype), jnp.array([0.0, 0.0, 1.0], xn.dtype)
    inf = jnp.asarray(jnp.inf, xn.dtype)

    if init is not None:
        R1, t1 = init
        R2, t2, c1, c2 = eye, z1, _cost(R1, t1, points, xn, w), inf
        need = jnp.where(planar, 4, 6)
    else:
        Rg1 = Rg2 = Rp1 = Rp2 = eye
        tg1 = tg2 = tp1 = tp2 = z1
        cg1 = cg2 = cp1 = cp2 = inf
        if branches in ("general", "both"):
            Rg1, tg1 = _pose_from_P_normalised(dlt_matrix(points, xn, w, "normal"))
            Rg2, tg2 = epnp_pose(points, xn, w, shape=(c, s, Vt))
            cg1, cg2 = _cost(Rg1, tg1, points, xn, w), _cost(Rg2, tg2, points, xn, w)
        if branches in ("planar", "both"):
            ab = jnp.stack([(points - c) @ Vt[0], (points - c) @ Vt[1]], -1)
            H = homography(ab, xn, w, "normal")
            Rp1, tp1, Rp2, tp2, cp1, cp2 = ippe_poses(H, ab, xn, w, c, Vt)
            cp1 = jnp.where(jnp.isfinite(cp1), cp1, inf)
            cp2 = jnp.where(jnp.isfinite(cp2), cp2, inf)
        # general: the lower-cost of DLT and EPnP first
        swap = cg2 < cg1
        Rg1, Rg2 = jnp.where(swap, Rg2, Rg1), jnp.where(swap, Rg1, Rg2)
        tg1, tg2 = jnp.where(swap, tg2, tg1), jnp.where(swap, tg1, tg2)
        cg1, cg2 = jnp.minimum(cg1, cg2), jnp.maximum(cg1, cg2)
        pick = lambda a, b: jnp.where(planar, a, b)  # noqa: E731
        R1, t1, R2, t2 = pick(Rp1, Rg1), pick(tp1, tg1), pick(Rp2, Rg2), pick(tp2, tg2)
        c1, c2 = pick(cp1, cg1), pick(cp2, cg2)
        need = jnp.where(planar, 4, 6)

    ok1 = jnp.all(jnp.isfinite(R1)) & jnp.all(jnp.isfinite(t1))
    depth = (points @ R1.T + t1)[:, 2]
    in_front = jnp.sum(jnp.where(w > 0, depth > 0, False)) >= 0.5 * n_vis
    status = jnp.where(
        n_vis == 0, Status.NO_OBSERVATIONS,
        jnp.where(~finite, Status.NONFINITE_INPUT,
                  jnp.where(n_vis < jnp.where(geo == 2, 6, need), Status.TOO_FEW_POINTS,
                            jnp.where(geo == 2, Status.DEGENERATE_GEOMETRY,
                                      jnp.where(~ok1, Status.DEGENERATE_GEOMETRY,
                                                jnp.where(in_front | (c2 < jnp.inf), Status.OK,
                                                          Status.BEHIND_CAMERA))))))
    R1 = jnp.where(ok1, R1, eye)
    t1 = jnp.where(ok1, t1, z1)
    ok2 = jnp.all(jnp.isfinite(R2)) & jnp.all(jnp.isfinite(t2))
    R2 = jnp.where(ok2, R2, eye)
    t2 = jnp.where(ok2, t2, z1)
    c2 = jnp.where(ok2, c2, inf)
    stop = jax.lax.stop_gradient
    return Candidates(R1=stop(R1), t1=stop(t1), R2=stop(R2), t2=stop(t2), cost1=stop(c1),
                      cost2=stop(c2), status=status.astype(jnp.int32), planar=planar)
