"""A rig's calibration: every camera's intrinsics and every pose relative to camera 0, by one
joint bundle adjustment of board views.

1. each camera alone (:func:`~.solve.calibrate`): its intrinsics, the views and corners it
   keeps (rejected views and blunders stay out), the board's pose in each of its views;
2. the start of the rig: each camera's pose relative to camera 0 from the views both saw (the
   chordal mean of the rotations, the median of the translations), the board's pose relative
   to the rig from camera 0's view, else from another camera's through its start;
3. one adjustment of everything (OpenCV's model and ``cv2.stereoCalibrate``'s unknowns with
   ``CALIB_USE_INTRINSIC_GUESS``, for N cameras): each camera's intrinsics (the options' free
   set), the extrinsics of cameras 1.., and one board pose per view; a view that one camera
   misses still serves the others' intrinsics.  Its covariance gives the extrinsics' standard
   deviations (the rotation as ``R_i = exp(e) R_i^``).

The answer is eager (NumPy); it is not differentiated (the single camera's
:func:`~.solve.calibrate` is).
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Sequence
from pathlib import Path

import cv2
import jax
import jax.numpy as jnp
import jax.scipy.linalg
import numpy as np

from .._numerics import levenberg_marquardt as _lm
from .._runtime.config import require_x64
from ..camera import N_DIST, Camera, distort
from ..rig import Rig
from ..rotations import so3_exp
from .model import Model
from .options import CalibrationOptions
from .result import Calibration
from .solve import calibrate

__all__ = ["RigCalibration", "calibrate_rig"]


@dataclasses.dataclass(frozen=True)
class RigCalibration:
    """The joint calibration of a rig.

    Attributes:
        rig: the calibrated :class:`~jaxresect.Rig` (with ``rvec_std``, ``T_std``).
        singles: each camera's own :class:`~.result.Calibration` (the start).
        intrinsics_std: per camera, the standard deviations of ``fx fy cx cy k1 k2 p1 p2 k3``
            (zero where fixed), from the joint adjustment.
        rms: RMS of a corner over every camera and view (px); ``camera_rms`` per camera.
        sigma0: a-posteriori standard deviation of unit weight (px).
        seen: ``(V, N)`` which camera's corners of each view the adjustment used.
        view_names: the views' names (camera 0's where it saw the view).
        steps: Levenberg-Marquardt evaluations of the joint adjustment.
        board_rvecs, board_tvecs: ``(V, 3)`` each view's board pose in camera 0's frame from
            the joint adjustment (board -> camera 0, OpenCV form; NaN where no camera saw
            it); ``board_rvec_std``, ``board_tvec_std`` their standard deviations.
    """

    rig: Rig
    singles: tuple[Calibration, ...]
    intrinsics_std: np.ndarray
    rms: float
    camera_rms: np.ndarray
    sigma0: float
    seen: np.ndarray
    view_names: tuple[str, ...]
    steps: int
    board_rvecs: np.ndarray = None
    board_tvecs: np.ndarray = None
    board_rvec_std: np.ndarray = None
    board_tvec_std: np.ndarray = None

    def save(self, path: str | os.PathLike, **meta) -> Path:
        """The rig file (:mod:`jaxresect.rig`) with the calibration's figures as fields."""
        extra = {"avg_reprojection_error": float(self.rms), "sigma0": float(self.sigma0),
                 "nr_of_views": int(len(self.view_names))}
        for i, std in enumerate(self.intrinsics_std):
            extra[f"intrinsics_std_{i}"] = np.asarray(std, float).reshape(-1, 1)
            extra[f"avg_reprojection_error_{i}"] = float(self.camera_rms[i])
        return self.rig.save(path, **extra, **meta)

    def summary(self) -> str:
        deg = np.degrees(np.linalg.norm(np.asarray(self.rig.rvec_std), axis=-1))
        lines = [f"rig of {self.rig.n} cameras from {len(self.view_names)} views: RMS "
                 f"{self.rms:.3f} px, sigma0 {self.sigma0:.3f} px"]
        for i in range(1, self.rig.n):
            T = np.asarray(self.rig.T[i])
            lines.append(f"  camera {i}: baseline {np.linalg.norm(T):.4f} m, T = "
                         f"{np.array2string(T, precision=4)} m +- "
                         f"{np.array2string(np.asarray(self.rig.T_std[i]), precision=2)}, "
                         f"rotation +- {deg[i]:.3g} deg, RMS {self.camera_rms[i]:.3f} px")
        return "\n".join(lines)


