"""A chessboard's physical numbering and the checking of its corners, one frame at a time.

**Numbering.**  A board of ``cols x rows`` inner corners has ``(cols + 1) x (rows + 1)``
squares.  Corner ``c{k}`` is in row ``k // cols``, column ``k % cols`` (OpenCV's row-major
order), numbered so that

* the board is seen from the front: ``c0 -> c1`` (the board's x axis) turns clockwise on the
  image into ``c0 -> c{cols}`` (its y axis), the image's own x -> y turn, so the board's
  z = x cross y points away from the camera, as in :func:`.patterns.board_targets`;
* the *first inner square*, between ``c0, c1, c{cols}, c{cols+1}``, is black (the square in
  the corner of the board beside it is then black too when ``cols`` and ``rows`` are odd).

A half turn in the board's plane maps square ``(i, j)`` onto ``(rows - i, cols - j)``, whose
colour parity differs by ``cols + rows``: when ``cols + rows`` is odd (9x6: 10 x 7 squares) it
swaps black and white, so the square colours settle which end is ``c0`` in every frame
(:func:`physical_order`).  When ``cols + rows`` is even the board maps onto itself, colours and
all, and nothing in an image can tell the two ends apart (:func:`is_symmetric`): ids are then
relative (kept from the previous frame), and a ChArUco board is the remedy.  A square board
(``cols == rows``) also maps onto itself under quarter turns and is always symmetric.

**Checking.**  :func:`check_corners` refines every corner again with ``cv2.cornerSubPix``
(a window that fits inside the corner's squares, at most 11 x 11 px) and fits a model of the
whole board to those corners: a single-view camera (``cv2.calibrateCamera`` with the principal
point fixed at the image centre, one focal length, two radial distortion terms) seeing the flat
board.  A corner is kept as the detector gave it when ``cornerSubPix`` lands within
``agree`` px of it and the model within ``model_tol`` px; otherwise it is *repaired*: the
``cornerSubPix`` corner, if ``cornerSubPix`` started from the model's prediction lands at the
same point and the model agrees with it; otherwise it is *dropped*.  Last, the image must
show a clean X-corner at every corner kept: the patch about it must be point-symmetric
(:func:`asymmetry`), which a smear, a speck or an occluder on the corner, or a point off the
corner, breaks.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

__all__ = ["is_symmetric", "physical_order", "refine_corners", "check_corners",
           "check_board_corners", "CornerCheck", "grid_turns", "asymmetry", "refine_symmetric"]

_CRITERIA = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 40, 1e-3)


def is_symmetric(cols: int, rows: int) -> bool:
    """Whether a ``cols x rows`` inner-corner chessboard maps onto itself, colours included,
    under a half turn (``cols + rows`` even): its numbering cannot be told from an image."""
    return (int(cols) + int(rows)) % 2 == 0


def grid_turns(cols: int, rows: int) -> list[np.ndarray]:
    """Index permutations ``p`` (``xy[p]`` renumbers) of the board's turns in its own plane
    that keep its shape: identity and half turn, and the quarter turns of a square board."""
    n = cols * rows
    out = [np.arange(n), np.arange(n)[::-1].copy()]
    if cols == rows:
        g = np.arange(n).reshape(rows, cols)
        out += [np.rot90(g, 1).ravel().copy(), np.rot90(g, 3).ravel().copy()]
    return out


def _handedness(xy: np.ndarray, cols: int, rows: int) -> float:
    """Signed area (image x right, y down) of the board's outline; > 0 when seen from the
    front in the numbering of the module docstring."""
    G = xy.reshape(rows, cols, 2)
    ring = np.concatenate([G[0, :], G[1:, -1], G[-1, -2::-1], G[-2:0:-1, 0]])
    x, y = ring[:, 0], ring[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def _square_levels(gray: np.ndarray, G: np.ndarray) -> np.ndarray:
    """Mean grey level ``(rows - 1, cols - 1)`` inside every inner square of the corner grid
    ``G (rows, cols, 2)``, from 9 bilinear samples spread over its middle half."""
    a, b, c, d = G[:-1, :-1], G[:-1, 1:], G[1:, :-1], G[1:, 1:]
    s = np.array([0.25, 0.5, 0.75])
    pts = []
    for u in s:
        for v in s:
            pts.append((1 - u) * (1 - v) * a + u * (1 - v) * b + (1 - u) * v * c + u * v * d)
    P = np.stack(pts, -2).astype(np.float32)  # (r, c, 9, 2)
    sh = P.shape[:-1]
    vals = cv2.remap(gray, P[..., 0].reshape(-1, 1), P[..., 1].reshape(-1, 1), cv2.INTER_LINEAR,
                     borderMode=cv2.BORDER_REPLICATE)
    return vals.reshape(sh).astype(float).mean(-1)


def _first_square_black(gray: np.ndarray, xy: np.ndarray, cols: int, rows: int,
                        min_votes: float = 0.8, min_step: float = 4.0) -> bool | None:
    """``True`` if the first inner square of ``xy``'s numbering is black, ``False`` if white,
    ``None`` if the image does not say (fewer than half of the adjacent inner-square pairs
    differ by ``min_step`` grey levels, or fewer than ``min_votes`` of those agree).  Each pair
    of neighbouring inner squares votes by which is darker, so a lighting gradient across the
    board does not matter."""
    L = _square_levels(gray, xy.reshape(rows, cols, 2))
    ii, jj = np.indices(L.shape)
    even = (ii + jj) % 2 == 0  # the first square's colour
    votes = []
    for dL, de in ((L[:, 1:] - L[:, :-1], even[:, :-1]), (L[1:, :] - L[:-1, :], even[:-1, :])):
        # a positive vote: the square of the first square's colour is the darker one
        votes.append(np.where(de, dL, -dL).ravel())
    v = np.concatenate(votes)
    v = v[np.abs(v) >= min_step]  # only pairs whose grey levels clearly differ vote
    if v.size == 0 or v.size < 0.5 * sum(x.size for x in votes):
        return None
    black = float(np.mean(v > 0))
    if black >= min_votes:
        return True
    if black <= 1 - min_votes:
        return False
    return None


def physical_order(gray: np.ndarray, xy: np.ndarray, cols: int, rows: int,
                   previous: np.ndarray | None = None) -> tuple[np.ndarray | None, str]:
    """Renumber a detected board ``xy (cols * rows, 2)`` (any of OpenCV's numberings) into the
    physical numbering of the module docstring.

    Returns ``(xy, how)``: ``how`` is ``"colours"`` (decided by the square colours),
    ``"previous"`` (a symmetric board, or colours that do not say: the turn closest to
    ``previous``, the last frame's corners), ``"detector"`` (a symmetric board found anew: the
    detector's own choice, seen from the front) or ``"undecided"`` (``xy`` is ``None``: an
    asymmetric board whose colours do not say, with no previous frame).
    """
    xy = np.asarray(xy, float).reshape(cols * rows, 2)
    if _handedness(xy, cols, rows) < 0:  # numbered as if seen from behind: mirror the rows
        xy = xy.reshape(rows, cols, 2)[:, ::-1].reshape(-1, 2)
    turns = grid_turns(cols, rows)
    if not is_symmetric(cols, rows):
        black = _first_square_black(gray, xy, cols, rows)
        if black is not None:
            return (xy if black else xy[turns[1]]), "colours"
    if previous is not None:
        cands = [xy[p] for p in turns]
        cost = [float(np.sum((c - previous) ** 2)) for c in cands]
        return cands[int(np.argmin(cost))], "previous"
    if not is_symmetric(cols, rows):
        return None, "undecided"
    return xy, "detector"


def _windows(xy: np.ndarray, cols: int, rows: int, largest: int = 5) -> np.ndarray:
    """``cornerSubPix`` half window per corner: 0.3 of the smallest height of the
    parallelograms spanned by the corner's grid neighbours (so that the window holds only the
    corner's own four edges), between 2 and ``largest`` px."""
    G = xy.reshape(rows, cols, 2)
    a = np.empty_like(G)
    b = np.empty_like(G)
    a[:, :-1] = G[:, 1:] - G[:, :-1]
    a[:, -1] = G[:, -1] - G[:, -2]
    b[:-1] = G[1:] - G[:-1]
    b[-1] = G[-1] - G[-2]
    area = np.abs(a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0])
    la, lb = np.linalg.norm(a, axis=-1), np.linalg.norm(b, axis=-1)
    h = area / np.maximum(np.maximum(la, lb), 1e-9)
    return np.clip(np.floor(0.3 * h), 2, largest).astype(int).ravel()


