"""Natural features: textured patches tracked like the seeds' interest points.

Each feature is the patch around its click in the first frame (the *template*).  In every
frame:

1. pyramidal Lucas-Kanade (``cv2.calcOpticalFlowPyrLK``) from the previous frame, and back
   again: a forward-backward disagreement above ``fb_max`` pixels drops the feature;
2. the template is aligned to the new frame by ``cv2.findTransformECC`` with an *affine* warp
   (the seeds fit an affine transformation between frames), started from the previous warp
   moved to the Lucas-Kanade position.  The feature's position is the warped template centre,
   so it never drifts away from what was clicked; a correlation below ``min_correlation``
   drops it.

A lost feature is looked for again around its prediction by template matching
(``cv2.matchTemplate``, normalised correlation) followed by the same ECC alignment.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

__all__ = ["FeatureTemplate", "make_template", "refine_ecc", "lk_track", "find_by_template"]


@dataclass
class FeatureTemplate:
    """A natural feature: its first-frame patch and the linear part of its current warp.

    ``patch`` is ``(2 h + 1, 2 h + 1)`` float32 grey, centred on the clicked point (sampled
    sub-pixel with ``cv2.getRectSubPix``); ``A`` (2, 2) maps offsets from the patch centre to
    offsets in the current image (the translation is the feature's position).
    """

    patch: np.ndarray
    half: int
    A: np.ndarray  # (2, 2) linear part of the current warp

    @property
    def size(self) -> int:
        return 2 * self.half + 1


def make_template(gray: np.ndarray, x: float, y: float, half: int = 10) -> FeatureTemplate | None:
    """The template around ``(x, y)``; ``None`` if it leaves the image or has no texture."""
    H, W = gray.shape
    if x - half - 1 < 0 or y - half - 1 < 0 or x + half + 1 > W - 1 or y + half + 1 > H - 1:
        return None
    n = 2 * half + 1
    patch = cv2.getRectSubPix(gray, (n, n), (float(x), float(y)), patchType=cv2.CV_32F)
    if float(patch.std()) < 3.0:
        return None
    return FeatureTemplate(patch=patch, half=half, A=np.eye(2, dtype=np.float32))


def refine_ecc(gray: np.ndarray, tpl: FeatureTemplate, x: float, y: float,
               iterations: int = 40, eps: float = 1e-4) -> tuple[float, float, float, np.ndarray]:
    """Affine ECC alignment of the template near ``(x, y)``.

    Returns ``(x, y, correlation, A)``; ``correlation`` is ``-1`` when ECC fails.
    """
    H, W = gray.shape
    h = tpl.half
    m = h + 6
    ix, iy = int(round(x)), int(round(y))
    x0, y0 = ix - m - h, iy - m - h
    x1, y1 = ix + m + h + 1, iy + m + h + 1
    if x0 < 0 or y0 < 0 or x1 > W or y1 > H:
        return x, y, -1.0, tpl.A
    crop = gray[y0:y1, x0:x1]
    if crop.dtype != np.float32:
        crop = crop.astype(np.float32)
    # warp: template pixel (u, v) -> crop (A (u - h, v - h) + (x - x0, y - y0))
    A = tpl.A.astype(np.float32)
    t = np.array([x - x0, y - y0], np.float32) - A @ np.array([h, h], np.float32)
    warp = np.hstack([A, t[:, None]]).astype(np.float32)
    crit = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, iterations, eps)
    try:
        cc, warp = cv2.findTransformECC(tpl.patch, crop, warp, cv2.MOTION_AFFINE, crit, None, 1)
    except cv2.error:
        return x, y, -1.0, tpl.A
    c = warp[:, :2] @ np.array([h, h], np.float32) + warp[:, 2]
    nx, ny = float(c[0] + x0), float(c[1] + y0)
    if not (math.isfinite(nx) and math.isfinite(ny)):
        return x, y, -1.0, tpl.A
    return nx, ny, float(cc), warp[:, :2].copy()


def lk_track(prev: np.ndarray, cur: np.ndarray, pts: np.ndarray, win: int = 21,
             levels: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """Forward-backward pyramidal LK of ``pts (k, 2)`` from ``prev`` to ``cur`` (grey uint8).

    Returns ``(new (k, 2), fb_error (k,))`` (``inf`` where LK failed either way).
    """
    if pts.shape[0] == 0:
        return pts.copy(), np.zeros(0)
    p0 = pts.astype(np.float32).reshape(-1, 1, 2)
    crit = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01)
    p1, st1, _ = cv2.calcOpticalFlowPyrLK(prev, cur, p0, None, winSize=(win, win),
                                          maxLevel=levels, criteria=crit)
    p0b, st2, _ = cv2.calcOpticalFlowPyrLK(cur, prev, p1, None, winSize=(win, win),
                                           maxLevel=levels, criteria=crit)
    fb = np.linalg.norm((p0b - p0).reshape(-1, 2), axis=1).astype(float)
    fb[(st1.ravel() == 0) | (st2.ravel() == 0)] = np.inf
    return p1.reshape(-1, 2).astype(float), fb


def find_by_template(gray: np.ndarray, tpl: FeatureTemplate, x: float, y: float,
                     search: float) -> tuple[float, float, float]:
    """Best normalised-correlation match of the template within ``search`` px of ``(x, y)``:
    ``(x, y, score)`` (score ``-1`` when the window leaves the image)."""
    H, W = gray.shape
    h = tpl.half
    r = int(math.ceil(search))
    ix, iy = int(round(x)), int(round(y))
    x0, y0, x1, y1 = ix - r - h, iy - r - h, ix + r + h + 1, iy + r + h + 1
    if x0 < 0 or y0 < 0 or x1 > W or y1 > H:
        return x, y, -1.0
    crop = gray[y0:y1, x0:x1].astype(np.float32)
    res = cv2.matchTemplate(crop, tpl.patch, cv2.TM_CCOEFF_NORMED)
    _, score, _, loc = cv2.minMaxLoc(res)
    return float(x0 + loc[0] + h), float(y0 + loc[1] + h), float(score)
