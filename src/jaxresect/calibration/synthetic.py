"""Synthetic board views: a planar board seen from spread poses by a known camera.

The corners are projected with :func:`cv2.projectPoints` (independent of jaxresect's own
projection) and Gaussian noise is added; the tests and benchmarks calibrate from them and
compare with OpenCV and with the truth.  The board is a :class:`Board`, the camera an
:class:`OpenCVCamera` (OpenCV's ``K, dist`` and image size, not a :class:`jaxresect.Camera`:
the truth stays independent of the code it checks).
"""

from __future__ import annotations

import dataclasses
import math

import cv2
import numpy as np

from ..synthetic.textures import chessboard_texture

__all__ = ["Board", "OpenCVCamera", "BoardViews", "board_points", "synthetic_views",
           "render_board", "write_board_video", "DEFAULT_K", "DEFAULT_DIST"]

DEFAULT_K = np.array([[820.0, 0.0, 643.0], [0.0, 815.0, 358.0], [0.0, 0.0, 1.0]])
DEFAULT_DIST = np.array([-0.28, 0.11, 0.0008, -0.0005, -0.02])


@dataclasses.dataclass(frozen=True)
class Board:
    """A chessboard of ``cols x rows`` inner corners, ``square`` metres apart."""

    cols: int = 9
    """Inner corners along a row."""
    rows: int = 6
    """Inner corners along a column."""
    square: float = 0.025
    """Side of a square (m)."""

    def __post_init__(self):
        for name in ("cols", "rows"):
            v = getattr(self, name)
            if not (isinstance(v, (int, np.integer)) and not isinstance(v, bool) and v >= 2):
                raise ValueError(f"argument {name!r}: expected a whole number >= 2, got {v!r}")
        if not (isinstance(self.square, (int, float, np.floating)) and math.isfinite(self.square)
                and self.square > 0):
            raise ValueError(f"argument 'square': expected a positive length (m), got "
                             f"{self.square!r}")

    def points(self) -> np.ndarray:
        """The inner corners (:func:`board_points`), ``(cols * rows, 3)``."""
        return board_points(self.cols, self.rows, self.square)


@dataclasses.dataclass(frozen=True, eq=False)
class OpenCVCamera:
    """A camera as OpenCV describes it: ``K`` ``(3, 3)``, distortion ``dist`` (4, 5, 8, 12 or
    14 coefficients) and ``image_size`` ``(width, height)`` in pixels; kept as float arrays
    and a tuple of two ints."""

    K: np.ndarray = dataclasses.field(default_factory=lambda: DEFAULT_K.copy())
    dist: np.ndarray = dataclasses.field(default_factory=lambda: DEFAULT_DIST.copy())
    image_size: tuple[int, int] = (1280, 720)

    def __post_init__(self):
        K = np.array(self.K, dtype=float)
        if K.shape != (3, 3) or not np.all(np.isfinite(K)):
            raise ValueError(f"argument 'K': expected a finite (3, 3) camera matrix, got shape "
                             f"{K.shape}")
        dist = np.array(self.dist, dtype=float).reshape(-1)
        if dist.size not in (4, 5, 8, 12, 14) or not np.all(np.isfinite(dist)):
            raise ValueError(f"argument 'dist': expected 4, 5, 8, 12 or 14 finite coefficients, "
                             f"got {dist.size}")
        try:
            W, H = (int(v) for v in self.image_size)
        except (TypeError, ValueError):
            raise ValueError(f"argument 'image_size': expected (width, height), got "
                             f"{self.image_size!r}") from None
        if W <= 0 or H <= 0:
            raise ValueError(f"argument 'image_size': expected positive (width, height), got "
                             f"{self.image_size!r}")
        object.__setattr__(self, "K", K)
        object.__setattr__(self, "dist", dist)
        object.__setattr__(self, "image_size", (W, H))


@dataclasses.dataclass(frozen=True)
class BoardViews:
    """Corners of a board in several views, and the truth they were made from."""

    object_points: list[np.ndarray]  # per view (n, 3), board axes, metres
    image_points: list[np.ndarray]  # per view (n, 2), pixels
    image_size: tuple[int, int]  # (width, height)
    K: np.ndarray
    dist: np.ndarray
    rvecs: np.ndarray  # (V, 3)
    tvecs: np.ndarray  # (V, 3)
    noise_px: float


