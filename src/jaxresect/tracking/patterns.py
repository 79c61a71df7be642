"""Coded targets found anew in every frame: chessboards, ArUco markers and ChArUco boards.

``--pattern`` strings (:func:`parse_pattern`):

* ``chessboard:COLSxROWS`` -- inner corners, as ``cv2.findChessboardCorners`` counts them.
  Ids ``c0 .. c{COLS*ROWS-1}``, row-major in OpenCV's order (corner ``k`` is row ``k // COLS``,
  column ``k % COLS`` of the board), numbered physically in every frame (:mod:`.chessboard`):
  the board seen from the front, the first inner square (``c0, c1, c{COLS}, c{COLS+1}``)
  black -- the numbering of OpenCV's classic detector and of calibrations published with
  OpenCV.  The square colours settle it when ``COLS + ROWS`` is odd (9x6: 10 x 7 squares); a
  board with ``COLS + ROWS`` even maps onto itself under a half turn, colours and all, so its
  ids are relative (kept from the previous frame) and the tracker warns: use a ChArUco board.
* ``aruco:DICT`` (e.g. ``aruco:DICT_4X4_50``) -- every marker's four corners, ids
  ``{marker}:{k}`` with ``k`` = 0 top-left, 1 top-right, 2 bottom-right, 3 bottom-left (the
  marker's own corners, as ``cv2.aruco`` returns them).  A marker's outer corners are
  L-corners, which blur pulls ``cornerSubPix`` inwards (~0.3 px); they are refined again as the
  intersections of straight lines fitted to sub-pixel points of the marker's four border edges
  (:func:`refine_marker_corners`), which blur does not move.
* ``charuco:DICT:COLSxROWS[:RATIO]`` -- a ChArUco board of COLSxROWS squares, markers RATIO
  (default 0.7) of a square; ids ``c{charuco id}``.

Corners are refined to sub-pixel precision: chessboard corners (found by the classic
detector, or ``findChessboardCornersSB`` where it fails) by ``cornerSubPix`` and then to their
centre of point symmetry, and cross-checked (:func:`.chessboard.check_corners`; corners that
fail are dropped, reason ``corner``); ArUco corners by ``CORNER_REFINE_CONTOUR`` and then
the marker's border lines; ChArUco corners by the detector's own ``cornerSubPix``-style
refinement.  Each detector searches first near the previous frame's board (a region of
interest) and then the whole frame.
"""

from __future__ import annotations

import re

import cv2
import numpy as np

from .aruco import aruco_dictionary
from .chessboard import (
    check_board_corners,
    check_corners,
    is_symmetric,
    physical_order,
    refine_corners,
)
from .circles import Drop

__all__ = ["PatternDetector", "ChessboardDetector", "ArucoDetector", "CharucoDetector",
           "parse_pattern", "refine_marker_corners", "board_targets"]


def _gray(frame: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY) if frame.ndim == 3 else frame


def _line(points: np.ndarray):
    """Total-least-squares line ``(point, direction)`` through ``points (k, 2)``."""
    c = points.mean(0)
    _, _, vt = np.linalg.svd(points - c, full_matrices=False)
    return c, vt[0]


def _intersect(l1, l2):
    (p, d), (q, e) = l1, l2
    A = np.array([d, -e]).T
    if abs(np.linalg.det(A)) < 1e-9:
        return None
    s = np.linalg.solve(A, q - p)
    return p + s[0] * d


