"""Circular targets: detection from a click, and the sub-pixel centre in every frame.

A circular target is a disc of one brightness on a plate of another (light on dark -- printed
white on black, or retro-reflective -- or dark on light).  It images as a small ellipse.

**Centre.**  An intensity-weighted centroid with the background estimated locally:

1. a coarse centroid of ``max(I - t, 0)`` (``t`` half way between the plate and the disc
   levels) inside the target's ellipse grown by the search radius around the prediction;
2. once or twice: the local background ``bg`` is the median of an elliptical *annulus* just
   outside the disc (``2 px < d <= m_out`` beyond the ellipse, on the plate), and the centre is
   the centroid of ``I - bg`` (not clipped, so noise does not bias it) over the ellipse grown by
   2 px.

Pixel ``(row i, column j)`` has its centre at ``(x, y) = (j, i)`` (docs/conventions.md).  The
result estimates the *area centroid* of the imaged disc, which differs from the projection of
the 3D circle centre by the perspective bias (:mod:`jaxresect.synthetic.geometry`: a few
hundredths of a pixel for 10-20 px targets seen obliquely).

**Quality checks** (any failure drops the target for that frame, never a guess):
the window must lie inside the image; nothing may intrude into the annulus -- two pixels off
the plate level by a quarter of the disc contrast, or an annulus sector whose mean departs from
the others' (:data:`SECTOR_LEVEL`; the faint motion-blurred edge of an arriving occluder, the
image edge, another object); contrast, effective area (``sum(I - bg) / contrast``) and the
moment ellipse's axes must agree with the target's recent appearance (:data:`TOLERANCE`; a
partial occlusion, strong blur or a wrong blob changes them); the centre must lie within the
search radius of the prediction.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, replace

import cv2
import numpy as np

__all__ = ["Drop", "CircleModel", "Measurement", "measure_circle", "relocate_circle",
           "detect_circle"]


class Drop(enum.IntEnum):
    """Why a target has no observation in a frame (0: it has one)."""

    OK = 0
    NOT_FOUND = 1      # no target-like blob where it was expected (lost, too little contrast)
    EDGE = 2           # too close to or outside the image edge
    INTRUSION = 3      # something entered the target's surround (occluder arriving/leaving)
    APPEARANCE = 4     # size / shape / contrast changed (partial occlusion, blur, wrong blob)
    OUTLIER = 5        # rejected by its residual against the pose from the other targets
    TRACKING = 6       # natural feature: forward-backward or correlation check failed
    NOT_DETECTED = 7   # pattern corner / marker not detected in this frame
    CORNER = 8         # pattern corner failed the cross-check (cornerSubPix, board model)
    IDENTITY = 9       # board found, but which end is its first corner could not be told


WINDOW = 2.0
"""Centroid window: the target's ellipse grown by this many pixels."""

REFINE = 2
REFINE_STOP = 0.1
"""Background-and-centroid passes after the coarse centroid: at most ``REFINE``, stopping once
a pass moves the centre by less than ``REFINE_STOP`` px (its window and annulus were then
already in place)."""

TOLERANCE = {"contrast": math.log(1.7), "area": 0.15, "a": 0.12, "b": 0.18}
"""Largest accepted change against the target's recent appearance (``contrast`` as a log
ratio, the others relative).  ``quality = 1 - max(change / tolerance)``."""

INTRUSION_LEVEL = 0.25
"""Annulus pixels further than this fraction of the disc contrast from the plate level count
as an intrusion; two or more drop the target."""

MIN_ANNULUS = 3.0
"""The narrowest background annulus (its outer edge, pixels beyond the ellipse)."""

SECTORS = 8
SECTOR_LEVEL = 0.02
SECTOR_SE = 4.0
"""The annulus is also split into :data:`SECTORS` angular sectors: a sector whose mean departs
from the median of the sector means by more than ``SECTOR_LEVEL`` of the disc contrast -- and
by more than ``SECTOR_SE`` standard errors of its mean, and 2.5 times the target's usual sector
spread (a dirty or unevenly lit plate) -- is an intrusion.  This catches faint ones, such as
the motion-blurred edge of a passing object."""


