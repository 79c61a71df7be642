"""Scenes: a floating structure with circular targets, textured faces and a camera on shore.

Structure axes (docs/conventions.md's recommendation): x forward (surge), y to port (sway), z up
(heave), metres; the default structure's origin is the centre of its waterplane.  The camera's
pose at rest is the OpenCV object -> camera pose ``X_cam = R(rvec) X + tvec``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import cv2
import numpy as np

from ..camera import Camera
from . import textures

__all__ = ["Face", "Scene", "default_scene", "plane_scene", "look_at"]


@dataclass(frozen=True, eq=False)
class Face:
    """A planar textured rectangle ``{origin + a u + b v : a, b in [0, 1]}`` (structure axes, m).

    The face is seen from the side of its normal ``v x u / |v x u|`` only, from where ``u``
    points right and ``v`` down, so the texture appears unmirrored.  Texel ``(i, j)`` of
    ``texture`` ``(h, w, 3)`` (uint8 BGR) covers ``a in [j/w, (j+1)/w]``,
    ``b in [i/h, (i+1)/h]``.
    """

    origin: np.ndarray
    u: np.ndarray
    v: np.ndarray
    texture: np.ndarray
    name: str = ""

    @property
    def normal(self) -> np.ndarray:
        n = np.cross(self.v, self.u)
        return n / np.linalg.norm(n)

    def point(self, a, b) -> np.ndarray:
        """Structure coordinates of face coordinates ``(a, b)`` (broadcasting)."""
        a = np.asarray(a, float)[..., None]
        b = np.asarray(b, float)[..., None]
        return self.origin + a * self.u + b * self.v

    def texel_point(self, xy) -> np.ndarray:
        """Structure coordinates of texel-edge coordinates ``xy (..., 2)`` of the texture."""
        h, w = self.texture.shape[:2]
        xy = np.asarray(xy, float)
        return self.point(xy[..., 0] / w, xy[..., 1] / h)


@dataclass(frozen=True, eq=False)
class Scene:
    """Everything the renderer needs, in structure axes (metres) and the camera's pixels.

    Attributes
    ----------
    camera : the camera (intrinsics, distortion, image size).
    rvec, tvec : (3,) the camera's object -> camera pose with the structure at rest.
    faces : the structure's textured faces (drawn far to near; back faces are skipped).
    target_ids : ids of the circular targets.
    targets : (n, 3) target (circle) centres.
    normals : (n, 3) unit normals of the target planes (towards the side they are seen from).
    radius : (n,) circle radii, metres.
    plate : (n,) half side of the square plate each circle is printed on, metres.
    target_face : (n,) index of the face each target is mounted on (-1: none).
    polarity : ``"light"`` (light circle on a dark plate, like retro-reflective targets) or
        ``"dark"`` (dark circle on a light plate).
    point_ids, points, point_face : other truth points (board corners, natural features) with
        their face index; their projections are ground truth like the targets'.
    reference_point : (3,) the point the truth 6DOF are about (e.g. the centre of gravity).
    sun : (3,) unit vector towards the sun, reference structure axes (Lambert shading).
    background : ``"shore"`` (sky, distant shore and water) or ``"grey"`` (flat).
    """

    camera: Camera
    rvec: np.ndarray
    tvec: np.ndarray
    faces: tuple = ()
    target_ids: tuple = ()
    targets: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    normals: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    radius: np.ndarray = field(default_factory=lambda: np.zeros(0))
    plate: np.ndarray = field(default_factory=lambda: np.zeros(0))
    target_face: np.ndarray = field(default_factory=lambda: np.zeros(0, int))
    polarity: str = "light"
    point_ids: tuple = ()
    points: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    point_face: np.ndarray = field(default_factory=lambda: np.zeros(0, int))
    reference_point: np.ndarray = field(default_factory=lambda: np.zeros(3))
    sun: np.ndarray = field(default_factory=lambda: np.array([0.3, 0.45, 0.84]))
    background: str = "shore"

    def __post_init__(self):
        n = len(self.target_ids)
        for name, shape in (("targets", (n, 3)), ("normals", (n, 3)), ("radius", (n,)),
                            ("plate", (n,)), ("target_face", (n,))):
            if np.shape(getattr(self, name)) != shape:
                raise ValueError(f"Scene: {name!r} has shape {np.shape(getattr(self, name))}, "
                                 f"expected {shape} for {n} targets")
        m = len(self.point_ids)
        if np.shape(self.points) != (m, 3) or np.shape(self.point_face) != (m,):
            raise ValueError(f"Scene: 'points' and 'point_face' must have {m} rows")
        if len(set(self.target_ids) | set(self.point_ids)) != n + m:
            raise ValueError("Scene: target and point ids must be unique")
        if self.polarity not in ("light", "dark"):
            raise ValueError(f"Scene: polarity must be 'light' or 'dark', got {self.polarity!r}")
        if self.camera.width is None:
            raise ValueError("Scene: the camera needs an image size (width, height)")

    @property
    def all_ids(self) -> tuple:
        """Target ids then point ids (the column order of the truth observations)."""
        return tuple(self.target_ids) + tuple(self.point_ids)

    @property
    def all_points(self) -> np.ndarray:
        """``(n + m, 3)``: target centres then other truth points."""
        return np.concatenate([np.asarray(self.targets, float).reshape(-1, 3),
                               np.asarray(self.points, float).reshape(-1, 3)])

    def with_reference_point(self, point) -> Scene:
        """The same scene, reporting 6DOF about ``point`` (3,) metres."""
        p = np.asarray(point, float).ravel()
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise ValueError(f"argument 'point': expected three finite numbers, got {point!r}")
        return dataclasses.replace(self, reference_point=p)


def look_at(eye, target, up=(0.0, 0.0, 1.0)) -> tuple[np.ndarray, np.ndarray]:
    """OpenCV object -> camera pose ``(rvec, tvec)`` of a camera at ``eye`` looking at
    ``target`` (structure axes) with ``up`` pointing up in the image (camera x right, y down)."""
    eye, target, up = (np.asarray(v, float) for v in (eye, target, up))
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-9:
        raise ValueError("look_at: the viewing direction is parallel to 'up'")
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z])
    return cv2.Rodrigues(R)[0].ravel(), -R @ eye


def _box_faces(x0, x1, y0, y1, z0, z1, textures_by_name: dict, px_per_m: float, name: str):
    """Outward faces of an axis-aligned box; texture per face from ``textures_by_name``."""
    P = np.array
    spec = {  # origin, u, v  with v x u outward
        "port": (P([x1, y1, z1]), P([x0 - x1, 0, 0]), P([0, 0, z0 - z1])),
        "starboard": (P([x0, y0, z1]), P([x1 - x0, 0, 0]), P([0, 0, z0 - z1])),
        "bow": (P([x1, y0, z1]), P([0, y1 - y0, 0]), P([0, 0, z0 - z1])),
        "stern": (P([x0, y1, z1]), P([0, y0 - y1, 0]), P([0, 0, z0 - z1])),
        "top": (P([x0, y1, z1]), P([x1 - x0, 0, 0]), P([0, y0 - y1, 0])),
    }
    faces = []
    for side, (o, u, v) in spec.items():
        make = textures_by_name.get(side)
        if make is None:
            continue
        w = max(8, int(round(np.linalg.norm(u) * px_per_m)))
        h = max(8, int(round(np.linalg.norm(v) * px_per_m)))
        faces.append(Face(o.astype(float), u.astype(float), v.astype(float), make(h, w),
                          f"{name}_{side}"))
    return faces


def default_scene(width: int = 1280, height: int = 720, *, target_diameter: float = 0.09,
                  polarity: str = "light", seed: int = 0) -> Scene:
    """The embedded demo scene: a 5 m x 4 m pontoon with a deckhouse, 14 circular targets on
    four faces (non-coplanar, seen at 46-66 degrees from their normals), seen from the shore
    ~8.5 m away by a 1280x720, f = 1400 px camera with realistic distortion.

    ``width``/``height`` scale the camera (focal length and principal point with the width); the
    targets are scaled with it so that they keep their size in pixels (about 13-20 px across at
    1280x720), which keeps small test renders representative -- except for the perspective bias
    (:mod:`.geometry`), which is ``r_px R / Z`` and so grows as ``1280 / width``.
    Deterministic.

    Parameters
    ----------
    width, height : image size, pixels.
    target_diameter : circle diameter in metres *at 1280 px width* (plates are 3x as wide).
    polarity : ``"light"`` (white circles on black plates) or ``"dark"``.
    seed : seed of the procedural textures.
    """
    if width < 64 or height < 48:
        raise ValueError(f"default_scene: image {width}x{height} is too small (min 64x48)")
    s = width / 1280.0
    camera = Camera(1400.0 * s, 1400.28 * s, 643.1 * s, 356.4 * height / 720.0,
                    [-0.11, 0.085, 0.0004, -0.0006, -0.02], width, height)
    rvec, tvec = look_at((6.0, 6.0, 2.9), (0.2, 0.2, 0.6))
    px_per_m = 200.0 * s
    hull = (110, 112, 150)   # BGR: weathered red-brown paint
    house = (205, 210, 212)  # off-white
    deck = (95, 110, 105)

    def paint(colour, k, **kw):
        return lambda h, w: textures.painted_steel(h, w, colour, seed * 100 + k, **kw)

    faces = _box_faces(-2.5, 2.5, -2.0, 2.0, -0.15, 0.55,
                       {"port": paint(hull, 1, bolts=30, seams=1),
                        "bow": paint(hull, 2, bolts=12, seams=1),
                        "top": paint(deck, 3, stains=0.12)}, px_per_m, "hull")
    faces += _box_faces(-1.6, 0.4, -0.9, 0.9, 0.55, 1.75,
                        {"port": paint(house, 4, bolts=10), "bow": paint(house, 5, bolts=6),
                         "top": paint(house, 6)}, px_per_m, "house")
    names = [f.name for f in faces]
    spec = [  # id, face, centre
        ("P1", "hull_port", (-2.05, 2.0, 0.17)), ("P2", "hull_port", (-1.05, 2.0, 0.37)),
        ("P3", "hull_port", (-0.05, 2.0, 0.17)), ("P4", "hull_port", (0.95, 2.0, 0.37)),
        ("P5", "hull_port", (1.95, 2.0, 0.17)),
        ("B1", "hull_bow", (2.5, -1.3, 0.32)), ("B2", "hull_bow", (2.5, -0.1, 0.17)),
        ("B3", "hull_bow", (2.5, 1.2, 0.35)),
        ("H1", "house_port", (-1.3, 0.9, 1.45)), ("H2", "house_port", (-0.65, 0.9, 0.95)),
        ("H3", "house_port", (-0.05, 0.9, 1.5)), ("H4", "house_port", (-1.25, 0.9, 0.85)),
        ("F1", "house_bow", (0.4, -0.45, 1.3)), ("F2", "house_bow", (0.4, 0.45, 0.95)),
    ]
    ids = tuple(t[0] for t in spec)
    face_idx = np.array([names.index(t[1]) for t in spec])
    centres = np.array([t[2] for t in spec], float)
    normals = np.array([faces[i].normal for i in face_idx])
    r = 0.5 * target_diameter / s
    return Scene(camera=camera, rvec=rvec, tvec=tvec, faces=tuple(faces), target_ids=ids,
                 targets=centres, normals=normals, radius=np.full(len(ids), r),
                 plate=np.full(len(ids), 3.0 * r), target_face=face_idx, polarity=polarity,
                 reference_point=np.array([0.0, 0.0, 0.0]), background="shore")


def plane_scene(texture: np.ndarray, size_m: tuple[float, float], camera: Camera, *,
                distance: float = 2.0, tilt_deg: tuple[float, float] = (20.0, -15.0),
                point_ids=(), points_texel=None, background: str = "grey") -> Scene:
    """A single textured plane (a board, a textured panel) facing the camera, for tests.

    The plane is ``size_m = (width, height)`` metres, centred on the structure origin in the
    structure's x-z plane (seen from -y, texture x along +x and y along -z).  The camera looks
    at its centre from ``distance`` metres, turned by ``tilt_deg = (about the vertical, about
    the horizontal)`` degrees from the plane's normal.
    ``points_texel`` ``(m, 2)`` are truth points in the texture's texel-edge coordinates, named
    ``point_ids``.
    """
    wm, hm = size_m
    face = Face(np.array([-wm / 2, 0.0, hm / 2]), np.array([wm, 0.0, 0.0]),
                np.array([0.0, 0.0, -hm]), np.ascontiguousarray(texture), "plane")
    # the face normal is v x u -> -y; the camera looks along +y from the -y side.
    ay, ax = np.deg2rad(tilt_deg)
    eye = distance * np.array([np.sin(ay) * np.cos(ax), -np.cos(ay) * np.cos(ax), np.sin(ax)])
    rvec, tvec = look_at(eye, (0.0, 0.0, 0.0))
    pts = np.zeros((0, 3)) if points_texel is None else face.texel_point(points_texel)
    return Scene(camera=camera, rvec=rvec, tvec=tvec, faces=(face,), point_ids=tuple(point_ids),
                 points=pts.reshape(-1, 3), point_face=np.zeros(len(point_ids), int),
                 background=background, sun=np.array([0.2, 0.9, 0.4]))
