"""A rig of cameras: each camera's intrinsics and its fixed pose relative to camera 0.

OpenCV's stereo convention (``cv2.stereoCalibrate``): a point ``X_0`` in camera 0's frame is
``X_i = R_i X_0 + T_i`` in camera ``i``'s; camera 0 is the rig frame (``R_0 = I, T_0 = 0``).
A structure pose ``(R, t)`` relative to the rig (object -> camera 0) is then camera ``i``'s
pose ``(R_i R, R_i t + T_i)``.

The rig file is OpenCV FileStorage (``.yml``, ``.yaml``, ``.xml``), readable by OpenCV code:

* ``n_cameras``; per camera ``i``: ``camera_matrix_<i>``, ``distortion_coefficients_<i>``,
  ``image_width_<i>``, ``image_height_<i>``;
* for ``i >= 1``: ``R_<i>`` (3x3), ``T_<i>`` (3x1, metres) and, when known, their standard
  deviations ``rvec_std_<i>`` (3x1, radians: the rotation as ``R_i = exp(e) R_i^``) and
  ``T_std_<i>`` (3x1, metres);
* for two cameras also ``R``, ``T``, ``E``, ``F`` exactly as ``cv2.stereoCalibrate`` returns
  them (``E = [T]x R``, ``F = K_1^-T E K_0^-1``).

>>> rig = jr.Rig.from_cameras([cam0, cam1], R=[R1], T=[T1])
>>> rig.save("rig.yml"); rig = jr.Rig.load("rig.yml")
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import cv2
import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .camera import Camera, _fs_matrix
from .io.fs import atomic_write
from .rotations import so3_exp

__all__ = ["Rig", "MAX_CAMERAS", "camera_views"]

MAX_CAMERAS = 8


class Rig(eqx.Module):
    """N cameras (2 to 8) with their poses relative to camera 0.

    Attributes:
        cameras: the cameras' intrinsics, rig order.
        rvec: ``(N, 3)`` the rotations ``R_i = exp([rvec_i]x)`` (``rvec_0 = 0``).
        T: ``(N, 3)`` the translations (m; ``T_0 = 0``).
        rvec_std, T_std: ``(N, 3)`` their standard deviations when known (calibration), else
            ``None``.

    Every array may be traced: results of :func:`jaxresect.resect_rig` are differentiable
    with respect to each camera's intrinsics and to ``rvec`` and ``T``.
    """

    cameras: tuple[Camera, ...]
    rvec: Float[Array, "N 3"]
    T: Float[Array, "N 3"]
    rvec_std: Float[Array, "N 3"] | None = None
    T_std: Float[Array, "N 3"] | None = None

    def __check_init__(self):
        n = len(self.cameras)
        if not 2 <= n <= MAX_CAMERAS:
            raise ValueError(f"a rig has 2 to {MAX_CAMERAS} cameras, got {n}")
        for name in ("rvec", "T"):
            if tuple(np.shape(getattr(self, name))) != (n, 3):
                raise ValueError(f"argument {name!r}: expected shape ({n}, 3) for {n} cameras, "
                                 f"got {tuple(np.shape(getattr(self, name)))}")

    @classmethod
    def from_cameras(cls, cameras: Sequence[Camera], R=None, T=None, *, rvec=None) -> Rig:
        """A rig from N cameras and the N-1 poses of cameras 1.. relative to camera 0: ``R``
        (3x3 each) or ``rvec`` (3 each), and ``T`` (m)."""
        cameras = tuple(cameras)
        for i, c in enumerate(cameras):
            if not isinstance(c, Camera):
                raise ValueError(f"argument 'cameras': item {i} is {type(c).__name__}, expected "
                                 f"jaxresect.Camera")
        m = len(cameras) - 1
        if (R is None) == (rvec is None):
            raise ValueError("give the extrinsics of cameras 1.. as 'R' or as 'rvec'")
        if rvec is None:
            R = np.asarray(R, float)
            if R.shape != (m, 3, 3):
                raise ValueError(f"argument 'R': expected shape ({m}, 3, 3), got {R.shape}")
            rvec = np.stack([cv2.Rodrigues(_orthonormal(r, "R"))[0].ravel() for r in R]) \
                if m else np.zeros((0, 3))
        rv = jnp.asarray(rvec, float).reshape(m, 3)
        Tv = jnp.asarray(T, float)
        if Tv.shape != (m, 3):
            raise ValueError(f"argument 'T': expected shape ({m}, 3), got {Tv.shape}")
        z = jnp.zeros((1, 3))
        return cls(cameras=cameras, rvec=jnp.concatenate([z, rv]), T=jnp.concatenate([z, Tv]))

    @property
    def n(self) -> int:
        return len(self.cameras)

    @property
    def R(self) -> Float[Array, "N 3 3"]:
        """``(N, 3, 3)`` the rotations of camera 0's frame into each camera's."""
        return so3_exp(self.rvec)

    def camera_poses(self, R, t):
        """Each camera's pose ``(R_i R, R_i t + T_i)`` of a structure pose ``(R, t)`` relative
        to the rig: ``(N, 3, 3)``, ``(N, 3)``."""
        Ri = self.R
        return Ri @ R, jnp.einsum("nij,j->ni", Ri, t) + self.T

    def baseline(self, i: int = 1) -> float:
        """Distance between camera 0's and camera ``i``'s centres (m)."""
        return float(np.linalg.norm(np.asarray(self.T[i])))

    def __repr__(self) -> str:
        base = ", ".join(f"{self.baseline(i):.3g} m" for i in range(1, self.n))
        return f"Rig({self.n} cameras, baselines {base})"

    # ------------------------------------------------------------------ files
    @classmethod
    def load(cls, path: str | os.PathLike) -> Rig:
        """Read a rig file (module docstring); ``ValueError`` naming the file and field."""
        path = Path(path)
        if not path.exists():
            raise ValueError(f"{path}: rig file not found")
        if path.suffix.lower() not in (".yml", ".yaml", ".xml"):
            raise ValueError(f"{path}: a rig file is OpenCV FileStorage (.yml, .yaml or .xml)")
        try:
            fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
        except (cv2.error, SystemError):
            raise ValueError(f"{path}: not a readable OpenCV FileStorage file") from None
        if not fs.isOpened() or not fs.root().isMap():
            raise ValueError(f"{path}: not a readable OpenCV FileStorage file")
        try:
            node = fs.getNode("n_cameras")
            if node.empty() or not (node.isInt() or node.isReal()):
                raise ValueError(f"{path}: missing field 'n_cameras' (a rig file)")
            n = int(node.real())
            if not 2 <= n <= MAX_CAMERAS:
                raise ValueError(f"{path}: field 'n_cameras' is {n}; a rig has 2 to "
                                 f"{MAX_CAMERAS} cameras")
            cameras, rv, T, rs, ts = [], [np.zeros(3)], [np.zeros(3)], [np.zeros(3)], \
                [np.zeros(3)]
            for i in range(n):
                K = _fs_matrix(path, f"camera_matrix_{i}", fs.getNode(f"camera_matrix_{i}"))
                d = _fs_matrix(path, f"distortion_coefficients_{i}",
                               fs.getNode(f"distortion_coefficients_{i}"))
                w, h = fs.getNode(f"image_width_{i}"), fs.getNode(f"image_height_{i}")
                size = None if w.empty() or h.empty() else (int(w.real()), int(h.real()))
                if K.size != 9:
                    raise ValueError(f"{path}: field 'camera_matrix_{i}' must be 3x3")
                try:
                    cameras.append(Camera.from_opencv(K.reshape(3, 3), d.ravel(), size))
                except ValueError as exc:
                    raise ValueError(f"{path}: camera {i}: {exc}") from None
                if i == 0:
                    continue
                R = _fs_matrix(path, f"R_{i}", fs.getNode(f"R_{i}"))
                t = _fs_matrix(path, f"T_{i}", fs.getNode(f"T_{i}"))
                if R.size != 9 or t.size != 3:
                    raise ValueError(f"{path}: fields 'R_{i}' (3x3) and 'T_{i}' (3x1) expected")
                try:
                    R = _orthonormal(R.reshape(3, 3), f"R_{i}")
                except ValueError as exc:
                    raise ValueError(f"{path}: {exc}") from None
                rv.append(cv2.Rodrigues(R)[0].ravel())
                T.append(t.ravel())
                for name, out in ((f"rvec_std_{i}", rs), (f"T_std_{i}", ts)):
                    s = fs.getNode(name)
                    out.append(None if s.empty() else _fs_matrix(path, name, s).ravel())
        finally:
            fs.release()
        for name, vals in (("R", rv), ("T", T)):
            if not np.all(np.isfinite(np.stack(vals))):
                raise ValueError(f"{path}: non-finite values in the fields '{name}_<i>'")
        known = all(s is not None for s in rs[1:] + ts[1:])
        return cls(cameras=tuple(cameras), rvec=jnp.asarray(np.stack(rv)),
                   T=jnp.asarray(np.stack(T)),
                   rvec_std=jnp.asarray(np.stack(rs)) if known else None,
                   T_std=jnp.asarray(np.stack(ts)) if known else None)

    def save(self, path: str | os.PathLike, **meta) -> Path:
        """Write the rig file (module docstring) atomically; ``meta``: extra scalar fields."""
        path = Path(path)
        if path.suffix.lower() not in (".yml", ".yaml", ".xml"):
            raise ValueError(f"{path}: a rig file is written as OpenCV FileStorage (.yml, .yaml "
                             f"or .xml)")
        Rs = np.asarray(self.R)
        Ts = np.asarray(self.T)

        def write(tmp: Path):
            fs = cv2.FileStorage(str(tmp), cv2.FILE_STORAGE_WRITE)
            fs.write("n_cameras", self.n)
            for i, cam in enumerate(self.cameras):
                if cam.width is not None:
                    fs.write(f"image_width_{i}", int(cam.width))
                    fs.write(f"image_height_{i}", int(cam.height))
                fs.write(f"camera_matrix_{i}", np.asarray(cam.K, np.float64))
                fs.write(f"distortion_coefficients_{i}",
                         np.asarray(cam.dist_opencv(), np.float64).reshape(-1, 1))
            for i in range(1, self.n):
                fs.write(f"R_{i}", Rs[i])
                fs.write(f"T_{i}", Ts[i].reshape(3, 1))
                if self.rvec_std is not None:
                    fs.write(f"rvec_std_{i}", np.asarray(self.rvec_std[i], float).reshape(3, 1))
                    fs.write(f"T_std_{i}", np.asarray(self.T_std[i], float).reshape(3, 1))
            if self.n == 2:
                E, F = essential_fundamental(Rs[1], Ts[1], np.asarray(self.cameras[0].K),
                                             np.asarray(self.cameras[1].K))
                fs.write("R", Rs[1])
                fs.write("T", Ts[1].reshape(3, 1))
                fs.write("E", E)
                fs.write("F", F)
            for key, value in meta.items():
                fs.write(key, value)
            fs.release()

        return atomic_write(path, write)


def camera_views(rig, image_points) -> list:
    """``image_points`` as one array per camera of ``rig`` (rig order), checked: a rig, and as
    many arrays as it has cameras (one-line ``ValueError`` naming the argument)."""
    if not isinstance(rig, Rig):
        raise ValueError(f"argument 'rig': expected jaxresect.Rig, got {type(rig).__name__}")
    try:
        views = list(image_points)
    except TypeError:
        raise ValueError("argument 'image_points': expected one (F, n, 2) array per camera") \
            from None
    if len(views) != rig.n:
        raise ValueError(f"argument 'image_points': {len(views)} arrays for a rig of {rig.n} "
                         f"cameras (one per camera, rig order)")
    return views


def essential_fundamental(R, T, K0, K1):
    """``E = [T]x R`` and ``F = K_1^-T E K_0^-1``, scaled as ``cv2.stereoCalibrate`` returns
    ``F`` (``F[2, 2] = 1`` when it is not zero)."""
    T = np.asarray(T, float).ravel()
    Tx = np.array([[0.0, -T[2], T[1]], [T[2], 0.0, -T[0]], [-T[1], T[0], 0.0]])
    E = Tx @ np.asarray(R, float)
    F = np.linalg.inv(K1).T @ E @ np.linalg.inv(K0)
    if abs(F[2, 2]) > 1e-300:
        F = F / F[2, 2]
    return E, F


def _orthonormal(R, name: str):
    R = np.asarray(R, float)
    if not np.all(np.isfinite(R)) or np.abs(R @ R.T - np.eye(3)).max() > 1e-6 or \
            np.linalg.det(R) < 0:
        raise ValueError(f"field {name!r}: not a rotation matrix")
    return R