@dataclass(frozen=True)
class CircleModel:
    """A target's appearance: the reference its measurements are checked against.

    Attributes
    ----------
    a, b : semi-axes of the imaged disc, pixels (``2 sqrt`` of the intensity-moment
        eigenvalues, so a uniform ellipse gives its true semi-axes).
    theta : direction of the major axis, radians from the image x axis (towards y).
    contrast : disc level minus plate level, DN (after the polarity flip: always > 0).
    area : effective area ``sum(I - bg) / contrast`` over the window, pixels^2.
    noise : robust standard deviation of the annulus, DN.
    sign : ``+1`` light target on a dark plate, ``-1`` dark on light.
    m_out : outer edge of the background annulus, pixels beyond the ellipse (chosen at
        detection so that the annulus stays on the plate).
    spread : the usual largest departure of an annulus sector's mean from the others', DN.
    """

    a: float
    b: float
    theta: float
    contrast: float
    area: float
    noise: float
    sign: float
    m_out: float = 4.5
    spread: float = 0.0

    def agrees(self, other: CircleModel, fraction: float = 0.5) -> bool:
        """Whether ``other`` is within ``fraction`` of the :data:`TOLERANCE` of this one."""
        return (abs(math.log(max(other.contrast, 1e-3) / self.contrast))
                <= fraction * TOLERANCE["contrast"]
                and abs(other.area / self.area - 1) <= fraction * TOLERANCE["area"]
                and abs(other.a / self.a - 1) <= fraction * TOLERANCE["a"]
                and abs(other.b / self.b - 1) <= fraction * TOLERANCE["b"])

    def blend(self, other: CircleModel, rate: float) -> CircleModel:
        """Exponential update towards ``other`` (a successful measurement)."""
        def mix(p, q):
            return (1 - rate) * p + rate * q
        dth = math.remainder(other.theta - self.theta, math.pi)
        return replace(self, a=mix(self.a, other.a), b=mix(self.b, other.b),
                       theta=self.theta + rate * dth, contrast=mix(self.contrast, other.contrast),
                       area=mix(self.area, other.area), noise=mix(self.noise, other.noise),
                       spread=mix(self.spread, other.spread))


@dataclass(frozen=True)
class Measurement:
    """One measurement: ``reason == Drop.OK`` for a valid centre ``(x, y)`` (pixels)."""

    x: float
    y: float
    reason: Drop
    quality: float
    model: CircleModel | None = None  # the appearance measured in this frame

    @property
    def ok(self) -> bool:
        return self.reason == Drop.OK


def _median(v: np.ndarray) -> float:
    """The (upper) median of a 1-D array, by partition (~5x faster than ``np.median``)."""
    k = v.size // 2
    return float(np.partition(v, k)[k])


def _gray_patch(frame: np.ndarray, x0: int, y0: int, x1: int, y1: int, sign: float) -> np.ndarray:
    p = frame[y0:y1, x0:x1]
    if p.ndim == 3:
        p = cv2.cvtColor(p, cv2.COLOR_BGR2GRAY)
    g = p.astype(np.float32)
    if sign < 0:
        g = 255.0 - g
    return g


def _moment_axes(M: dict) -> tuple[float, float, float]:
    """Semi-axes ``2 sqrt(eigenvalues)`` and direction of the intensity-moment ellipse from
    ``cv2.moments`` output (a uniform ellipse gives its own semi-axes)."""
    m00 = M["m00"]
    c20, c02, c11 = M["mu20"] / m00, M["mu02"] / m00, M["mu11"] / m00
    tr, det = c20 + c02, c20 * c02 - c11 * c11
    disc = math.sqrt(max(tr * tr / 4 - det, 0.0))
    l1, l2 = tr / 2 + disc, max(tr / 2 - disc, 1e-6)
    theta = 0.5 * math.atan2(2 * c11, c20 - c02)
    return 2 * math.sqrt(max(l1, 1e-6)), 2 * math.sqrt(l2), theta