def _mean_rotation(Rs) -> np.ndarray:
    U, _, Vt = np.linalg.svd(np.sum(Rs, 0))
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    return U @ D @ Vt


def _rot(rvec) -> np.ndarray:
    return cv2.Rodrigues(np.asarray(rvec, float).reshape(3, 1))[0]


def start_extrinsics(R, t, ok, missing: str):
    """Each camera's pose relative to camera 0, ``([R_i], [T_i])`` (camera 0's first), from
    the camera poses ``R (V, N, 3, 3)``, ``t (V, N, 3)`` of the views (or frames) where
    ``ok (V, N)``: the chordal mean of ``R_vi R_v0^T`` and the median of
    ``t_vi - R_i t_v0`` over the views both cameras have; ``missing`` (formatted with ``i``)
    is the error when they share none."""
    R_ext0, T_ext0 = [np.eye(3)], [np.zeros(3)]
    for i in range(1, R.shape[1]):
        both = np.nonzero(ok[:, 0] & ok[:, i])[0]
        if both.size == 0:
            raise ValueError(missing.format(i=i))
        Ri = _mean_rotation(np.einsum("fij,fkj->fik", R[both, i], R[both, 0]))
        R_ext0.append(Ri)
        T_ext0.append(np.median(t[both, i] - np.einsum("ij,fj->fi", Ri, t[both, 0]), 0))
    return R_ext0, T_ext0


def extrinsic_at(e, variance, R0, T0, length):
    """Camera ``i``'s ``(rvec, T, rvec_std, T_std)`` from its six unknowns ``e`` (the
    rotation as ``exp(e[:3]) R0``, the translation ``T0 + length e[3:]``) and their
    variances."""
    s = np.sqrt(np.clip(variance, 0, None))
    return (cv2.Rodrigues(_rot(e[:3]) @ R0)[0].ravel(), T0 + length * e[3:], s[:3],
            s[3:] * length)


def _pixels(full, R, t, P):
    Xc = P @ R.T + t
    z = Xc[:, 2:3]
    xn = Xc[:, :2] / jnp.where(jnp.abs(z) > 1e-12, z, 1e-12)
    d = full[4:]
    xd = distort(jnp.concatenate([d, jnp.zeros(N_DIST - d.shape[0], d.dtype)]), xn)
    return jnp.stack([full[0] * xd[:, 0] + full[2], full[1] * xd[:, 1] + full[3]], -1)


def _layout(model: Model, N: int, V: int):
    k = len(model.free)
    return k, N * k, N * k + 6 * (N - 1)


def _residuals(model, u, start, P, O, W):
    """``model - observed`` (px) of every camera and view, masked, flat."""
    scales, length, R_ext0, T_ext0, R_v0, t_v0 = start
    N, V = W.shape[:2]
    k, o_ext, o_view = _layout(model, N, V)
    out = []
    for i in range(N):
        full = model.expand(u[i * k:(i + 1) * k], scales[i])
        if i == 0:
            Ri, Ti = jnp.eye(3), jnp.zeros(3)
        else:
            e = u[o_ext + 6 * (i - 1): o_ext + 6 * i]
            Ri, Ti = so3_exp(e[:3]) @ R_ext0[i], T_ext0[i] + length * e[3:]

        def one(v, full=full, Ri=Ri, Ti=Ti, i=i):
            a = jax.lax.dynamic_slice(u, (o_view + 6 * v,), (6,))
            Rv, tv = so3_exp(a[:3]) @ R_v0[v], t_v0[v] + length * a[3:]
            return (_pixels(full, Ri @ Rv, Ri @ tv + Ti, P[i, v]) - O[i, v]) * W[i, v][:, None]

        out.append(jax.vmap(one)(jnp.arange(V)).reshape(-1))
    return jnp.concatenate(out)


class _Dense(_lm.Normal):
    """The normal equations of a system of a hundred unknowns and more: matrix products and
    LAPACK's Cholesky factor (the per-frame loop's written-out algebra is for k <= 9)."""

    @classmethod
    def of(cls, r, JT) -> _Dense:
        return cls(objective=jnp.sum(r * r), N=JT @ JT.T, g=JT @ r)

    def step(self, lam):
        k = self.N.shape[0]
        L = jnp.linalg.cholesky(self.N + lam * jnp.eye(k, dtype=self.N.dtype))
        ok = jnp.all(jnp.isfinite(L))
        L = jnp.where(ok, L, jnp.eye(k, dtype=L.dtype))
        return -jax.scipy.linalg.cho_solve((L, True), self.g), ok


