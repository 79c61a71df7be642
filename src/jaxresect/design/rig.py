"""Predicted precision with several cameras, and where to put one of them.

The Fisher information of the structure's pose relative to the rig is the sum of every
camera's: ``N = sum_i J_i^T J_i / sigma_px^2`` with ``J_i`` the Jacobian of camera ``i``'s
pixels (OpenCV's model, :func:`jaxresect.resection.joint.project`) with respect to the pose
tangent ``R = exp(eps_r) R^, t = t^ + eps_t`` (camera 0's axes) -- what
:func:`jaxresect.resect_rig`'s ``pose_covariance`` reports at the truth.  Its inverse maps to
the 6DOF as :func:`~.precision.predict` does for one camera.

:func:`place_camera` moves one camera around the structure (the horizontal circle through its
position about a centre, looking at the centre) and finds where the chosen DOF are best
measured: the predicted precision on a grid of azimuths, then Newton steps on the azimuth
(the prediction is differentiable in the rig).

>>> pred = jr.design.predict_rig(rig, targets, R, t, sigma_px=0.3)
>>> best = jr.design.place_camera(rig, 1, targets, R, t, centre=(0.2, 0.2, 0.6))
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array

from ..resection.joint import Cameras, project
from ..rig import Rig
from ..rotations import so3_exp, so3_log
from .precision import pose_jacobians

__all__ = ["RigPrediction", "Placement", "RigMonteCarlo", "predict_rig", "place_camera",
           "monte_carlo_rig"]

DOFS = ("surge", "sway", "heave", "roll", "pitch", "yaw")


class RigPrediction(eqx.Module):
    """Predicted precision for ``P`` poses (leading axis).

    Attributes:
        pose_covariance: ``(P, 6, 6)`` of the pose tangent (camera 0's axes; rad, m).
        motion_covariance: ``(P, 6, 6)`` of surge, sway, heave (m), roll, pitch, yaw (deg)
            relative to the reference pose (exact).
        n_visible: ``(P, N)`` targets each camera sees.
    """

    pose_covariance: Array
    motion_covariance: Array
    n_visible: Array

    @property
    def sigmas(self) -> Array:
        """``(P, 6)`` the 6DOF's standard deviations (m, deg)."""
        return jnp.sqrt(jnp.clip(jnp.diagonal(self.motion_covariance, axis1=-2, axis2=-1), 0.0))


def _seen(cams: Cameras, rig: Rig, R, t, normals):
    """``(N, n)`` which targets each camera sees: in front, inside its image, and (with
    ``normals``) facing it."""
    uv, z = project(cams, R, t)
    ok = z > 1e-6
    for i, cam in enumerate(rig.cameras):
        if cam.width is not None:
            inside = (uv[i, :, 0] >= -0.5) & (uv[i, :, 0] <= cam.width - 0.5) & \
                (uv[i, :, 1] >= -0.5) & (uv[i, :, 1] <= cam.height - 0.5)
            ok = ok.at[i].set(ok[i] & inside)
    if normals is not None:
        Ri = so3_exp(cams.rvec)
        Xc = jnp.einsum("kij,nj->kni", Ri, cams.points @ R.T + t) + cams.T[:, None, :]
        nc = jnp.einsum("kij,nj->kni", Ri @ R, normals)
        ok = ok & (jnp.sum(nc * Xc, -1) < 0)
    return ok


def _one(cams: Cameras, rig: Rig, R, t, sigma_px, R_ref, t_ref, origin, normals):
    seen = jax.lax.stop_gradient(_seen(cams, rig, R, t, normals)).astype(R.dtype)

    def pixels(e):
        uv, _ = project(cams, so3_exp(e[:3]) @ R, t + e[3:])
        return (uv * seen[..., None]).reshape(-1)

    J = jax.jacfwd(pixels)(jnp.zeros(6, R.dtype))
    N = J.T @ J / (jnp.asarray(sigma_px) ** 2)
    C = jnp.linalg.inv(N)
    C = 0.5 * (C + C.T)
    _, Js = pose_jacobians(R, t, R_ref, t_ref, origin)
    M = Js @ C @ Js.T
    return C, 0.5 * (M + M.T), jnp.sum(seen, -1)


def predict_rig(rig: Rig, points, R, t, sigma_px=1.0, *, reference=None, origin=None,
                normals=None) -> RigPrediction:
    """Predicted precision (the Cramér-Rao bound) of the joint solve.

    Args:
        rig: the :class:`~jaxresect.Rig`.
        points: ``(n, 3)`` the targets (m).
        R, t: ``(P, 3, 3)``, ``(P, 3)`` the structure's poses relative to camera 0.
        sigma_px: pixel noise.
        reference: the reference pose ``(R_ref, t_ref)`` of the 6DOF (default: the first).
        origin: the 6DOF's reference point (structure coordinates, m; default 0).
        normals: ``(n, 3)`` the targets' outward normals: a camera sees a target only from
            its side (default: every target in front and in the image).
    """
    R = jnp.asarray(R, float).reshape(-1, 3, 3)
    t = jnp.asarray(t, float).reshape(-1, 3)
    R_ref, t_ref = (R[0], t[0]) if reference is None else \
        (jnp.asarray(reference[0], float), jnp.asarray(reference[1], float))
    p0 = jnp.zeros(3) if origin is None else jnp.asarray(origin, float)
    nrm = None if normals is None else jnp.asarray(normals, float)
    cams = Cameras.of(rig, jnp.asarray(points, float), None)
    C, M, n = jax.vmap(lambda RR, tt: _one(cams, rig, RR, tt, sigma_px, R_ref, t_ref, p0, nrm)
                       )(R, t)
    return RigPrediction(pose_covariance=C, motion_covariance=M, n_visible=n)


class Placement(eqx.Module):
    """Where :func:`place_camera` puts the camera.

    Attributes:
        azimuth_deg: the best azimuth, degrees from the camera's position (positive
            anticlockwise seen from above).
        rig: the rig with the camera there.
        azimuths_deg, scores: the grid searched and its criterion (lower is better).
        sigmas, sigmas_before: ``(6,)`` the mean predicted 6DOF sigmas there and where the
            camera was (m, deg).
    """

    azimuth_deg: float
    rig: Rig
    azimuths_deg: np.ndarray
    scores: np.ndarray
    sigmas: np.ndarray
    sigmas_before: np.ndarray


def _turned(rig: Rig, i: int, R0, t0, centre, angle):
    """Rig with camera ``i``'s centre turned by ``angle`` about the structure's vertical
    through ``centre`` (structure axes at the rest pose ``R0, t0``), looking at ``centre``."""
    Ri, Ti = so3_exp(rig.rvec[i]), rig.T[i]
    # camera i's pose of the structure at rest, its centre in structure axes
    Rc, tc = Ri @ R0, Ri @ t0 + Ti
    eye = -Rc.T @ tc
    c, s = jnp.cos(angle), jnp.sin(angle)
    d = eye - centre
    e = centre + jnp.stack([c * d[0] - s * d[1], s * d[0] + c * d[1], d[2]])
    z = centre - e
    z = z / jnp.linalg.norm(z)
    x = jnp.cross(z, jnp.array([0.0, 0.0, 1.0]))
    x = x / jnp.linalg.norm(x)
    y = jnp.cross(z, x)
    Rn = jnp.stack([x, y, z])
    tn = -Rn @ e
    Rr, Tr = Rn @ R0.T, tn - Rn @ R0.T @ t0
    return Rig(cameras=rig.cameras, rvec=rig.rvec.at[i].set(so3_log(Rr)),
               T=rig.T.at[i].set(Tr))


def place_camera(rig: Rig, i: int, points, R, t, sigma_px=1.0, *, centre,
                 dofs=("heave", "roll"), normals=None, azimuths: int = 72,
                 newton_steps: int = 4) -> Placement:
    """The azimuth of camera ``i`` about ``centre`` (structure coordinates) that minimises the
    sum over ``dofs`` of the log predicted variances, averaged over the poses ``R, t``
    (``R[0], t[0]`` the rest pose the circle is drawn at): a grid of ``azimuths``, then
    ``newton_steps`` Newton steps on the azimuth from the grid's best."""
    R = jnp.asarray(R, float).reshape(-1, 3, 3)
    t = jnp.asarray(t, float).reshape(-1, 3)
    centre = jnp.asarray(centre, float)
    idx = [DOFS.index(d) for d in dofs]
    nrm = None if normals is None else jnp.asarray(normals, float)

    def score(angle):
        moved = _turned(rig, i, R[0], t[0], centre, angle)
        s = predict_rig(moved, points, R, t, sigma_px, normals=nrm).motion_covariance
        var = jnp.diagonal(s, axis1=-2, axis2=-1)[:, idx]
        return jnp.mean(jnp.sum(jnp.log(var), -1))

    grid = np.radians(np.arange(azimuths) * 360.0 / azimuths)
    vals = np.asarray(jax.jit(jax.vmap(score))(jnp.asarray(grid)))
    vals = np.where(np.isfinite(vals), vals, np.inf)
    a = float(grid[int(np.argmin(vals))])
    f, g1, g2 = jax.jit(score), jax.jit(jax.grad(score)), jax.jit(jax.grad(jax.grad(score)))
    step_max = np.radians(360.0 / azimuths)
    for _ in range(newton_steps):
        g, h = float(g1(a)), float(g2(a))
        if not (np.isfinite(g) and np.isfinite(h)) or h <= 0:
            break
        new = a - float(np.clip(g / h, -step_max, step_max))
        if not float(f(new)) < float(f(a)):
            break
        a = new
    best = _turned(rig, i, R[0], t[0], centre, a)
    sig = np.asarray(predict_rig(best, points, R, t, sigma_px, normals=nrm).sigmas).mean(0)
    before = np.asarray(predict_rig(rig, points, R, t, sigma_px, normals=nrm).sigmas).mean(0)
    deg = (np.degrees(a) + 180.0) % 360.0 - 180.0
    return Placement(azimuth_deg=float(deg), rig=best, azimuths_deg=np.degrees(grid),
                     scores=vals, sigmas=sig, sigmas_before=before)


class RigMonteCarlo(eqx.Module):
    """:func:`monte_carlo_rig`'s answer.

    Attributes:
        n_trials, n_valid: frames simulated and solved.
        spread: ``(6,)`` the empirical standard deviation of the 6DOF (m, deg) about the truth.
        predicted: ``(6,)`` :func:`predict_rig`'s sigmas there.
        ratio: ``spread / predicted`` (1 when the prediction holds).
        standard_error: the ratio's standard error from the number of frames
            (``1 / sqrt(2 (n - 1))``).
    """

    n_trials: int
    n_valid: int
    spread: np.ndarray
    predicted: np.ndarray
    ratio: np.ndarray
    standard_error: float


def monte_carlo_rig(rig: Rig, points, R, t, sigma_px: float, n: int, *, normals=None,
                    origin=None, seed: int = 0) -> RigMonteCarlo:
    """The prediction checked: ``n`` frames of the pose ``R, t`` (relative to camera 0),
    each camera's pixels from OpenCV's ``projectPoints`` (independent of jaxresect's model)
    with Gaussian noise, solved by :func:`jaxresect.resect_rig`; the spread of the 6DOF about
    the truth against :func:`predict_rig`'s sigma."""
    import cv2

    from ..resection.joint import resect_rig

    X = np.asarray(points, float)
    R, t = np.asarray(R, float).reshape(3, 3), np.asarray(t, float).reshape(3)
    cams = Cameras.of(rig, jnp.asarray(X), None)
    seen = np.asarray(_seen(cams, rig, jnp.asarray(R), jnp.asarray(t),
                            None if normals is None else jnp.asarray(normals, float)))
    rng = np.random.default_rng(seed)
    Ri, Ti = np.asarray(rig.R), np.asarray(rig.T)
    views = []
    for i, cam in enumerate(rig.cameras):
        Rc, tc = Ri[i] @ R, Ri[i] @ t + Ti[i]
        uv = cv2.projectPoints(X, cv2.Rodrigues(Rc)[0], tc, np.asarray(cam.K),
                               np.asarray(cam.dist_opencv()))[0].reshape(-1, 2)
        x = np.where(seen[i][None, :, None], uv[None] + rng.normal(0, sigma_px, (n,) + uv.shape),
                     np.nan)
        views.append(x)
    truth = (cv2.Rodrigues(R)[0].ravel(), t)
    res = resect_rig(rig, X, views, sigma_px=sigma_px)
    m = res.motion(reference=truth, origin=origin)
    ok = np.asarray(res.status) == 0
    spread = np.asarray(m.values)[ok].std(0, ddof=1)
    pred = np.asarray(predict_rig(rig, X, R[None], t[None], sigma_px, normals=normals,
                                  origin=origin).sigmas[0])
    return RigMonteCarlo(n_trials=n, n_valid=int(ok.sum()), spread=spread, predicted=pred,
                         ratio=spread / pred, standard_error=float(1 / np.sqrt(2 * (ok.sum() - 1))))