def measure_circle(frame: np.ndarray, x: float, y: float, model: CircleModel, search: float,
                   check: bool = True) -> Measurement:
    """Measure the target described by ``model`` near the predicted position ``(x, y)``.

    Parameters
    ----------
    frame : uint8 image, BGR ``(h, w, 3)`` or grey ``(h, w)``.
    x, y : predicted centre, pixels.
    model : the target's appearance (size, orientation, levels, polarity).
    search : how far (pixels) the target may be from the prediction.
    check : compare against ``model`` (``False`` only while building a model at detection).

    Returns
    -------
    :class:`Measurement` -- with the appearance measured in this frame in ``.model``.
    """
    H, W = frame.shape[:2]
    a, b, th = model.a, model.b, model.theta
    m_out = model.m_out
    half = int(math.ceil(a + max(m_out, search + 1.0))) + 2
    ix, iy = int(round(x)), int(round(y))
    x0, y0, x1, y1 = ix - half, iy - half, ix + half + 1, iy + half + 1
    if x1 <= 0 or y1 <= 0 or x0 >= W or y0 >= H:
        return Measurement(x, y, Drop.EDGE, 0.0)
    cx0, cy0, cx1, cy1 = max(x0, 0), max(y0, 0), min(x1, W), min(y1, H)
    g = _gray_patch(frame, cx0, cy0, cx1, cy1, model.sign)
    xs = np.arange(cx1 - cx0, dtype=np.float32)[None, :]  # crop coordinates: pixel centres
    ys = np.arange(cy1 - cy0, dtype=np.float32)[:, None]
    c, s = np.float32(math.cos(th)), np.float32(math.sin(th))

    def radii(px, py):  # squared coordinates along the ellipse axes, about (px, py) (crop)
        dx, dy = xs - np.float32(px), ys - np.float32(py)
        u = dx * c + dy * s
        v = dy * c - dx * s
        return u, v, u * u, v * v

    def inside(uu, vv, m):
        return uu * np.float32(1 / (a + m) ** 2) + vv * np.float32(1 / max(b + m, 0.5) ** 2) <= 1

    # 1. coarse: threshold half way between plate and disc inside the search ellipse
    _, _, uu, vv = radii(x - cx0, y - cy0)
    es = inside(uu, vv, search + 1.0)
    vals = g[es]
    if vals.size < 8:
        return Measurement(x, y, Drop.EDGE, 0.0)
    k = max(1, vals.size // 10)
    part = np.partition(vals, (k, vals.size - 1 - k))
    lo, hi = float(part[k]), float(part[vals.size - 1 - k])
    if hi - lo < 8.0:
        return Measurement(x, y, Drop.NOT_FOUND, 0.0)
    M = cv2.moments(np.maximum(g - np.float32((lo + hi) / 2), 0) * es)
    if M["m00"] <= 0:
        return Measurement(x, y, Drop.NOT_FOUND, 0.0)
    px, py = M["m10"] / M["m00"], M["m01"] / M["m00"]  # crop coordinates from here on

    # 2. refine: local background from the annulus, unclipped weighted centroid
    for _ in range(REFINE):
        u, v, uu, vv = radii(px, py)
        win = inside(uu, vv, WINDOW)
        ann = inside(uu, vv, m_out) & ~win
        bgv = g[ann]
        if bgv.size < 12:
            return Measurement(px + cx0, py + cy0, Drop.EDGE, 0.0)
        bg = _median(bgv)
        w = (g - np.float32(bg)) * win
        M = cv2.moments(w)
        m00 = M["m00"]
        if m00 <= 0:
            return Measurement(px + cx0, py + cy0, Drop.NOT_FOUND, 0.0)
        shift = math.hypot(M["m10"] / m00 - px, M["m01"] / m00 - py)
        px, py = M["m10"] / m00, M["m01"] / m00
        if shift < REFINE_STOP:
            break
    ea, eb, eth = _moment_axes(M)
    px, py = px + cx0, py + cy0

    # 3. appearance of this frame
    r = a + WINDOW
    if px - r < 0 or py - r < 0 or px + r > W - 1 or py + r > H - 1:
        return Measurement(px, py, Drop.EDGE, 0.0)
    full = (2 * half + 1) ** 2
    if g.size < full:  # crop clipped by the image: the annulus must still be mostly there
        n_ann_full = math.pi * ((a + m_out) * (b + m_out) - (a + WINDOW) * (b + WINDOW))
        if bgv.size < 0.6 * n_ann_full:
            return Measurement(px, py, Drop.EDGE, 0.0)
    dev = np.abs(bgv - np.float32(bg))
    noise = 1.4826 * _median(dev) + 0.5
    core = inside(uu, vv, -min(1.5, 0.5 * b))
    cv = g[core]
    level = _median(cv) if cv.size >= 3 else float(g[win].max())
    contrast = level - bg
    if contrast < 8.0:
        return Measurement(px, py, Drop.NOT_FOUND, 0.0)
    quad = (u >= 0).astype(np.int8) * 2 + (v >= 0)  # quadrant of each pixel (for the sectors)
    # standard errors from the reference noise: an intrusion inflates this frame's own estimate
    ref_noise = min(noise, model.noise) if check else noise
    sec, sec_se = _sector_spread(bgv - np.float32(bg), uu[ann], vv[ann], quad[ann], ref_noise)
    spread = float(sec.max()) if sec.size else 0.0
    meas = CircleModel(a=ea, b=eb, theta=eth, contrast=contrast, area=m00 / contrast,
                       noise=noise, sign=model.sign, m_out=m_out, spread=spread)
    if not check:
        return Measurement(px, py, Drop.OK, 1.0, meas)
    if math.hypot(px - x, py - y) > search + 1.0:
        return Measurement(px, py, Drop.NOT_FOUND, 0.0, meas)
    intr = int(np.count_nonzero(dev > max(INTRUSION_LEVEL * model.contrast, 6 * model.noise)))
    sector_hit = np.any((sec > max(SECTOR_LEVEL * model.contrast, 2.5 * model.spread))
                        & (sec_se > SECTOR_SE))
    if intr >= 2 or sector_hit:
        if m_out > MIN_ANNULUS:
            # the plate's own edge may have crept into a wide annulus as the target turned:
            # a narrower one, still clean, keeps the target (an occluder stays caught: the
            # narrow annulus still ends 1 px beyond the centroid window)
            res = measure_circle(frame, x, y, replace(model, m_out=MIN_ANNULUS), search, check)
            if res.ok:
                return replace(res, model=replace(res.model, m_out=m_out))
            return res
        return Measurement(px, py, Drop.INTRUSION, 0.0, meas)
    devs = (abs(math.log(max(contrast, 1e-3) / model.contrast)) / TOLERANCE["contrast"],
            abs(meas.area / model.area - 1) / TOLERANCE["area"],
            abs(ea / model.a - 1) / TOLERANCE["a"],
            abs(eb / model.b - 1) / TOLERANCE["b"])
    worst = max(devs)
    if worst > 1.0:
        return Measurement(px, py, Drop.APPEARANCE, 0.0, meas)
    return Measurement(px, py, Drop.OK, 1.0 - worst, meas)


def _sector_spread(dev: np.ndarray, uu: np.ndarray, vv: np.ndarray, quad: np.ndarray,
                   noise: float) -> tuple[float, float]:
    """How far the annulus's sector means depart from their median.

    ``dev`` are the annulus pixels minus the plate level; ``uu, vv`` their squared coordinates
    along the ellipse axes and ``quad`` their quadrant; the eight sectors are the quadrants
    split where ``|u| = |v|``.  Returns ``(departure (s,), DN; departure (s,) in standard
    errors of the sector's mean)`` for the sectors with at least 4 pixels.
    """
    sector = quad.astype(np.int32) * 2 + (uu > vv)
    n = np.bincount(sector, minlength=SECTORS)
    tot = np.bincount(sector, weights=dev, minlength=SECTORS)
    good = n >= 4
    if good.sum() < 3:
        return np.zeros(0), np.zeros(0)
    mean = tot[good] / n[good]
    srt = np.sort(mean)
    k = srt.size // 2
    med = 0.5 * (srt[k] + srt[k - 1]) if srt.size % 2 == 0 else srt[k]
    d = np.abs(mean - med)
    return d, d * np.sqrt(n[good]) / noise


def relocate_circle(frame: np.ndarray, x: float, y: float, model: CircleModel,
                    search: float, exclude: np.ndarray | None = None) -> Measurement:
    """Find a lost target again: the blob most like it within ``search`` px of ``(x, y)``
    (Otsu threshold, connected components, area and axes within 40 % of the model's), then
    :func:`measure_circle` there with all its checks.

    ``exclude`` ``(k, 2)``: positions of other targets in this frame; a blob within
    ``a + 3`` px of one of them belongs to that target and is never taken.
    """
    H, W = frame.shape[:2]
    half = int(math.ceil(search + model.a + model.m_out)) + 2
    ix, iy = int(round(x)), int(round(y))
    x0, y0 = max(ix - half, 0), max(iy - half, 0)
    x1, y1 = min(ix + half + 1, W), min(iy + half + 1, H)
    if x1 - x0 < 5 or y1 - y0 < 5:
        return Measurement(x, y, Drop.EDGE, 0.0)
    g = _gray_patch(frame, x0, y0, x1, y1, model.sign)
    best = None
    for d, cx, cy, ea, eb, _ in _blob_candidates(g.astype(np.uint8), x0, y0, x, y, search,
                                                  2 * model.a + 2):
        if not (0.6 < ea / model.a < 1.4 and 0.6 < eb / model.b < 1.4):
            continue
        if exclude is not None and exclude.size and np.min(
                np.hypot(exclude[:, 0] - cx, exclude[:, 1] - cy)) < model.a + 3.0:
            continue
        if best is None or d < best[0]:
            best = (d, cx, cy)
    if best is None:
        return Measurement(x, y, Drop.NOT_FOUND, 0.0)
    return measure_circle(frame, best[1], best[2], model, 2.0)


def _blob_candidates(g8: np.ndarray, ox: int, oy: int, sx: float, sy: float, seed_radius: float,
                     max_radius: float):
    """Compact blobs (bright in ``g8``) near the seed ``(sx, sy)``: ``[(dist, cx, cy, a, b,
    theta)]`` in image pixels."""
    _, bw = cv2.threshold(g8, 0, 255, cv2.THRESH_BINARY | cv2.THRESH_OTSU)
    n, lab, stats, cents = cv2.connectedComponentsWithStats(bw, connectivity=8)
    h, w = g8.shape
    out = []
    for i in range(1, n):
        x, y, bw_, bh_, area = stats[i]
        if area < 6 or x == 0 or y == 0 or x + bw_ >= w or y + bh_ >= h:
            continue
        if max(bw_, bh_) > 2 * max_radius + 2:
            continue
        cx, cy = cents[i]
        if lab[int(round(cy)), int(round(cx))] != i:  # a ring: its centre is in the hole
            continue
        d = math.hypot(cx + ox - sx, cy + oy - sy)
        if d > seed_radius + 1.0:
            continue
        mask = (lab[y:y + bh_, x:x + bw_] == i).astype(np.uint8)
        ea, eb, eth = _moment_axes(cv2.moments(mask, binaryImage=True))
        if not 0.75 <= area / (math.pi * ea * eb) <= 1.3:
            continue
        out.append((d, cx + ox, cy + oy, ea, eb, eth))
    return out


def detect_circle(frame: np.ndarray, x: float, y: float, *, polarity: str = "auto",
                  seed_radius: float = 8.0, max_radius: float = 40.0
                  ) -> tuple[float, float, CircleModel] | None:
    """Find the circular target a person clicked at ``(x, y)`` (within ``seed_radius`` px).

    Otsu threshold and connected components in a window around the click; the compact blob
    (no hole, ellipse-like) nearest the click is refined by :func:`measure_circle`, and its
    appearance becomes the target's :class:`CircleModel`.

    Parameters
    ----------
    polarity : ``"light"`` (light disc on a dark plate), ``"dark"``, or ``"auto"`` (both are
        tried; the blob nearest the click wins).

    Returns
    -------
    ``(x, y, model)`` or ``None`` when no target is found.
    """
    if polarity not in ("auto", "light", "dark"):
        raise ValueError(f"argument 'polarity': expected 'auto', 'light' or 'dark', "
                         f"got {polarity!r}")
    H, W = frame.shape[:2]
    half = int(math.ceil(seed_radius + max_radius)) + 2
    ix, iy = int(round(x)), int(round(y))
    x0, y0 = max(ix - half, 0), max(iy - half, 0)
    x1, y1 = min(ix + half + 1, W), min(iy + half + 1, H)
    if x1 - x0 < 5 or y1 - y0 < 5:
        return None
    signs = {"auto": (1.0, -1.0), "light": (1.0,), "dark": (-1.0,)}[polarity]
    best = None
    for sign in signs:
        g = _gray_patch(frame, x0, y0, x1, y1, sign)
        for cand in _blob_candidates(g.astype(np.uint8), x0, y0, x, y, seed_radius, max_radius):
            if best is None or cand[0] < best[0][0]:
                best = (cand, sign)
    if best is None:
        return None
    (_, cx, cy, ea, eb, eth), sign = best
    # the background annulus must stay on the plate: the widest clean one up to 4.5 px
    for m_out in (4.5, 3.5, MIN_ANNULUS):
        model = CircleModel(a=ea, b=eb, theta=eth, contrast=1.0, area=1.0, noise=1.0,
                            sign=sign, m_out=m_out)
        res = measure_circle(frame, cx, cy, model, search=2.0, check=False)
        if not res.ok:
            continue
        res = measure_circle(frame, res.x, res.y, res.model, search=1.0, check=False)
        if not res.ok:
            continue
        meas = res.model
        again = measure_circle(frame, res.x, res.y, meas, search=1.0, check=True)
        if again.ok:
            return again.x, again.y, meas
    return None