def refine_marker_corners(gray: np.ndarray, corners: np.ndarray, cells: int,
                          max_shift: float = 1.5) -> np.ndarray:
    """Corners ``(4, 2)`` of a square marker as intersections of its fitted border edges.

    Along the middle 60 % of each side, the intensity profile across the side (bilinear,
    0.25 px steps, reaching at most 0.6 of a bit cell inside -- the marker's black border --
    and as far outside, its white quiet zone) gives the sub-pixel point where it crosses half
    way between the inside and outside levels; a line is fitted to each side's points and
    adjacent lines are intersected.  ``cells`` is the marker's width in bit cells border
    included (6 for 4x4 markers).  A corner that would move by more than ``max_shift`` px, or
    a side with too few clear edge points, keeps the corner given.
    """
    c = np.asarray(corners, float).reshape(4, 2)
    centre = c.mean(0)
    side = np.mean([np.linalg.norm(c[(k + 1) % 4] - c[k]) for k in range(4)])
    reach = min(4.0, 0.6 * side / cells)
    if reach < 1.2:
        return c
    offs = np.arange(-reach, reach + 1e-9, 0.25)
    inner, outer = offs < -0.5 * reach, offs > 0.5 * reach
    g = gray if gray.dtype == np.float32 else gray.astype(np.float32)
    lines = []
    for k in range(4):
        p0, p1 = c[k], c[(k + 1) % 4]
        t = (p1 - p0) / np.linalg.norm(p1 - p0)
        n = np.array([t[1], -t[0]])
        if np.dot(n, (p0 + p1) / 2 - centre) < 0:
            n = -n  # outward
        ss = np.linspace(0.2, 0.8, max(5, int(side / 3)))
        base = p0[None, :] + ss[:, None] * (p1 - p0)[None, :]
        pts = base[:, None, :] + offs[None, :, None] * n[None, None, :]
        prof = cv2.remap(g, pts[..., 0].astype(np.float32), pts[..., 1].astype(np.float32),
                         cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        lo = prof[:, inner].mean(1)
        hi = prof[:, outer].mean(1)
        edge = []
        for i in range(prof.shape[0]):
            if hi[i] - lo[i] < 20:
                continue
            half = 0.5 * (lo[i] + hi[i])
            above = np.flatnonzero(prof[i] >= half)
            if above.size == 0 or above[0] == 0:
                continue
            j = above[0]
            f = (half - prof[i, j - 1]) / (prof[i, j] - prof[i, j - 1])
            edge.append(base[i] + (offs[j - 1] + f * 0.25) * n)
        if len(edge) < 4:
            return c
        lines.append(_line(np.asarray(edge)))
    out = c.copy()
    for k in range(4):
        p = _intersect(lines[(k - 1) % 4], lines[k])
        if p is not None and np.linalg.norm(p - c[k]) <= max_shift:
            out[k] = p
    return out


class PatternDetector:
    """Base: ``detect(frame) -> (ids, xy (k, 2))`` for one frame; ``ids`` are text."""

    name = "pattern"

    def __init__(self):
        self._roi = None  # (x0, y0, x1, y1) around the last detection

    def _roi_from(self, xy: np.ndarray, shape, grow: float = 0.35):
        if xy.shape[0] == 0:
            self._roi = None
            return
        lo, hi = xy.min(0), xy.max(0)
        pad = grow * (hi - lo) + 20
        H, W = shape[:2]
        x0, y0 = (max(0, int(v)) for v in lo - pad)
        x1, y1 = int(min(W, hi[0] + pad[0])), int(min(H, hi[1] + pad[1]))
        self._roi = (x0, y0, x1, y1)

    def detect(self, frame: np.ndarray) -> tuple[list[str], np.ndarray]:
        gray = _gray(frame)
        if self._roi is not None:
            x0, y0, x1, y1 = self._roi
            ids, xy = self._detect(gray[y0:y1, x0:x1], near=True)
            if ids:
                xy = xy + (x0, y0)
                self._roi_from(xy, gray.shape)
                return ids, xy
        ids, xy = self._detect(gray)
        self._roi_from(xy, gray.shape)
        return ids, xy

    def _detect(self, gray: np.ndarray, near: bool = False
                ) -> tuple[list[str], np.ndarray]:  # pragma: no cover
        """Detect in ``gray``; ``near``: a region around the last detection (a detector may
        then try only its quick search, the whole frame follows if it fails)."""
        raise NotImplementedError


class ChessboardDetector(PatternDetector):
    """Chessboard inner corners ``cols x rows``, physically numbered and checked (see
    :mod:`.chessboard` and the module docstring).

    After :meth:`detect`, ``rejected`` maps the ids of this frame's dropped corners to their
    :class:`~.circles.Drop` reason, ``repaired`` counts the corners taken from
    ``cornerSubPix`` instead of the detector, and ``warning`` is set (once per detector) for a
    symmetric board, whose ids are relative.
    """

    name = "chessboard"

    def __init__(self, cols: int, rows: int):
        super().__init__()
        if cols < 2 or rows < 2:
            raise ValueError(f"chessboard pattern needs at least 2x2 inner corners, got "
                             f"{cols}x{rows}")
        self.cols, self.rows = int(cols), int(rows)
        self.ids = [f"c{k}" for k in range(cols * rows)]
        self.symmetric = is_symmetric(self.cols, self.rows)
        self.warning = None
        if self.symmetric:
            self.warning = (
                f"chessboard {self.cols}x{self.rows}: a half turn maps this board onto itself, "
                f"colours and all ({self.cols + 1} x {self.rows + 1} squares), so its ids are "
                "relative (OpenCV's choice in the first frame, then kept from frame to frame); "
                "use a board with an odd number of squares in all, (cols + 1) + (rows + 1), or "
                "a ChArUco board for absolute ids")
        self._prev: np.ndarray | None = None  # the last frame's corners, and how old they are
        self._prev_age = 0
        self._classic = False
        self.rejected: dict[str, int] = {}
        self.repaired = 0
        self.numbering = ""  # how this frame's numbering was decided (physical_order's `how`)

    def _detect(self, gray, near=False):
        # the detectors only find and number the board (their corners are refined and checked
        # in detect): the classic one first (12 ms on a 640x480 photo), then, on the whole
        # frame, the sector-based one (~100 ms), then that one exhaustively (~400 ms)
        size = (self.cols, self.rows)
        self._classic = True
        ok, corners = cv2.findChessboardCorners(
            gray, size, flags=cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
            | cv2.CALIB_CB_FAST_CHECK)
        if not ok:
            if near:
                return [], np.zeros((0, 2))
            self._classic = False
            for flags in (cv2.CALIB_CB_NORMALIZE_IMAGE,
                          cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_EXHAUSTIVE):
                ok, corners = cv2.findChessboardCornersSB(gray, size, flags=flags)
                if ok:
                    break
            else:
                return [], np.zeros((0, 2))
        return self.ids, corners.reshape(-1, 2).astype(float)

    def detect(self, frame):
        self.rejected = {}
        self.repaired = 0
        self._prev_age += 1
        ids, xy = super().detect(frame)
        if not ids:
            return ids, xy
        gray = _gray(frame)
        # the previous frame's corners settle a symmetric board's numbering (or an asymmetric
        # one's whose colours do not say, if it was seen in the frame just before)
        prev = self._prev if (self.symmetric or self._prev_age == 1) else None
        xy, self.numbering = physical_order(gray, xy, self.cols, self.rows, prev)
        if xy is None:  # an asymmetric board whose square colours do not say which end is c0
            self.rejected = dict.fromkeys(self.ids, int(Drop.IDENTITY))
            return [], np.zeros((0, 2))
        if self._classic:  # the classic detector's corners are pixel-level: refine them first
            xy = refine_corners(gray, xy, self.cols, self.rows)
        chk = check_corners(gray, xy, self.cols, self.rows)
        self._prev = np.where(np.isfinite(chk.xy), chk.xy, xy)
        self._prev_age = 0
        self.repaired = int(chk.repaired.sum())
        self.rejected = {self.ids[i]: int(Drop.CORNER) for i in np.flatnonzero(chk.dropped)}
        keep = ~chk.dropped
        return [t for t, k in zip(self.ids, keep) if k], chk.xy[keep]


class ArucoDetector(PatternDetector):
    """ArUco markers of one dictionary; ids ``{marker}:{corner}``."""

    name = "aruco"

    def __init__(self, dictionary: str):
        super().__init__()
        self.dictionary = aruco_dictionary(dictionary)
        params = cv2.aruco.DetectorParameters()
        # the start of the border-line refinement: OpenCV's contour lines are repeatable but
        # sit ~0.5 px inside the border; its cornerSubPix corners stray by up to 2 px on small
        # markers of real photos, which leaves border profiles too skewed to refine
        params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_CONTOUR
        self._det = cv2.aruco.ArucoDetector(self.dictionary, params)
        self.cells = int(self.dictionary.markerSize) + 2  # bits plus the black border

    def _detect(self, gray, near=False):
        corners, ids, _ = self._det.detectMarkers(gray)
        if ids is None or len(ids) == 0:
            return [], np.zeros((0, 2))
        out_ids, out_xy = [], []
        for c, i in zip(corners, ids.ravel()):
            c = refine_marker_corners(gray, np.asarray(c, float).reshape(4, 2), self.cells)
            for k, p in enumerate(c):
                out_ids.append(f"{int(i)}:{k}")
                out_xy.append(p)
        return out_ids, np.asarray(out_xy)


class CharucoDetector(PatternDetector):
    """ChArUco board corners; ids ``c{charuco id}`` (from the markers, by OpenCV).

    The detector's corners are refined and cross-checked like a chessboard's
    (:func:`.chessboard.check_board_corners`, with windows that stay clear of the markers);
    after :meth:`detect`, ``rejected`` maps the ids of the dropped corners to their
    :class:`~.circles.Drop` reason and ``repaired`` counts corners moved by more than 0.3 px.
    """

    name = "charuco"

    def __init__(self, dictionary: str, cols: int, rows: int, marker_ratio: float = 0.7):
        super().__init__()
        if cols < 2 or rows < 2:
            raise ValueError(f"charuco pattern needs at least 2x2 squares, got {cols}x{rows}")
        if not 0 < marker_ratio < 1:
            raise ValueError(f"charuco marker ratio must be between 0 and 1, got {marker_ratio}")
        self.cols, self.rows = int(cols), int(rows)
        self.margin = (1.0 - float(marker_ratio)) / 2  # white between marker and corner, squares
        self.board = cv2.aruco.CharucoBoard((int(cols), int(rows)), 1.0, float(marker_ratio),
                                            aruco_dictionary(dictionary))
        self._corners = np.asarray(self.board.getChessboardCorners(), float)[:, :2]
        self._det = cv2.aruco.CharucoDetector(self.board)
        self.rejected: dict[str, int] = {}
        self.repaired = 0

    def _detect(self, gray, near=False):
        cc, cid, _, _ = self._det.detectBoard(gray)
        if cid is None or len(cid) == 0:
            return [], np.zeros((0, 2))
        return [f"c{int(i)}" for i in cid.ravel()], np.asarray(cc, float).reshape(-1, 2)

    def _half_windows(self, k: np.ndarray, xy: np.ndarray) -> np.ndarray:
        """Refinement half windows: the smaller of 0.3 of a square and 0.9 of the marker's
        margin, from the image of neighbouring corners (a square's sides, their parallelogram
        height), 2 to 5 px."""
        n = self.cols - 1  # corners per row
        where = {int(i): j for j, i in enumerate(k)}
        a, b = [], []
        for j, i in enumerate(k):
            if (i % n) + 1 < n and int(i) + 1 in where:
                a.append(xy[where[int(i) + 1]] - xy[j])
            if int(i) + n in where:
                b.append(xy[where[int(i) + n]] - xy[j])
        if not a or not b:
            return np.full(len(k), 2)
        a, b = np.median(a, 0), np.median(b, 0)
        h = abs(a[0] * b[1] - a[1] * b[0]) / max(np.linalg.norm(a), np.linalg.norm(b), 1e-9)
        w = np.floor(min(0.3, 0.9 * self.margin) * h)
        return np.full(len(k), int(np.clip(w, 2, 5)))

    def detect(self, frame):
        self.rejected, self.repaired = {}, 0
        ids, xy = super().detect(frame)
        if not ids:
            return ids, xy
        gray = _gray(frame)
        k = np.array([int(t[1:]) for t in ids])
        chk = check_board_corners(gray, xy, self._corners[k], self._half_windows(k, xy))
        self.repaired = int(chk.repaired.sum())
        self.rejected = {ids[i]: int(Drop.CORNER) for i in np.flatnonzero(chk.dropped)}
        keep = ~chk.dropped
        return [t for t, kk in zip(ids, keep) if kk], chk.xy[keep]


def parse_pattern(spec: str) -> PatternDetector:
    """A detector from a ``--pattern`` string (see the module docstring)."""
    if not isinstance(spec, str) or ":" not in spec:
        raise ValueError(f"argument '--pattern': expected 'chessboard:COLSxROWS', 'aruco:DICT' "
                         f"or 'charuco:DICT:COLSxROWS', got {spec!r}")
    kind, _, rest = spec.partition(":")
    kind = kind.strip().lower()

    def size(text):
        m = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", text)
        if not m:
            raise ValueError(f"argument '--pattern': expected a size like 9x6, got {text!r} "
                             f"in {spec!r}")
        return int(m.group(1)), int(m.group(2))

    if kind == "chessboard":
        return ChessboardDetector(*size(rest))
    if kind == "aruco":
        return ArucoDetector(rest.strip())
    if kind == "charuco":
        parts = rest.split(":")
        if len(parts) not in (2, 3):
            raise ValueError(f"argument '--pattern': expected 'charuco:DICT:COLSxROWS[:RATIO]', "
                             f"got {spec!r}")
        ratio = 0.7
        if len(parts) == 3:
            try:
                ratio = float(parts[2])
            except ValueError:
                raise ValueError(f"argument '--pattern': marker ratio {parts[2]!r} in {spec!r} "
                                 "is not a number") from None
        return CharucoDetector(parts[0].strip(), *size(parts[1]), marker_ratio=ratio)
    raise ValueError(f"argument '--pattern': unknown pattern kind {kind!r} in {spec!r} "
                     "(expected chessboard, aruco or charuco)")


def board_targets(spec: str, square: float) -> tuple[list[str], np.ndarray]:
    """The targets ``(ids, XYZ (n, 3))`` of a chessboard or ChArUco ``--pattern``, in board
    axes, metres; ``square`` is the side of a square in metres.  Write them with
    :func:`jaxresect.io.write_targets` for ``--targets``.  (ArUco markers can be anywhere:
    measure their corners.)

    A chessboard's axes follow the tracker's physical numbering (:mod:`.chessboard`): the
    origin at ``c0``, x from ``c0`` to ``c1`` (along a row), y from ``c0`` to ``c{cols}``
    (down a column), z = 0 on the board and pointing into it, away from a camera that sees
    its front; the first inner square (``c0, c1, c{cols}, c{cols+1}``) is black.  These are
    the object points of OpenCV's calibration samples (``c{k}`` at ``(k % cols, k // cols,
    0) * square``), so poses compare with calibrations published with OpenCV.  A ChArUco
    board's axes are OpenCV's ``CharucoBoard.getChessboardCorners``.
    """
    if not (np.isfinite(square) and square > 0):
        raise ValueError(f"argument 'square': must be a positive length in metres, got {square!r}")
    det = parse_pattern(spec)
    if isinstance(det, ChessboardDetector):
        k = np.arange(det.cols * det.rows)
        X = np.c_[(k % det.cols) * square, (k // det.cols) * square, np.zeros(k.size)]
        return list(det.ids), X
    if isinstance(det, CharucoDetector):
        P = np.asarray(det.board.getChessboardCorners(), float) * square
        return [f"c{i}" for i in range(P.shape[0])], P
    raise ValueError(f"argument '--pattern': {spec!r} has no fixed layout (only chessboard and "
                     "charuco boards do)")
