"""Procedural, deterministic textures: painted steel, natural texture, boards and the shore.

Every function returns a ``uint8`` BGR image ``(h, w, 3)`` and depends only on its arguments
(the seed included), so a scene is the same on every machine.

Texture coordinates: texel ``(i, j)`` covers ``a in [j / w, (j + 1) / w]`` and
``b in [i / h, (i + 1) / h]`` of the face it is mapped onto (see :class:`~.scene.Face`); the
board generators return, with the image, the board's special points in these *texel-edge*
coordinates (a corner between texels sits at an integer value).
"""

from __future__ import annotations

import cv2
import numpy as np

from ..tracking.aruco import aruco_dictionary

__all__ = [
    "smooth_noise",
    "painted_steel",
    "natural_texture",
    "chessboard_texture",
    "aruco_texture",
    "charuco_texture",
]


def smooth_noise(rng: np.random.Generator, h: int, w: int, scale: float) -> np.ndarray:
    """Zero-mean, unit-std Gaussian-filtered noise ``(h, w)`` float32 with correlation length
    ``scale`` texels."""
    n = rng.standard_normal((h, w), dtype=np.float32)
    if scale > 0.3:
        n = cv2.GaussianBlur(n, (0, 0), scale, borderType=cv2.BORDER_REFLECT)
    s = float(n.std())
    return n / (s if s > 0 else 1.0)


def painted_steel(h: int, w: int, colour, seed: int, *, stains: float = 0.08,
                  bolts: int = 0, seams: int = 0) -> np.ndarray:
    """Painted steel plate: ``colour`` (BGR 0-255) with stains, optional bolts and weld seams."""
    rng = np.random.default_rng([seed, 11])
    base = np.asarray(colour, dtype=np.float32)[None, None, :]
    shade = 1.0 + stains * smooth_noise(rng, h, w, max(h, w) / 25)
    shade += 0.5 * stains * smooth_noise(rng, h, w, 2.0)
    img = base * shade[..., None]
    for _ in range(seams):
        y = int(rng.uniform(0.1, 0.9) * h)
        cv2.line(img, (0, y), (w - 1, y), tuple(float(c) * 0.7 for c in colour), 1, cv2.LINE_AA)
    for _ in range(bolts):
        x, y = int(rng.uniform(0, w)), int(rng.uniform(0, h))
        r = max(1, int(rng.uniform(1, 2.5)))
        cv2.circle(img, (x, y), r, tuple(float(c) * 0.55 for c in colour), -1, cv2.LINE_AA)
    return np.clip(img + 0.5, 0, 255).astype(np.uint8)


def natural_texture(h: int, w: int, seed: int, *, scale: float = 2.5,
                    colour=(120, 130, 140)) -> np.ndarray:
    """A richly textured surface (blobs, scratches and spots at several scales) on which
    natural features (corners) can be tracked, like the seeds' interest points."""
    rng = np.random.default_rng([seed, 17])
    n = (0.55 * smooth_noise(rng, h, w, scale) + 0.35 * smooth_noise(rng, h, w, 3 * scale)
         + 0.25 * smooth_noise(rng, h, w, 10 * scale))
    img = np.asarray(colour, np.float32)[None, None, :] * (1 + 0.35 * n[..., None])
    for _ in range(int(h * w / (40 * scale) ** 2) + 1):
        p1 = (int(rng.uniform(0, w)), int(rng.uniform(0, h)))
        p2 = (p1[0] + int(rng.normal(0, 8 * scale)), p1[1] + int(rng.normal(0, 8 * scale)))
        cv2.line(img, p1, p2, (40.0, 40.0, 45.0), max(1, int(scale / 2)), cv2.LINE_AA)
    return np.clip(img + 0.5, 0, 255).astype(np.uint8)


def chessboard_texture(cols: int, rows: int, square_px: int, margin_px: int | None = None):
    """A chessboard with ``cols x rows`` *inner* corners (``cv2.findChessboardCornersSB``'s
    pattern size), i.e. ``(cols + 1) x (rows + 1)`` squares, on a white margin.

    Returns ``(image, corners)``: corners ``(rows * cols, 2)`` in texel-edge coordinates,
    row-major (corner ``k`` at row ``k // cols``, column ``k % cols``).
    """
    m = square_px if margin_px is None else margin_px
    w = (cols + 1) * square_px + 2 * m
    h = (rows + 1) * square_px + 2 * m
    img = np.full((h, w), 255, np.uint8)
    for r in range(rows + 1):
        for c in range(cols + 1):
            if (r + c) % 2 == 0:
                y0, x0 = m + r * square_px, m + c * square_px
                img[y0:y0 + square_px, x0:x0 + square_px] = 0
    jj, ii = np.meshgrid(np.arange(cols), np.arange(rows))
    corners = np.stack([m + (jj.ravel() + 1) * square_px, m + (ii.ravel() + 1) * square_px],
                       -1).astype(float)
    return cv2.cvtColor(img, cv2.COLOR_GRAY2BGR), corners


def aruco_texture(dictionary: str, ids, grid: tuple[int, int], marker_px: int,
                  gap_px: int) -> tuple[np.ndarray, dict[int, np.ndarray]]:
    """ArUco markers ``ids`` laid out on a ``grid = (cols, rows)`` with white gaps.

    Returns ``(image, corners)``: ``corners[id]`` is ``(4, 2)`` texel-edge coordinates of the
    marker's outer corners in OpenCV's order (top-left, top-right, bottom-right, bottom-left).
    """
    d = aruco_dictionary(dictionary)
    cols, rows = grid
    ids = list(ids)
    if len(ids) > cols * rows:
        raise ValueError(f"aruco_texture: {len(ids)} markers do not fit a {cols}x{rows} grid")
    w = cols * marker_px + (cols + 1) * gap_px
    h = rows * marker_px + (rows + 1) * gap_px
    img = np.full((h, w), 255, np.uint8)
    corners = {}
    for k, mid in enumerate(ids):
        r, c = divmod(k, cols)
        x0, y0 = gap_px + c * (marker_px + gap_px), gap_px + r * (marker_px + gap_px)
        img[y0:y0 + marker_px, x0:x0 + marker_px] = cv2.aruco.generateImageMarker(
            d, int(mid), marker_px)
        corners[int(mid)] = np.array([[x0, y0], [x0 + marker_px, y0],
                                      [x0 + marker_px, y0 + marker_px], [x0, y0 + marker_px]],
                                     float)
    return cv2.cvtColor(img, cv2.COLOR_GRAY2BGR), corners


def charuco_texture(dictionary: str, squares: tuple[int, int], square_px: int,
                    marker_ratio: float = 0.7, margin_px: int = 0):
    """A ChArUco board of ``squares = (cols, rows)`` squares.

    Returns ``(image, corners, board)``: the ChArUco corners ``(n, 2)`` in texel-edge
    coordinates in the order of their ChArUco ids, and the ``cv2.aruco.CharucoBoard`` (square
    length 1, marker length ``marker_ratio``, in units of a square).
    """
    d = aruco_dictionary(dictionary)
    cols, rows = squares
    board = cv2.aruco.CharucoBoard((cols, rows), 1.0, float(marker_ratio), d)
    img = board.generateImage((cols * square_px, rows * square_px), marginSize=0)
    obj = np.asarray(board.getChessboardCorners(), float)[:, :2] * square_px
    if margin_px:
        img = cv2.copyMakeBorder(img, margin_px, margin_px, margin_px, margin_px,
                                 cv2.BORDER_CONSTANT, value=255)
        obj = obj + margin_px
    return cv2.cvtColor(img, cv2.COLOR_GRAY2BGR), obj, board
