"""Board views: corners found in photos or a video, and a well-spread subset of many views.

:func:`detect_views` runs the tracker's board detectors
(:func:`jaxresect.tracking.patterns.parse_pattern`) on every photo (or every ``step``-th video
frame) and pairs each corner with its board point
(:func:`jaxresect.tracking.patterns.board_targets`).

:func:`select_views` picks ``max_views`` of them that together calibrate well.  A video of a
waved board holds hundreds of nearly equal views; what makes the intrinsics well determined is
corners all over the image (the distortion), boards tilted in several directions (the focal
lengths and principal point, Zhang) and a range of distances.  Each view is described by the
centre of its corners in the image, the square root of their area (log), and the tilt of the
board towards the camera's x and y axes (its normal, from a first pose); views are picked
greedily, each time the one that covers most image cells not yet covered plus the one farthest
(in those features) from the views already picked.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

from .._runtime.progress import Progress
from ..tracking.patterns import board_targets, parse_pattern
from ..tracking.video import IMAGE_EXTENSIONS, open_frames

__all__ = ["BoardView", "detect_views", "select_views", "view_features", "coverage_cells"]

GRID = (12, 8)  # image cells for the coverage score (columns, rows)


@dataclasses.dataclass(frozen=True)
class BoardView:
    """One view of the board: a name (file, or ``video#frame``), corner ids, corners (px) and
    the matching board points (metres); ``position``: the photo's place among the photos
    looked at (sorted names), or the video's frame index -- what pairs the views of the
    cameras of a rig."""

    name: str
    ids: tuple[str, ...]
    image_points: np.ndarray
    object_points: np.ndarray
    position: int = -1


def _sources(inputs) -> list[str]:
    if isinstance(inputs, (str, os.PathLike)):
        inputs = [inputs]
    out = [str(p) for p in inputs]
    if not out:
        raise ValueError("argument 'inputs': no images or video given")
    return out


def detect_views(inputs: str | os.PathLike | Sequence[str | os.PathLike], pattern: str,
                 square: float, *, step: int = 1, min_corners: int = 6,
                 progress: Progress | None = None
                 ) -> tuple[list[BoardView], tuple[int, int], int]:
    """Find the board in photos or video frames.

    Args:
        inputs: image files, folders or globs of images, or video files (any mix).
        pattern: ``chessboard:COLSxROWS`` or ``charuco:DICT:COLSxROWS[:RATIO]``.
        square: side of a board square, metres.
        step: look at every ``step``-th frame of a video (photos are all looked at).
        min_corners: fewer corners (a partly seen ChArUco board) and the view is skipped.
        progress: a :data:`~jaxresect._runtime.progress.Progress` callback, called as
            ``progress("views", frames looked at, None)`` (the frames to come are not known
            ahead).

    Returns ``(views, (width, height), frames looked at)``.  Raises ``ValueError`` (one line,
    naming the file) when an input cannot be read or the frames differ in size.
    """
    if not (isinstance(step, int) and step >= 1):
        raise ValueError(f"argument 'step': must be a positive whole number, got {step!r}")
    ids_all, XYZ = board_targets(pattern, square)
    point_of = dict(zip(ids_all, XYZ))
    views: list[BoardView] = []
    size = None
    looked = 0
    for src in _sources(inputs):
        frames = open_frames(src)
        if size is None:
            size = frames.size
        elif frames.size != size:
            raise ValueError(f"{src}: frames are {frames.size[0]}x{frames.size[1]}, but the "
                             f"first input's are {size[0]}x{size[1]} (one camera, one size)")
        files = getattr(frames, "_files", None)
        is_video = files is None and Path(src).suffix.lower() not in IMAGE_EXTENSIONS
        det = parse_pattern(pattern)
        for index, frame in frames:
            if is_video and index % step:
                continue
            if frame.shape[1] != size[0] or frame.shape[0] != size[1]:
                name = files[index] if files else f"{src}#{index}"
                raise ValueError(f"{name}: image is {frame.shape[1]}x{frame.shape[0]}, the "
                                 f"others are {size[0]}x{size[1]}")
            looked += 1
            if not is_video:
                det = parse_pattern(pattern)  # photos are unrelated: no search region
            ids, xy = det.detect(frame)
            if len(ids) >= min_corners:
                name = (os.path.basename(files[index]) if files else
                        f"{os.path.basename(src)}#{index}")
                obj = np.array([point_of[i] for i in ids], float)
                views.append(BoardView(name, tuple(ids), np.asarray(xy, float), obj,
                                       position=index if is_video else looked - 1))
            if progress is not None:
                progress("views", looked, None)
    return views, size, looked


def coverage_cells(xy: np.ndarray, image_size: tuple[int, int], grid=GRID) -> set[int]:
    """The image cells (of a ``grid`` of cells) that hold at least one of the corners."""
    W, H = image_size
    cx = np.clip((np.asarray(xy)[:, 0] / W * grid[0]).astype(int), 0, grid[0] - 1)
    cy = np.clip((np.asarray(xy)[:, 1] / H * grid[1]).astype(int), 0, grid[1] - 1)
    return set((cy * grid[0] + cx).tolist())


def view_features(object_points: Sequence[np.ndarray], image_points: Sequence[np.ndarray],
                  image_size: tuple[int, int]) -> np.ndarray:
    """Per view ``(u, v, log size, tilt_x, tilt_y)``: the corners' centre over the image size,
    the log of the square root of their bounding area over the image's, and the board normal's
    x and y components in camera axes (``sin`` of its tilt), from a first pose with the
    camera matrix of :func:`cv2.initCameraMatrix2D`."""
    W, H = image_size
    n = len(image_points)
    take = np.unique(np.linspace(0, n - 1, min(n, 60)).astype(int))
    K0 = cv2.initCameraMatrix2D([np.asarray(object_points[i], np.float32) for i in take],
                                [np.asarray(image_points[i], np.float32).reshape(-1, 1, 2)
                                 for i in take], (W, H), 1.0)
    out = np.zeros((n, 5))
    for v in range(n):
        xy = np.asarray(image_points[v], float)
        lo, hi = xy.min(0), xy.max(0)
        out[v, 0], out[v, 1] = xy[:, 0].mean() / W, xy[:, 1].mean() / H
        out[v, 2] = 0.5 * np.log(max(np.prod(hi - lo), 1.0) / (W * H))
        ok, rv, _ = cv2.solvePnP(np.asarray(object_points[v], float), xy, K0, None)
        if ok:
            normal = cv2.Rodrigues(rv)[0][:, 2]
            normal = normal * -np.sign(normal[2] or 1.0)
            out[v, 3:] = normal[:2]
    return out


def select_views(object_points: Sequence[np.ndarray], image_points: Sequence[np.ndarray],
                 image_size: tuple[int, int], max_views: int) -> np.ndarray:
    """Indices (ascending) of at most ``max_views`` well-spread views (see the module text)."""
    n = len(image_points)
    if max_views < 3:
        raise ValueError(f"argument 'max_views': at least 3, got {max_views}")
    if n <= max_views:
        return np.arange(n)
    f = view_features(object_points, image_points, image_size)
    weights = np.array([1.0, 1.0, 0.7, 1.5, 1.5])
    fz = f * weights
    cells = [coverage_cells(xy, image_size) for xy in image_points]
    n_cells = GRID[0] * GRID[1]
    covered: set[int] = set()
    chosen = [int(np.argmax([len(c) for c in cells]))]
    covered |= cells[chosen[0]]
    dmin = np.linalg.norm(fz - fz[chosen[0]], axis=1)
    while len(chosen) < max_views:
        gain = np.array([len(c - covered) for c in cells], float) / n_cells
        score = 4.0 * gain + dmin
        score[chosen] = -np.inf
        k = int(np.argmax(score))
        chosen.append(k)
        covered |= cells[k]
        dmin = np.minimum(dmin, np.linalg.norm(fz - fz[k], axis=1))
    return np.sort(np.array(chosen))