def board_points(cols: int, rows: int, square: float) -> np.ndarray:
    """Inner corners of a ``cols x rows`` chessboard, row-major, z = 0, ``(cols*rows, 3)``."""
    k = np.arange(cols * rows)
    return np.c_[(k % cols) * square, (k // cols) * square, np.zeros(k.size)]


def synthetic_views(rng: np.random.Generator, n_views: int = 20, *, board: Board | None = None,
                    camera: OpenCVCamera | None = None, noise_px: float = 0.3,
                    max_tilt_deg: float = 45.0) -> BoardViews:
    """``n_views`` views of ``board`` (default :class:`Board`: 9 x 6 corners, 25 mm) seen by
    ``camera`` (default :class:`OpenCVCamera`: ``DEFAULT_K``, ``DEFAULT_DIST``, 1280 x 720)
    whose corners all lie inside the image, with Gaussian noise of ``noise_px`` (px) added.

    The board is placed at random distances (filling 25-70 % of the image width), positions
    across the image and tilts up to ``max_tilt_deg``; poses whose corners leave the image
    are drawn again.
    """
    board = Board() if board is None else board
    camera = OpenCVCamera() if camera is None else camera
    K, dist = camera.K, camera.dist
    W, H = camera.image_size
    P = board.points()
    centre = P.mean(0)
    span = np.ptp(P[:, 0])
    objs, imgs, rv, tv = [], [], [], []
    while len(objs) < n_views:
        frac = rng.uniform(0.25, 0.7)
        z = K[0, 0] * span / (frac * W)
        u, v = rng.uniform(0.15 * W, 0.85 * W), rng.uniform(0.15 * H, 0.85 * H)
        c_cam = np.array([(u - K[0, 2]) / K[0, 0] * z, (v - K[1, 2]) / K[1, 1] * z, z])
        axis = rng.normal(size=3)
        axis[2] *= 0.3
        axis /= np.linalg.norm(axis)
        R = cv2.Rodrigues(axis * np.deg2rad(rng.uniform(5.0, max_tilt_deg)))[0]
        R = R @ cv2.Rodrigues(np.array([0.0, 0.0, rng.uniform(-0.4, 0.4)]))[0]
        t = c_cam - R @ centre
        rvec = cv2.Rodrigues(R)[0].ravel()
        uv = cv2.projectPoints(P, rvec, t, K, dist)[0].reshape(-1, 2)
        if not (np.all(uv > 5) and np.all(uv[:, 0] < W - 5) and np.all(uv[:, 1] < H - 5)):
            continue
        if np.any((P @ R.T + t)[:, 2] <= 0):
            continue
        objs.append(P.copy())
        imgs.append(uv + rng.normal(scale=noise_px, size=uv.shape))
        rv.append(rvec)
        tv.append(t)
    return BoardViews(objs, imgs, (int(W), int(H)), K, dist, np.array(rv), np.array(tv),
                      float(noise_px))


_RAYS: dict = {}


def _pixel_rays(K, dist, size):
    """Undistorted normalised coordinates of every pixel centre (cached for the last camera)."""
    key = (K.tobytes(), dist.tobytes(), size)
    if key not in _RAYS:
        W, H = size
        uu, vv = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
        uv = np.stack([uu.ravel(), vv.ravel()], -1).reshape(-1, 1, 2)
        crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 30, 1e-12)
        _RAYS.clear()
        _RAYS[key] = cv2.undistortPoints(uv, K, dist, criteria=crit).reshape(-1, 2)
    return _RAYS[key]


def render_board(board: Board, camera: OpenCVCamera, rvec, tvec, *, square_px: int = 40,
                 blur: float = 0.7, supersample: int = 2) -> np.ndarray:
    """A grey image (``camera.image_size``) of ``board`` seen with pose ``(rvec, tvec)``
    through ``camera``'s ``K, dist``: every pixel's ray (undistorted with
    :func:`cv2.undistortPoints`) is cut with the board plane and the board texture is sampled
    there (bilinear), then blurred by ``blur`` px (Gaussian sigma).

    ``supersample = s`` integrates each pixel over its area, as a sensor does: the image is
    rendered at ``s`` times the resolution (``s * s`` samples per pixel, the texture ``s``
    times finer) and averaged down (``cv2.INTER_AREA``).  Point sampling (``s = 1``) leaves
    0.038 px RMS of aliasing in the detected corners of 640 x 480 views, correlated enough to
    make a calibration's fx sigma about 10 % too small; ``s = 2`` (the default) leaves
    0.016 px, and the sigmas cover (experiments/bench_calibration.py,
    results/calibration.md).
    """
    if not (isinstance(supersample, int) and supersample >= 1):
        raise ValueError(f"argument 'supersample': must be a positive whole number, got "
                         f"{supersample!r}")
    W, H = camera.image_size
    if supersample > 1:
        s = supersample
        K_s = camera.K.copy()
        K_s[:2] *= s
        K_s[:2, 2] += (s - 1) / 2  # pixel (u, v)'s centre is sub-pixel (s u + (s-1)/2, ...)
        fine = dataclasses.replace(camera, K=K_s, image_size=(W * s, H * s))
        big = render_board(board, fine, rvec, tvec, square_px=square_px * s, blur=blur * s,
                           supersample=1)
        return cv2.resize(big, (W, H), interpolation=cv2.INTER_AREA)
    tex, corners = chessboard_texture(board.cols, board.rows, square_px)
    tex = cv2.cvtColor(tex, cv2.COLOR_BGR2GRAY).astype(np.float32)
    xn = _pixel_rays(camera.K, camera.dist, (W, H))
    R = cv2.Rodrigues(np.asarray(rvec, float))[0]
    t = np.asarray(tvec, float)
    rays = np.c_[xn, np.ones(len(xn))]
    # board coordinates X = R^T (s ray - t); Z = 0 -> s = (R^T t)_z / (R^T ray)_z
    Rt_ray = rays @ R
    Rt_t = R.T @ t
    s = Rt_t[2] / Rt_ray[:, 2]
    X = s[:, None] * Rt_ray - Rt_t
    scale = square_px / board.square
    mx = (corners[0, 0] + X[:, 0] * scale - 0.5).reshape(H, W).astype(np.float32)
    my = (corners[0, 1] + X[:, 1] * scale - 0.5).reshape(H, W).astype(np.float32)
    behind = (s <= 0).reshape(H, W)
    mx[behind] = -1e6
    img = cv2.remap(tex, mx, my, cv2.INTER_LINEAR,
                    borderMode=cv2.BORDER_CONSTANT, borderValue=200.0)
    if blur > 0:
        img = cv2.GaussianBlur(img, (0, 0), blur)
    return np.clip(img + 0.5, 0, 255).astype(np.uint8)


def write_board_video(path, n_frames: int = 60, *, board: Board | None = None,
                      camera: OpenCVCamera | None = None, fps: float = 10.0, seed: int = 0,
                      keyframes: int = 6, supersample: int = 2) -> BoardViews:
    """A calibration video: ``board`` (default :class:`Board`) waved in front of ``camera``
    (default :class:`OpenCVCamera`; poses interpolated between ``keyframes`` random views of
    :func:`synthetic_views`), rendered by :func:`render_board` and written with OpenCV (MJPG
    ``.avi``).  Returns the truth, one entry per frame (``image_points`` noise-free).
    ``supersample``: samples per pixel side, as in :func:`render_board`."""
    board = Board() if board is None else board
    camera = OpenCVCamera() if camera is None else camera
    keys = synthetic_views(np.random.default_rng(seed), keyframes, board=board, camera=camera,
                           noise_px=0.0)
    s = np.linspace(0, keyframes - 1, n_frames)
    i0 = np.minimum(s.astype(int), keyframes - 2)
    a = (s - i0)[:, None]
    rv = (1 - a) * keys.rvecs[i0] + a * keys.rvecs[i0 + 1]
    tv = (1 - a) * keys.tvecs[i0] + a * keys.tvecs[i0 + 1]
    P = board.points()
    W, H = camera.image_size
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, (W, H))
    if not writer.isOpened():
        raise ValueError(f"{path}: OpenCV cannot write an MJPG video here")
    imgs = []
    try:
        for r, t in zip(rv, tv):
            img = render_board(board, camera, r, t, supersample=supersample)
            writer.write(cv2.cvtColor(img, cv2.COLOR_GRAY2BGR))
            imgs.append(cv2.projectPoints(P, r, t, camera.K, camera.dist)[0].reshape(-1, 2))
    finally:
        writer.release()
    return BoardViews([P] * n_frames, imgs, (W, H), camera.K, camera.dist, rv, tv, 0.0)
