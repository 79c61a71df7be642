"""Projection of a scene through the camera, and the ground truth of what is visible.

Every pixel position here comes from :meth:`jaxresect.camera.Camera.project` (OpenCV's model,
distortion included, pixel origin at the *centre* of the top-left pixel).

Two "centres" of a projected circle are reported, because they differ:

* the **projected centre** -- the image of the 3D circle centre.  This is what resection needs
  and what the ground truth's ``x, y`` are;
* the **area centroid** of the projected outline (an ellipse, slightly warped by distortion).
  A centroid or ellipse-fit tracker measures this one.  Under perspective the two differ by the
  *perspective bias* ``~ r_px (R / Z) sin(theta) cos(theta)`` pixels (``r_px`` the imaged radius,
  ``R / Z`` the circle's radius over its depth, ``theta`` its tilt), a few hundredths of a pixel
  for 10-20 px targets.  The truth records it as ``bias_x, bias_y = centroid - centre``.
"""

from __future__ import annotations

import enum

import cv2
import numpy as np

from .._runtime import compile as _compile
from .scene import Scene

__all__ = ["Visibility", "SceneGeometry", "polygon_centroid", "target_axes"]


class Visibility(enum.IntEnum):
    """Why a target (or truth point) is, or is not, visible in a frame."""

    VISIBLE = 0
    BEHIND = 1      # behind the camera
    OBLIQUE = 2     # seen from behind or too edge-on (its face turns away)
    OUTSIDE = 3     # not entirely inside the image (1 px margin)
    STRUCTURE = 4   # hidden by another face of the structure
    OCCLUDER = 5    # hidden by a passing object


OBLIQUE_COS = 0.25
"""A target is visible only while ``cos(angle between its normal and the line of sight)`` is
above this (about 75.5 degrees); truth points on faces need ``> 0.15``."""

IMAGE_MARGIN = 1.0
"""A target's whole outline must lie at least this many pixels inside the image's edge
(the image spans ``[-0.5, width - 0.5]`` in pixel coordinates)."""


