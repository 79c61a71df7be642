"""The rig from the video itself: the targets are known in structure coordinates, so each
camera's pose relative to camera 0 is observable from the recording.

1. each camera's own whole-video resection (:func:`jaxresect.resect`) on up to ``max_frames``
   frames that two cameras or more resect, spread evenly over the record;
2. the start: each camera's pose relative to camera 0 from the frames both resected (the
   chordal mean of the rotations, the median of the translations);
3. one adjustment of the constant extrinsics with every chosen frame's structure pose (the
   intrinsics held: they come from each camera's calibration), by the dense
   Levenberg-Marquardt of :mod:`.rig`, its covariance giving the extrinsics' sigmas.

>>> rig = jr.estimate_rig([cam0, cam1], targets, [obs_0, obs_1]).rig
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np

from .._runtime.config import require_x64
from ..camera import Camera
from ..resection.joint import Cameras, project
from ..resection.solve import resect
from ..rig import Rig
from ..rotations import so3_exp, so3_log
from ..status import Status
from .rig import dense_minimum, extrinsic_at, start_extrinsics

__all__ = ["VideoRig", "estimate_rig"]


@dataclasses.dataclass(frozen=True)
class VideoRig:
    """The rig estimated from a recording.

    Attributes:
        rig: the :class:`~jaxresect.Rig` with ``rvec_std`` and ``T_std``.
        frames: the frame indices the adjustment used.
        rms: RMS of a target's residual over every camera and frame used (px).
        sigma0: a-posteriori standard deviation of unit weight (px).
        steps: Levenberg-Marquardt evaluations.
    """

    rig: Rig
    frames: np.ndarray
    rms: float
    sigma0: float
    steps: int


def _residuals(u, start, X, obs, w):
    """``observed - model`` (px) of every camera and chosen frame, masked, flat."""
    cams0, R_ext0, T_ext0, R_f0, t_f0, scale = start
    N = obs.shape[1]
    rv = [jnp.zeros(3)]
    Ts = [jnp.zeros(3)]
    for i in range(1, N):
        e = u[6 * (i - 1): 6 * i]
        Ri = so3_exp(e[:3]) @ R_ext0[i]
        rv.append(so3_log(Ri))
        Ts.append(T_ext0[i] + scale * e[3:])
    cams = Cameras(points=X, fx=cams0.fx, fy=cams0.fy, cx=cams0.cx, cy=cams0.cy,
                   dist=cams0.dist, rvec=jnp.stack(rv), T=jnp.stack(Ts), sigma_px=None)
    base = 6 * (N - 1)

    def one(k):
        a = jax.lax.dynamic_slice(u, (base + 6 * k,), (6,))
        R, t = so3_exp(a[:3]) @ R_f0[k], t_f0[k] + scale * a[3:]
        uv, _ = project(cams, R, t)
        return ((obs[k] - uv) * w[k][..., None]).reshape(-1)

    return jax.vmap(one)(jnp.arange(obs.shape[0])).reshape(-1)


def _adjust(u0, start, X, obs, w, max_steps):
    return dense_minimum(lambda u: _residuals(u, start, X, obs, w), u0, max_steps)


_adjust_jit = jax.jit(_adjust, static_argnums=5)


def estimate_rig(cameras: Sequence[Camera], object_points, image_points, *,
                 max_frames: int = 100, max_steps: int = 100) -> VideoRig:
    """Each camera's pose relative to camera 0 from a recording of targets known in
    structure coordinates.

    Args:
        cameras: the N cameras' intrinsics (rig order; camera 0 is the rig frame).
        object_points: ``(n, 3)`` the targets (m).
        image_points: one ``(F, n, 2)`` array per camera, the frames paired; NaN where not
            seen.
        max_frames: at most this many frames in the adjustment (those two cameras or more
            resect, spread evenly over the record).
        max_steps: Levenberg-Marquardt evaluations, at most.

    Returns a :class:`VideoRig`; ``ValueError`` (one line) when the cameras never resect the
    same frame.
    """
    require_x64("jaxresect.estimate_rig")
    cameras = tuple(cameras)
    N = len(cameras)
    if not 2 <= N <= 8:
        raise ValueError(f"argument 'cameras': a rig has 2 to 8 cameras, got {N}")
    views = list(image_points)
    if len(views) != N:
        raise ValueError(f"argument 'image_points': {len(views)} arrays for {N} cameras")
    X = np.asarray(object_points, float)
    singles = []
    for i, (cam, x) in enumerate(zip(cameras, views)):
        try:
            singles.append(resect(cam, X, x))
        except ValueError as exc:
            raise ValueError(f"camera {i}: {exc}") from None
    ok = np.stack([np.asarray(s.status) == Status.OK for s in singles], 1)    # (F, N)
    R = np.stack([np.asarray(s.R) for s in singles], 1)
    t = np.stack([np.asarray(s.t) for s in singles], 1)
    R_ext0, T_ext0 = start_extrinsics(R, t, ok, "camera {i} and camera 0 never resect the "
                                                "same frame: the rig is not observable from "
                                                "this record")
    shared = np.nonzero(ok.sum(1) >= 2)[0]
    chosen = shared[np.unique(np.linspace(0, shared.size - 1,
                                          min(max_frames, shared.size)).astype(int))]
    R_f0, t_f0 = [], []
    for f in chosen:
        i = int(np.argmax(ok[f]))
        R_f0.append(R_ext0[i].T @ R[f, i])
        t_f0.append(R_ext0[i].T @ (t[f, i] - T_ext0[i]))
    obs = np.stack([np.asarray(v, float)[chosen] for v in views], 1)           # (K, N, n, 2)
    w = np.isfinite(obs[..., 0]).astype(float)
    obs = np.where(w[..., None] > 0, obs, 0.0)
    scale = float(np.median(np.linalg.norm(np.stack(t_f0), axis=-1)))
    cams0 = Cameras.of(Rig.from_cameras(cameras, R=np.stack(R_ext0[1:]),
                                        T=np.stack(T_ext0[1:])), jnp.asarray(X), None)
    start = (cams0, jnp.asarray(np.stack(R_ext0)), jnp.asarray(np.stack(T_ext0)),
             jnp.asarray(np.stack(R_f0)), jnp.asarray(np.stack(t_f0)), scale)
    u0 = np.zeros(6 * (N - 1) + 6 * len(chosen))
    u, Nmat, objective, steps, converged = jax.tree.map(
        np.asarray, _adjust_jit(jnp.asarray(u0), start, jnp.asarray(X), jnp.asarray(obs),
                                jnp.asarray(w), int(max_steps)))
    if not (bool(converged) and np.all(np.isfinite(u))):
        raise ValueError(f"the rig's adjustment did not converge in {max_steps} steps")
    m = int(w.sum())
    dof = 2 * m - len(u)
    sigma0 = float(np.sqrt(objective / max(dof, 1)))
    cov = np.linalg.inv(Nmat) * sigma0 ** 2
    rvec, T, rstd, tstd = [np.zeros(3)], [np.zeros(3)], [np.zeros(3)], [np.zeros(3)]
    for i in range(1, N):
        at = slice(6 * (i - 1), 6 * i)
        for out, value in zip((rvec, T, rstd, tstd),
                              extrinsic_at(u[at], np.diag(cov)[at], R_ext0[i], T_ext0[i],
                                           scale)):
            out.append(value)
    rig = Rig(cameras=cameras, rvec=jnp.asarray(np.stack(rvec)), T=jnp.asarray(np.stack(T)),
              rvec_std=jnp.asarray(np.stack(rstd)), T_std=jnp.asarray(np.stack(tstd)))
    return VideoRig(rig=rig, frames=chosen, rms=float(np.sqrt(objective / max(m, 1))),
                    sigma0=sigma0, steps=int(steps))