def dense_minimum(residuals, u0, max_steps: int):
    """Levenberg-Marquardt on ``residuals(u)`` (flat) with the dense normal equations of
    :class:`_Dense` (the rig's adjustments, a hundred unknowns and more); returns ``(u, N,
    objective, steps, converged)`` at the minimum."""
    def system(u):
        r, lin = jax.linearize(residuals, u)
        JT = jax.vmap(lin)(jnp.eye(u.shape[0], dtype=u.dtype))
        return _Dense.of(r, JT)

    sol = _lm.levenberg_marquardt(system, u0, tol=1e-6, max_steps=max_steps)
    at = system(sol.y)
    return sol.y, at.N, at.objective, sol.steps, sol.converged


def _adjust(model, u0, start, P, O, W, max_steps):
    def residuals(u):
        return _residuals(model, u, start, P, O, W)

    u, N, objective, steps, converged = dense_minimum(residuals, u0, max_steps)
    return u, N, objective, steps, converged, residuals(u)


_adjust_jit = jax.jit(_adjust, static_argnums=(0, 6))


def calibrate_rig(object_points: Sequence[Sequence], image_points: Sequence[Sequence],
                  image_sizes: Sequence[tuple[int, int]], *,
                  options: CalibrationOptions | None = None,
                  view_names: Sequence[str] | None = None) -> RigCalibration:
    """Calibrate a rig of N cameras from views of one board.

    Args:
        object_points: per camera, per view, the board points ``(n, 3)`` that camera found
            (metres, on ``Z = 0``), or ``None`` where it missed the board.
        image_points: per camera, per view, the corners ``(n, 2)`` (px), or ``None``; the
            views are paired: view ``v`` of every camera is one pose of the board.
        image_sizes: per camera ``(width, height)``.
        options: :class:`~.options.CalibrationOptions` (each camera's free intrinsics, the
            rejection rules of its own calibration, the step budget).
        view_names: names of the views, for messages.

    Returns a :class:`RigCalibration`; ``ValueError`` (one line) for bad input.
    """
    require_x64("jaxresect.calibration.calibrate_rig")
    opts = CalibrationOptions() if options is None else options
    N = len(image_points)
    if len(object_points) != N or len(image_sizes) != N:
        raise ValueError(f"{N} cameras' corners, {len(object_points)} cameras' board points, "
                         f"{len(image_sizes)} image sizes: one of each per camera")
    if not 2 <= N <= 8:
        raise ValueError(f"a rig has 2 to 8 cameras, got {N}")
    V = len(image_points[0])
    if any(len(v) != V for v in image_points) or any(len(v) != V for v in object_points):
        raise ValueError("every camera needs one entry per view (None where it missed the "
                         "board): the views are paired")
    names = [f"view{v}" for v in range(V)] if view_names is None else list(view_names)
    singles, seen = [], np.zeros((V, N), bool)
    poses = np.full((N, V, 6), np.nan)
    Np = max(len(np.reshape(o, (-1, 3))) for cam in object_points for o in cam if o is not None)
    P, O, W = np.zeros((N, V, Np, 3)), np.zeros((N, V, Np, 2)), np.zeros((N, V, Np))
    for i in range(N):
        idx = [v for v in range(V) if image_points[i][v] is not None]
        if len(idx) < 3:
            raise ValueError(f"camera {i}: the board in {len(idx)} views; at least 3 are needed")
        try:
            cal = calibrate([object_points[i][v] for v in idx], [image_points[i][v] for v in idx],
                            image_sizes[i], options=opts, view_names=[names[v] for v in idx])
        except ValueError as exc:
            raise ValueError(f"camera {i}: {exc}") from None
        singles.append(cal)
        blunders = set(cal.blunders)
        for j, v in enumerate(idx):
            if not cal.used[j]:
                continue
            o = np.reshape(np.asarray(object_points[i][v], float), (-1, 3))
            x = np.reshape(np.asarray(image_points[i][v], float), (-1, 2))
            seen[v, i] = True
            P[i, v, :len(o)], O[i, v, :len(x)] = o, x
            W[i, v, :len(o)] = [0.0 if (j, c) in blunders else 1.0 for c in range(len(o))]
            poses[i, v] = np.r_[np.asarray(cal.rvecs[j]).ravel(), np.asarray(cal.tvecs[j]).ravel()]
    # the start: extrinsics from the views camera 0 and camera i both saw
    Rv = np.tile(np.eye(3), (V, N, 1, 1))
    for i, v in zip(*np.nonzero(seen.T)):
        Rv[v, i] = _rot(poses[i, v, :3])
    R_ext0, T_ext0 = start_extrinsics(
        Rv, np.nan_to_num(poses[..., 3:].transpose(1, 0, 2)), seen,
        "camera {i} and camera 0 never saw the board in the same view; pair views that both "
        "see")
    R_v0, t_v0 = np.tile(np.eye(3), (V, 1, 1)), np.zeros((V, 3))
    for v in range(V):
        cams = np.nonzero(seen[v])[0]
        if cams.size == 0:
            continue
        i = int(cams[0])
        Rc, tc = _rot(poses[i, v, :3]), poses[i, v, 3:]
        R_v0[v], t_v0[v] = R_ext0[i].T @ Rc, R_ext0[i].T @ (tc - T_ext0[i])
    model = singles[0].model
    scales = np.array([float(c.camera.fx) for c in singles])
    length = float(max(np.ptp(P[W > 0][:, :2], axis=0).max(), 1e-9))
    u0 = np.concatenate([model.pack(c.values, s) for c, s in zip(singles, scales)]
                        + [np.zeros(6 * (N - 1)), np.zeros(6 * V)])
    start = tuple(jnp.asarray(a) for a in (scales, length, np.stack(R_ext0), np.stack(T_ext0),
                                            R_v0, t_v0))
    u, Nmat, objective, steps, converged, r = jax.tree.map(
        np.asarray, _adjust_jit(model, jnp.asarray(u0), start, jnp.asarray(P), jnp.asarray(O),
                                jnp.asarray(W), int(opts.max_steps)))
    if not (bool(converged) and np.all(np.isfinite(u))):
        raise ValueError(f"the rig's adjustment did not converge in {opts.max_steps} steps "
                         f"(too few views seen by two cameras: show the board to both)")
    # unseen views have no pose: their unknowns are held by a unit diagonal
    k, o_ext, o_view = _layout(model, N, V)
    free = np.ones(len(u), bool)
    for v in range(V):
        if not seen[v].any():
            free[o_view + 6 * v: o_view + 6 * v + 6] = False
    m = int(W.sum())
    dof = 2 * m - int(free.sum())
    sigma0 = float(np.sqrt(objective / max(dof, 1)))
    Nf = Nmat[np.ix_(free, free)]
    cov = np.zeros_like(Nmat)
    cov[np.ix_(free, free)] = np.linalg.inv(Nf) * sigma0 ** 2
    cams, istd = [], []
    rvec, T = [np.zeros(3)], [np.zeros(3)]
    rstd, tstd = [np.zeros(3)], [np.zeros(3)]
    for i in range(N):
        zi = u[i * k:(i + 1) * k]
        full = np.asarray(model.expand(jnp.asarray(zi), scales[i]))
        cz = cov[i * k:(i + 1) * k, i * k:(i + 1) * k]
        istd.append(np.sqrt(np.clip(np.diag(model.full_covariance(cz, scales[i])), 0, None)))
        W_, H_ = image_sizes[i]
        cams.append(Camera(full[0], full[1], full[2], full[3], full[4:], int(W_), int(H_),
                           n_dist=model.n_dist))
        if i == 0:
            continue
        at = slice(o_ext + 6 * (i - 1), o_ext + 6 * i)
        for out, value in zip((rvec, T, rstd, tstd),
                              extrinsic_at(u[at], np.diag(cov)[at], R_ext0[i], T_ext0[i],
                                           length)):
            out.append(value)
    board = np.full((4, V, 3), np.nan)
    for v in range(V):
        if seen[v].any():
            at = slice(o_view + 6 * v, o_view + 6 * v + 6)
            board[:, v] = extrinsic_at(u[at], np.diag(cov)[at], R_v0[v], t_v0[v], length)
    r = r.reshape(N, V, Np, 2)
    sq = np.sum(r ** 2, -1)
    camera_rms = np.sqrt(sq.sum((1, 2)) / np.maximum(W.sum((1, 2)), 1))
    rig = Rig(cameras=tuple(cams), rvec=jnp.asarray(np.stack(rvec)), T=jnp.asarray(np.stack(T)),
              rvec_std=jnp.asarray(np.stack(rstd)), T_std=jnp.asarray(np.stack(tstd)))
    return RigCalibration(rig=rig, singles=tuple(singles), intrinsics_std=np.stack(istd),
                          rms=float(np.sqrt(sq.sum() / max(m, 1))), camera_rms=camera_rms,
                          sigma0=sigma0, seen=seen, view_names=tuple(names), steps=int(steps),
                          board_rvecs=board[0], board_tvecs=board[1], board_rvec_std=board[2],
                          board_tvec_std=board[3])