def target_axes(normal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors ``(e1, e2)`` spanning the plane with unit ``normal`` (``(n, 3)``):
    ``e1`` horizontal where possible, ``e2 = normal x e1``."""
    n = np.asarray(normal, float).reshape(-1, 3)
    ref = np.where(np.abs(n[:, 2:3]) > 0.9, np.array([[1.0, 0, 0]]), np.array([[0, 0, 1.0]]))
    e1 = np.cross(ref, n)
    e1 /= np.linalg.norm(e1, axis=-1, keepdims=True)
    e2 = np.cross(n, e1)
    return e1, e2


def polygon_centroid(poly: np.ndarray) -> np.ndarray:
    """Area centroid of closed polygons ``(..., k, 2)`` (shoelace formula) -> ``(..., 2)``."""
    x, y = poly[..., 0], poly[..., 1]
    xn, yn = np.roll(x, -1, -1), np.roll(y, -1, -1)
    cross = x * yn - xn * y
    a = cross.sum(-1) / 2
    cx = ((x + xn) * cross).sum(-1) / (6 * a)
    cy = ((y + yn) * cross).sum(-1) / (6 * a)
    return np.stack([cx, cy], -1)


def rotation(rvec) -> np.ndarray:
    """``R = exp([rvec]x)`` (NumPy, via ``cv2.Rodrigues``, the same map as
    :func:`jaxresect.rotations.so3_exp`)."""
    return cv2.Rodrigues(np.asarray(rvec, float).reshape(3, 1))[0]


@_compile.jit
def _project(camera, pts, rvec, tvec):
    return camera.project(pts, rvec, tvec)


class SceneGeometry:
    """Outlines of a scene's targets, plates and faces, and their projections per pose.

    Parameters
    ----------
    scene : the scene.
    n_outline : vertices of each circle's outline polygon (its chord error is
        ``r_px (1 - cos(pi / n))``, 3e-3 px for a 10 px radius at 128).
    """

    def __init__(self, scene: Scene, n_outline: int = 128, n_edge: int = 8):
        self.scene = scene
        self.n_outline = n_outline
        tg = np.asarray(scene.targets, float).reshape(-1, 3)
        n = tg.shape[0]
        self.n_targets = n
        e1, e2 = target_axes(scene.normals) if n else (np.zeros((0, 3)), np.zeros((0, 3)))
        self.e1, self.e2 = e1, e2
        th = np.linspace(0, 2 * np.pi, n_outline, endpoint=False)
        r = np.asarray(scene.radius, float)[:, None, None]
        self.outline3d = tg[:, None, :] + r * (np.cos(th)[None, :, None] * e1[:, None, :]
                                               + np.sin(th)[None, :, None] * e2[:, None, :])
        s = np.linspace(-1, 1, n_edge, endpoint=False)
        sq = np.concatenate([np.c_[s, -np.ones_like(s)], np.c_[np.ones_like(s), s],
                             np.c_[-s, np.ones_like(s)], np.c_[-np.ones_like(s), -s]])
        h = np.asarray(scene.plate, float)[:, None, None]
        self.plate3d = tg[:, None, :] + h * (sq[None, :, 0:1] * e1[:, None, :]
                                             + sq[None, :, 1:2] * e2[:, None, :])
        self.face3d = []
        t = np.linspace(0, 1, 4 * n_edge, endpoint=False)[:, None]
        for f in scene.faces:
            c = [f.origin, f.origin + f.u, f.origin + f.u + f.v, f.origin + f.v]
            self.face3d.append(np.concatenate([c[i] + t * (c[(i + 1) % 4] - c[i])
                                               for i in range(4)]))
        self._sizes = (self.outline3d.reshape(-1, 3).shape[0], self.plate3d.reshape(-1, 3).shape[0])

    # ------------------------------------------------------------------ projection
    def project(self, pts: np.ndarray, rvec, tvec) -> np.ndarray:
        """``Camera.project`` of ``pts (..., 3)`` -> pixels ``(..., 2)`` (NumPy)."""
        pts = np.asarray(pts, float)
        if pts.size == 0:
            return np.zeros(pts.shape[:-1] + (2,))
        out = _project(self.scene.camera, pts.reshape(-1, 3), np.asarray(rvec, float),
                       np.asarray(tvec, float))
        return np.asarray(out).reshape(pts.shape[:-1] + (2,))

    def project_targets(self, rvec, tvec) -> dict[str, np.ndarray]:
        """Projections of everything target-related for one pose.

        Returns a dict with ``centre (n, 2)``, ``outline (n, k, 2)``, ``plate (n, 4m, 2)``,
        ``centroid (n, 2)`` (area centroid of ``outline``), ``depth (n,)`` (camera z of the
        centre, m), ``cos (n,)`` (cosine between the target normal and the direction to the
        camera), ``radius_px (n,)`` (largest distance from the centroid to the outline).
        """
        n = self.n_targets
        if n == 0:
            z = np.zeros((0, 2))
            return {"centre": z, "outline": np.zeros((0, self.n_outline, 2)),
                    "plate": np.zeros((0, 4, 2)), "centroid": z, "depth": np.zeros(0),
                    "cos": np.zeros(0), "radius_px": np.zeros(0)}
        tg = np.asarray(self.scene.targets, float).reshape(-1, 3)
        allp = np.concatenate([tg, self.outline3d.reshape(-1, 3), self.plate3d.reshape(-1, 3)])
        uv = self.project(allp, rvec, tvec)
        centre = uv[:n]
        outline = uv[n:n + self._sizes[0]].reshape(n, self.n_outline, 2)
        plate = uv[n + self._sizes[0]:].reshape(n, -1, 2)
        R = rotation(rvec)
        Xc = tg @ R.T + np.asarray(tvec, float)
        C = -R.T @ np.asarray(tvec, float)
        view = C - tg
        cos = np.einsum("ij,ij->i", view, np.asarray(self.scene.normals, float).reshape(-1, 3))
        cos = cos / np.maximum(np.linalg.norm(view, axis=-1), 1e-12)
        centroid = polygon_centroid(outline) if n else np.zeros((0, 2))
        rad = np.sqrt(((outline - centroid[:, None]) ** 2).sum(-1)).max(-1) if n else np.zeros(0)
        return {"centre": centre, "outline": outline, "plate": plate, "centroid": centroid,
                "depth": Xc[:, 2], "cos": cos, "radius_px": rad}

    def camera_centre(self, rvec, tvec) -> np.ndarray:
        """Projection centre in structure coordinates, ``-R^T t``."""
        R = rotation(rvec)
        return -R.T @ np.asarray(tvec, float)

    def face_facing(self, rvec, tvec) -> np.ndarray:
        """``(n_faces,)`` cosine between each face's normal and the direction to the camera."""
        C = self.camera_centre(rvec, tvec)
        out = []
        for f in self.scene.faces:
            c = f.origin + 0.5 * (f.u + f.v)
            d = C - c
            out.append(float(f.normal @ d / np.linalg.norm(d)))
        return np.asarray(out)

    def hidden_by_faces(self, rvec, tvec, pts: np.ndarray, own_face: np.ndarray) -> np.ndarray:
        """Whether the segment camera -> point crosses another (front-facing) face.

        ``pts (n, s, 3)`` sample points per item (e.g. centre and outline samples);
        ``own_face (n,)`` the face each item lies on (ignored for it).  Returns ``(n,)`` bool,
        True if any sample is hidden.
        """
        pts = np.asarray(pts, float)
        n = pts.shape[0]
        hidden = np.zeros(n, bool)
        if not self.scene.faces or n == 0:
            return hidden
        C = self.camera_centre(rvec, tvec)
        D = pts - C  # (n, s, 3)
        for k, f in enumerate(self.scene.faces):
            nrm = np.cross(f.u, f.v)
            den = D @ nrm
            with np.errstate(divide="ignore", invalid="ignore"):
                s = ((f.origin - C) @ nrm) / den
            X = C + s[..., None] * D - f.origin
            a = X @ f.u / (f.u @ f.u)
            b = X @ f.v / (f.v @ f.v)
            hit = (s > 1e-6) & (s < 1 - 1e-6) & (a >= 0) & (a <= 1) & (b >= 0) & (b <= 1)
            hit &= (np.asarray(own_face) != k)[:, None]
            hidden |= hit.any(-1)
        return hidden

    def target_visibility(self, proj: dict, rvec, tvec, size: tuple[int, int]) -> np.ndarray:
        """:class:`Visibility` codes ``(n,)`` of the targets for one pose, occluders aside.

        ``proj`` comes from :meth:`project_targets` for the same pose (the outline may be the
        union over a motion-blurred exposure, see :meth:`inside_image`).
        """
        n = self.n_targets
        code = np.zeros(n, int)
        if n == 0:
            return code
        w, h = size
        code[~self.inside_image(proj["outline"], size)] = Visibility.OUTSIDE
        samples = np.concatenate([np.asarray(self.scene.targets, float)[:, None, :],
                                  self.outline3d[:, ::16, :]], 1)
        code[self.hidden_by_faces(rvec, tvec, samples, self.scene.target_face)] = \
            Visibility.STRUCTURE
        code[proj["cos"] < OBLIQUE_COS] = Visibility.OBLIQUE
        code[proj["depth"] <= 0] = Visibility.BEHIND
        return code

    @staticmethod
    def inside_image(outline: np.ndarray, size: tuple[int, int],
                     margin: float = IMAGE_MARGIN) -> np.ndarray:
        """``(n,)``: whether every vertex of ``outline (n, k, 2)`` is at least ``margin`` px
        inside the image ``size = (width, height)``."""
        w, h = size
        lo = -0.5 + margin
        return ((outline[..., 0] >= lo) & (outline[..., 0] <= w - 0.5 - margin)
                & (outline[..., 1] >= lo) & (outline[..., 1] <= h - 0.5 - margin)).all(-1)

    def point_visibility(self, rvec, tvec, size: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
        """Projections ``(m, 2)`` and :class:`Visibility` codes ``(m,)`` of the scene's other
        truth points (board corners, natural features), occluders aside."""
        pts = np.asarray(self.scene.points, float).reshape(-1, 3)
        m = pts.shape[0]
        if m == 0:
            return np.zeros((0, 2)), np.zeros(0, int)
        uv = self.project(pts, rvec, tvec)
        code = np.zeros(m, int)
        code[~self.inside_image(uv[:, None, :], size, margin=3.0)] = Visibility.OUTSIDE
        code[self.hidden_by_faces(rvec, tvec, pts[:, None, :], self.scene.point_face)] = \
            Visibility.STRUCTURE
        facing = self.face_facing(rvec, tvec)
        pf = np.asarray(self.scene.point_face)
        code[(pf >= 0) & (facing[np.maximum(pf, 0)] < 0.15)] = Visibility.OBLIQUE
        R = rotation(rvec)
        code[(pts @ R.T + np.asarray(tvec, float))[:, 2] <= 0] = Visibility.BEHIND
        return uv, code