def _subpix(gray: np.ndarray, xy: np.ndarray, win: np.ndarray) -> np.ndarray:
    out = np.asarray(xy, np.float32).copy()
    H, W = gray.shape
    for w in np.unique(win):
        m = (win == w) & (out[:, 0] > w) & (out[:, 1] > w) & (out[:, 0] < W - 1 - w) & \
            (out[:, 1] < H - 1 - w)
        if m.any():
            out[m] = cv2.cornerSubPix(gray, out[m].reshape(-1, 1, 2).copy(), (int(w), int(w)),
                                      (-1, -1), _CRITERIA).reshape(-1, 2)
    return out.astype(float)


def refine_corners(gray: np.ndarray, xy: np.ndarray, cols: int, rows: int) -> np.ndarray:
    """``cv2.cornerSubPix`` of every corner ``xy (cols * rows, 2)``, with a window that fits
    inside the corner's own squares (at most 11 x 11 px); a corner too near the image edge for
    its window is returned as given."""
    xy = np.asarray(xy, float).reshape(-1, 2)
    return _subpix(gray, xy, _windows(xy, cols, rows))


_DX, _DY = np.meshgrid(np.linspace(-1.0, 1.0, 9), np.linspace(-1.0, 1.0, 9))
_ONE_SIDE = (_DX > 0) | ((_DX == 0) & (_DY > 0))
_HALF_PLANE = np.c_[_DX[_ONE_SIDE], _DY[_ONE_SIDE]]
"""Offsets ``d`` (40, 2) of a 9 x 9 grid over [-1, 1]^2, one of each pair ``+d, -d``."""


