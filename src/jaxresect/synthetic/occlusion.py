"""Passing objects that hide targets for a few frames (a bird, a swinging rope end, spray).

An :class:`Occluder` is a disc in *image* space moving at constant velocity; it is on screen
only for a short window of frames around the frame at which it crosses its chosen target.
Image-space geometry keeps the ground truth exact: a target is hidden when the occluder comes
within ``margin`` pixels of the target's projected outline (see
:func:`occluded_by`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Occluder", "plan_occlusions", "occluded_by"]


@dataclass(frozen=True)
class Occluder:
    """A disc of ``radius`` pixels at ``centre + velocity * (f - frame)`` for frames
    ``first <= f <= last`` (``f`` may be fractional: sub-frame times of a motion-blurred
    exposure).  ``colour`` is BGR 0-255 -- a mid-tone, so that the object can be told from both
    a target's plate and its disc (an occluder exactly as dark as a plate would be invisible
    there to any tracker); ``target`` is the id it was sent across (for reports)."""

    frame: int
    centre: tuple
    velocity: tuple
    radius: float
    first: int
    last: int
    colour: tuple
    target: str = ""

    def position(self, f) -> np.ndarray:
        """Centre ``(..., 2)`` pixels at (fractional) frame ``f``."""
        f = np.asarray(f, float)[..., None]
        return np.asarray(self.centre, float) + np.asarray(self.velocity, float) * (f - self.frame)

    def active(self, f: float) -> bool:
        return self.first - 0.5 <= f <= self.last + 0.5


def occluded_by(occluders, f: float, outline: np.ndarray, margin: float = 1.0) -> np.ndarray:
    """Which outlines an occluder touches at frame ``f``.

    Parameters
    ----------
    occluders : sequence of :class:`Occluder`.
    f : (fractional) frame.
    outline : ``(n, k, 2)`` pixels, the projected outline of each of ``n`` targets (or ``k = 1``
        for a point).
    margin : pixels; an occluder closer than this to the outline (or covering its centre)
        counts as hiding it.

    Returns
    -------
    ``(n,)`` bool.
    """
    outline = np.asarray(outline, float)
    hit = np.zeros(outline.shape[0], bool)
    for oc in occluders:
        if not oc.active(f):
            continue
        p = oc.position(f)
        d = np.sqrt(np.sum((outline - p) ** 2, -1)).min(-1)
        inside = np.sqrt(np.sum((outline.mean(1) - p) ** 2, -1)) < oc.radius
        hit |= (d < oc.radius + margin) | inside
    return hit


def plan_occlusions(xy: np.ndarray, size_px: np.ndarray, ids, rate: float, hidden_frames: int,
                    rng: np.random.Generator, image_size: tuple[int, int]) -> list[Occluder]:
    """Schedule passing objects so that about ``rate`` of the frames have an occluded target.

    Parameters
    ----------
    xy : ``(F, n, 2)`` projected target centres, NaN where not visible.
    size_px : ``(F, n)`` radius of each projected target in pixels (its largest semi-axis).
    ids : the ``n`` target ids.
    rate : wanted fraction of frames with an occluded target (``0`` for none).
    hidden_frames : frames each object hides its target for.
    rng : random generator (deterministic schedule for a given seed).
    image_size : ``(width, height)``.
    """
    F, n = xy.shape[:2]
    if rate <= 0 or n == 0 or F < 4 * hidden_frames + 10:
        return []
    n_events = max(1, int(round(rate * F / hidden_frames)))
    lead = hidden_frames // 2 + 3  # frames on screen before / after the hidden span
    lo, hi = 5 + lead, F - 5 - lead
    if hi <= lo:
        return []
    edges = np.linspace(lo, hi, n_events + 1)
    out = []
    w, h = image_size
    for k in range(n_events):
        mid = int(rng.integers(int(edges[k]), max(int(edges[k]) + 1, int(edges[k + 1]))))
        window = slice(max(0, mid - lead - 2), min(F, mid + lead + 3))
        ok = np.isfinite(xy[window, :, 0]).all(0)
        if not ok.any():
            continue
        j = int(rng.choice(np.flatnonzero(ok)))
        r_t = float(size_px[mid, j])
        radius = 3.0 * r_t + 4.0
        speed = 2 * (radius + r_t + 1.0) / max(1, hidden_frames)
        ang = rng.uniform(0, 2 * np.pi)
        vel = speed * np.array([np.cos(ang), np.sin(ang)])
        # a mid-tone object: distinguishable from both the plate and the disc of a target
        base = rng.uniform(95, 165)
        colour = tuple(float(base * c) for c in rng.uniform(0.85, 1.1, 3))
        c = xy[mid, j]
        c = (float(np.clip(c[0], 0, w - 1)), float(np.clip(c[1], 0, h - 1)))
        out.append(Occluder(frame=mid, centre=c, velocity=(float(vel[0]), float(vel[1])),
                            radius=radius, first=mid - lead, last=mid + lead, colour=colour,
                            target=str(ids[j])))
    return out
