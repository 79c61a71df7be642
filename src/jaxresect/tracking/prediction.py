"""Frame-to-frame prediction of where each target will be: a constant-velocity guess.

A tracked target's velocity is its last frame-to-frame displacement.  The targets sit on one
structure, so they move together: the *common motion* of a frame is the affine map that best
takes the positions of the targets measured in that frame and the one before to their new
positions (robust least squares; a translation with fewer than three targets), like the
seeds' affine transformation between frames.  A lost target is dead-reckoned with the common
motion -- it keeps up with a structure that keeps moving and turning while it is hidden -- and
when no target is measured the common motion of the last frame carries on.

The search radius is the base radius for a target followed in consecutive frames, twice that
while its velocity is not known yet (the first frames), and grows by half the base radius per
frame a target stays lost, up to three times the base.
"""

from __future__ import annotations

import numpy as np

__all__ = ["ConstantVelocity", "common_motion"]


def common_motion(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """The 2x3 affine map ``q ~ A p + b`` of points ``p -> q`` (``(k, 2)`` each).

    Least squares with one pass of outlier removal (points whose residual exceeds three times
    the median and 0.5 px are left out); with fewer than three points, or points too close to
    a line, the median translation.
    """
    p, q = np.asarray(p, float), np.asarray(q, float)
    T = np.array([[1.0, 0, 0], [0, 1.0, 0]])
    T[:, 2] = np.median(q - p, axis=0)
    if p.shape[0] < 3:
        return T
    keep = np.ones(p.shape[0], bool)
    A = T
    for _ in range(2):
        if keep.sum() < 3:
            return T
        M = np.c_[p[keep], np.ones(keep.sum())]
        sol, _, rank, sv = np.linalg.lstsq(M, q[keep], rcond=None)
        if rank < 3 or sv[-1] < 1e-6 * sv[0]:
            return T
        A = sol.T
        res = np.linalg.norm(p @ A[:, :2].T + A[:, 2] - q, axis=1)
        keep = res <= max(0.5, 3 * float(np.median(res)))
    return A


class ConstantVelocity:
    """Constant-velocity predictor for ``n`` image points on one moving structure.

    Parameters
    ----------
    n : number of points.
    search : base search radius, pixels (how far a measurement may be from its prediction).
    """

    def __init__(self, n: int, search: float = 6.0):
        self.search = float(search)
        self.pos = np.full((n, 2), np.nan)
        self.vel = np.zeros((n, 2))
        self.known = np.zeros(n, bool)  # velocity measured (two consecutive measurements)
        self.lost = np.zeros(n, int)  # frames since the last measurement
        self.common = np.array([[1.0, 0, 0], [0, 1.0, 0]])  # last common motion (2x3 affine)
        self.common_known = False
        self._new = np.zeros(n, bool)  # (re)started this frame: no displacement to measure

    def predict(self) -> tuple[np.ndarray, np.ndarray]:
        """``(xy (n, 2), radius (n,))`` for the next frame (NaN for never-seen points)."""
        xy = self.pos + self.vel
        growth = np.minimum(1.0 + 0.5 * self.lost, 3.0)
        unknown = ~self.known & (self.lost == 0)
        radius = self.search * np.where(unknown & ~self.common_known, 2.0, growth)
        return xy, radius

    def _apply(self, p: np.ndarray) -> np.ndarray:
        return p @ self.common[:, :2].T + self.common[:, 2]

    def update(self, xy: np.ndarray, ok: np.ndarray):
        """Record the frame's measurements ``xy (n, 2)`` where ``ok (n,)``."""
        ok = np.asarray(ok, bool)
        fresh = ok & (self.lost == 0) & np.isfinite(self.pos[:, 0]) & ~self._new
        started = np.isfinite(self.pos[:, 0])
        needed = bool(np.any(started & ~fresh)) or not self.common_known
        if fresh.sum() >= 1 and needed:
            # the common motion is fitted only when some point needs it (lost, re-acquired,
            # not yet started): a frame where every point is tracked costs nothing extra
            self.common = common_motion(self.pos[fresh], xy[fresh])
            self.common_known = True
        self.vel[fresh] = xy[fresh] - self.pos[fresh]
        self.known[fresh] = True
        back = ok & (self.lost > 0)
        self.vel[back] = self._apply(xy[back]) - xy[back] if self.common_known else 0.0
        self.known[back] = self.common_known
        self.pos[ok] = xy[ok]
        self.lost[ok] = 0
        miss = ~ok & np.isfinite(self.pos[:, 0])
        if self.common_known:  # dead reckoning: a lost point moves with the structure
            self.pos[miss] = self._apply(self.pos[miss])
            self.vel[miss] = self._apply(self.pos[miss]) - self.pos[miss]
        else:
            self.pos[miss] = self.pos[miss] + self.vel[miss]
        self.lost[~ok] += 1
        self._new[:] = False

    def seed(self, j: int, xy):
        """Start point ``j`` at ``xy`` (velocity not known yet; the common motion if it is)."""
        self.pos[j] = xy
        self.vel[j] = self._apply(np.asarray(xy, float)) - xy if self.common_known else 0.0
        self.known[j] = self.common_known
        self.lost[j] = 0
        self._new[j] = True
