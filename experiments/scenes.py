"""The hard scenes of the resection benchmarks (issue 13): a chessboard video, a narrow 3D
field, few targets.  Each returns ``(camera K, object points (n, 3), rvecs, tvecs, pixels)``
with the truth, drawn from a seeded generator (NumPy + cv2.projectPoints, independent of
jaxresect)."""

from __future__ import annotations

import cv2
import numpy as np


def board_points(cols=9, rows=6, square=0.05):
    """Inner corners of a ``cols x rows`` chessboard in OpenCV's order (row-major), z = 0."""
    g = np.mgrid[0:cols, 0:rows].T.reshape(-1, 2) * square
    return np.c_[g, np.zeros(len(g))]


def _project(X, rv, tv, K):
    return np.stack([cv2.projectPoints(X, r, t, K, None)[0][:, 0] for r, t in zip(rv, tv)])


def chessboard_video(F, noise=0.3, seed=0, cols=9, rows=6, square=0.05, f=1000.0,
                     rows_used=None):
    """A 9x6 board (5 cm squares) held ~1.5 m from a 1280x720 camera (f = 1000 px), moving
    smoothly (tilts up to ~35 deg), ``noise`` px.  ``rows_used`` keeps only the first rows
    (e.g. 2: 18 points, a narrow strip)."""
    rng = np.random.default_rng(seed)
    K = np.array([[f, 0, 640.0], [0, f, 360.0], [0, 0, 1]])
    X = board_points(cols, rows, square)
    X = X - X.mean(0) * np.array([1, 1, 0])
    if rows_used is not None:
        X = X[: cols * rows_used]
    s = np.arange(F) / 30.0
    ph = rng.uniform(0, 2 * np.pi, 6)
    tilt = np.radians(30)
    rv = np.stack([np.pi + tilt * np.sin(0.31 * s + ph[0]),
                   tilt * np.sin(0.23 * s + ph[1]),
                   0.5 * np.sin(0.17 * s + ph[2])], -1)
    # the board faces the camera: rotate pi about x, then tilt
    rv = np.stack([cv2.Rodrigues(cv2.Rodrigues(np.array([r[1], r[2], 0.0]))[0] @
                                 cv2.Rodrigues(np.array([np.pi, 0, 0]) + np.array([r[0] - np.pi,
                                                                                   0, 0]))[0])[0]
                   .ravel() for r in rv])
    tv = np.stack([0.15 * np.sin(0.13 * s + ph[3]), 0.1 * np.sin(0.19 * s + ph[4]),
                   1.5 + 0.3 * np.sin(0.07 * s + ph[5])], -1)
    uv = _project(X, rv, tv, K)
    return K, X, rv, tv, uv + rng.normal(0, noise, uv.shape)


def narrow_field(F, noise=1.0, seed=0, n=12, f=800.0):
    """12 targets in a 2 x 2 x 0.6 m volume seen from 8 m (f = 800 px, 1280x720), small
    random motions of the structure, ``noise`` px: a narrow field of view."""
    rng = np.random.default_rng(seed)
    K = np.array([[f, 0, 640.0], [0, f, 360.0], [0, 0, 1]])
    X = np.c_[rng.uniform(-1, 1, (n, 2)), rng.uniform(-0.3, 0.3, n)]
    base = np.array([0.3, -0.2, 0.1])
    s = np.arange(F) / 30.0
    ph = rng.uniform(0, 2 * np.pi, 6)
    # a moored model in waves: smooth motions of ~5 deg and ~0.2 m
    rv = base + 0.08 * np.sin(np.outer(s, [0.5, 0.37, 0.23]) + ph[:3])
    tv = np.c_[0.2 * np.sin(np.outer(s, [0.41, 0.29]) + ph[3:5]),
               8.0 + 0.3 * np.sin(0.31 * s + ph[5])]
    uv = _project(X, rv, tv, K)
    return K, X, rv, tv, uv + rng.normal(0, noise, uv.shape)


def few_points(F, n=6, noise=1.0, seed=0, f=800.0):
    """``n`` (default 6) well-spread non-coplanar targets at ~5 m (f = 800 px)."""
    rng = np.random.default_rng(seed)
    K = np.array([[f, 0, 320.0], [0, f, 240.0], [0, 0, 1]])
    X = rng.uniform(-1.5, 1.5, (n, 3))
    rv = rng.normal(0, 0.25, (F, 3))
    tv = np.c_[rng.uniform(-0.4, 0.4, (F, 2)), rng.uniform(5, 7, F)]
    uv = _project(X, rv, tv, K)
    return K, X, rv, tv, uv + rng.normal(0, noise, uv.shape)