def _pairs(img: np.ndarray, xy: np.ndarray, half: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``img`` at ``xy + d`` and ``xy - d`` ``(n, 40)`` each (bicubic), ``d`` scaled by
    ``half (n,)``."""
    off = _HALF_PLANE[None] * np.asarray(half, float).reshape(-1, 1, 1)
    P = np.concatenate([xy[:, None] + off, xy[:, None] - off], 1).astype(np.float32)
    v = cv2.remap(img, np.ascontiguousarray(P[..., 0]), np.ascontiguousarray(P[..., 1]),
                  cv2.INTER_CUBIC, borderMode=cv2.BORDER_REPLICATE).astype(float)
    k = _HALF_PLANE.shape[0]
    return v[:, :k], v[:, k:]


def asymmetry(gray: np.ndarray, xy: np.ndarray, half: np.ndarray) -> np.ndarray:
    """How far the image around each corner ``xy (n, 2)`` is from point symmetry, ``(n,)``.

    An X-corner of a chessboard maps onto itself under a half turn about the corner
    (opposite squares have the same colour), also through perspective (locally affine), blur
    and defocus (symmetric kernels).  ``rms(I(p + d) - I(p - d)) / std(I)`` over a 9 x 9 grid
    of offsets ``d`` within ``half (n,)`` px: 0.05-0.35 at the clean corners of real and
    rendered boards, above 0.7 where something covers the corner or the point is off it.
    """
    xy = np.asarray(xy, float).reshape(-1, 2)
    g = gray if gray.dtype == np.float32 else gray.astype(np.float32)
    a, b = _pairs(g, xy, half)
    spread = np.concatenate([a, b], 1).std(1)
    return np.sqrt(np.mean((a - b) ** 2, 1)) / np.maximum(spread, 1e-6)


def refine_symmetric(gray: np.ndarray, xy: np.ndarray, half: np.ndarray,
                     iterations: int = 8) -> np.ndarray:
    """Corners ``(n, 2)`` moved to the centre of point symmetry of the image about them.

    Gauss-Newton on ``r(p) = I(p + d) - I(p - d)`` over the offsets of :func:`asymmetry`
    (Jacobian ``grad I(p + d) - grad I(p - d)``; bicubic samples of the image and of its
    Sobel gradients), from ``xy``; a step is at most 1 px.  Unlike ``cornerSubPix`` (which
    on boards aligned with the pixel grid is biased by ~0.08 px in rendered tests) it assumes
    nothing about the edges but the corner's symmetry: 0.005-0.04 px RMS on rendered boards
    at any roll, and the most self-consistent corners on the real photographs of
    tests/data/chessboard (calibration RMS 0.164 px against 0.20 for ``cornerSubPix``).
    """
    g = gray if gray.dtype == np.float32 else gray.astype(np.float32)
    gx = cv2.Sobel(g, cv2.CV_32F, 1, 0, ksize=3) / 8.0
    gy = cv2.Sobel(g, cv2.CV_32F, 0, 1, ksize=3) / 8.0
    p = np.asarray(xy, float).reshape(-1, 2).copy()
    for _ in range(iterations):
        a, b = _pairs(g, p, half)
        ax, bx = _pairs(gx, p, half)
        ay, by = _pairs(gy, p, half)
        r, jx, jy = a - b, ax - bx, ay - by
        hxx, hxy, hyy = (jx * jx).sum(1), (jx * jy).sum(1), (jy * jy).sum(1)
        ex, ey = (jx * r).sum(1), (jy * r).sum(1)
        det = hxx * hyy - hxy * hxy
        ok = det > 1e-9 * np.maximum(hxx * hyy, 1e-30)
        det = np.where(ok, det, 1.0)
        step = -np.c_[(hyy * ex - hxy * ey) / det, (hxx * ey - hxy * ex) / det]
        step[~ok] = 0.0
        n = np.linalg.norm(step, axis=1, keepdims=True)
        step = np.where(n > 1.0, step / np.maximum(n, 1e-12), step)
        p += step
        if np.max(np.abs(step), initial=0.0) < 1e-3:
            break
    return p


def _grid(cols: int, rows: int) -> np.ndarray:
    """Board coordinates ``(cols * rows, 2)`` of the corners, in squares."""
    k = np.arange(cols * rows)
    return np.c_[k % cols, k // cols].astype(float)


def _board_model(xy: np.ndarray, keep: np.ndarray, board: np.ndarray,
                 size: tuple[int, int]) -> np.ndarray | None:
    """Projections ``(n, 2)`` of all the corners, at ``board (n, 2)`` on the flat board, by a
    single-view camera fitted to the corners ``keep`` (see the module docstring); ``None`` if
    the fit fails."""
    obj = np.c_[board, np.zeros(len(board))].astype(np.float32)
    W, H = size
    f0 = float(max(W, H))
    K0 = np.array([[f0, 0, (W - 1) / 2], [0, f0, (H - 1) / 2], [0, 0, 1.0]])
    flags = (cv2.CALIB_USE_INTRINSIC_GUESS | cv2.CALIB_FIX_PRINCIPAL_POINT
             | cv2.CALIB_FIX_ASPECT_RATIO | cv2.CALIB_ZERO_TANGENT_DIST | cv2.CALIB_FIX_K3)
    n = int(keep.sum())
    if n < 24:
        flags |= cv2.CALIB_FIX_K2
    if n < 12:
        flags |= cv2.CALIB_FIX_K1
    if n < 6:
        return None
    try:
        _, K, d, rv, tv = cv2.calibrateCamera(
            [obj[keep]], [xy[keep].reshape(-1, 1, 2).astype(np.float32)], (W, H), K0,
            np.zeros(5), flags=flags)
        q, _ = cv2.projectPoints(obj, rv[0], tv[0], K, d)
    except cv2.error:
        return None
    q = q.reshape(-1, 2).astype(float)
    return q if np.all(np.isfinite(q)) else None


def _robust_model(xy, board, size, tol):
    """:func:`_board_model` refitted without its worst corner while that corner is further
    than ``tol`` px from it (at most a quarter of the corners go)."""
    n = xy.shape[0]
    keep = np.isfinite(xy[:, 0])
    for _ in range(max(1, n // 4) + 1):
        q = _board_model(xy, keep, board, size)
        if q is None:
            return None
        r = np.where(keep, np.linalg.norm(q - xy, axis=1), -1.0)
        worst = int(np.argmax(r))
        if r[worst] <= tol:
            return q
        keep[worst] = False
    return q


@dataclass(frozen=True)
class CornerCheck:
    """The corners of one frame after :func:`check_corners`.

    Attributes
    ----------
    xy : ``(n, 2)`` pixels, NaN where dropped.
    repaired : ``(n,)`` bool; kept, more than ``agree`` px from the detector's corner.
    dropped : ``(n,)`` bool; no corner could be confirmed.
    refined : ``(n, 2)`` ``cornerSubPix``'s corners (from the detector's, or from the board
        model's prediction where those went astray).
    model : ``(n, 2)`` the board model's projections, or ``None`` when it could not be fitted.
    """

    xy: np.ndarray
    repaired: np.ndarray
    dropped: np.ndarray
    refined: np.ndarray
    model: np.ndarray | None


def check_corners(gray: np.ndarray, xy: np.ndarray, cols: int, rows: int, *,
                  agree: float = 0.3, refiners: float = 0.5, model_tol: float = 1.5,
                  max_asymmetry: float = 0.5) -> CornerCheck:
    """Refine and cross-check a detector's corners ``xy (cols * rows, 2)`` of a chessboard
    (see the module docstring).

    ``agree``: px between the detector's corner and the kept one above which it counts as
    repaired; ``refiners``: px that ``cornerSubPix`` and :func:`refine_symmetric` may differ
    by; ``model_tol``: px between a corner and the board model (a single view of a real lens
    fits good corners to ~1 px at worst); ``max_asymmetry``: the largest :func:`asymmetry` of
    the image about a corner that is kept.
    """
    xy = np.asarray(xy, float).reshape(-1, 2)
    return check_board_corners(gray, xy, _grid(cols, rows), _windows(xy, cols, rows),
                               agree=agree, refiners=refiners, model_tol=model_tol,
                               max_asymmetry=max_asymmetry)


def check_board_corners(gray: np.ndarray, xy: np.ndarray, board: np.ndarray,
                        half: np.ndarray, *, agree: float = 0.3, refiners: float = 0.5,
                        model_tol: float = 1.5, max_asymmetry: float = 0.5) -> CornerCheck:
    """:func:`check_corners` for any flat board's X-corners: ``xy (n, 2)`` pixels at
    ``board (n, 2)`` (board units, e.g. squares), ``half (n,)`` the refinement windows' half
    sizes (px; the window must hold only the corner's own edges)."""
    xy = np.asarray(xy, float).reshape(-1, 2)
    board = np.asarray(board, float).reshape(-1, 2)
    win = np.asarray(half, int).reshape(-1)
    H, W = gray.shape[:2]
    sp = _subpix(gray, xy, win)
    model = _robust_model(sp, board, (W, H), model_tol)
    dropped = np.zeros(xy.shape[0], bool)
    if model is not None:
        # cornerSubPix started from a wrong detector corner can settle on another point:
        # start it again from the model's prediction
        off = np.flatnonzero(np.linalg.norm(sp - model, axis=1) > model_tol)
        if off.size:
            sp[off] = _subpix(gray, model[off], win[off])
    out = refine_symmetric(gray, sp, win)
    # two refiners on different principles must agree, the model must agree, and the image
    # must show a clean X-corner
    dropped |= ~(np.linalg.norm(out - sp, axis=1) <= refiners)
    if model is not None:
        dropped |= ~(np.linalg.norm(out - model, axis=1) <= model_tol)
    ok = np.flatnonzero(~dropped)
    if ok.size:
        dropped[ok[asymmetry(gray, out[ok], win[ok]) > max_asymmetry]] = True
    repaired = ~dropped & (np.linalg.norm(out - xy, axis=1) > agree)
    out[dropped] = np.nan
    return CornerCheck(out, repaired, dropped, sp, model)
