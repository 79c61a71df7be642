"""Frame-to-frame prediction of where each target will be: a constant-velocity guess.

A tracked target's velocity is its last frame-to-frame displacement.  The targets sit on one
structure, so they move together: the *common motion* of a frame is the median displacement of
the targets measured in that frame and the one before.  A lost target is dead-reckoned with
the common motion (it keeps up with a structure that keeps moving while it is hidden), and
when no target is measured the common motion of the last frame carries on.

The search radius is the base radius for a target followed in consecutive frames, twice that
while its velocity is not known yet (the first frames), and grows by half the base radius per
frame a target stays lost, up to three times the base.
"""

from __future__ import annotations

import numpy as np

__all__ = ["ConstantVelocity"]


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
        self.common = np.zeros(2)  # the structure's last common displacement per frame
        self.common_known = False
        self._new = np.zeros(n, bool)  # (re)started this frame: no displacement to measure

    def predict(self) -> tuple[np.ndarray, np.ndarray]:
        """``(xy (n, 2), radius (n,))`` for the next frame (NaN for never-seen points)."""
        xy = self.pos + self.vel
        growth = np.minimum(1.0 + 0.5 * self.lost, 3.0)
        unknown = ~self.known & (self.lost == 0)
        radius = self.search * np.where(unknown & ~self.common_known, 2.0, growth)
        return xy, radius

    def update(self, xy: np.ndarray, ok: np.ndarray):
        """Record the frame's measurements ``xy (n, 2)`` where ``ok (n,)``."""
        ok = np.asarray(ok, bool)
        fresh = ok & (self.lost == 0) & np.isfinite(self.pos[:, 0]) & ~self._new
        disp = xy[fresh] - self.pos[fresh]
        if fresh.sum() >= 2:
            self.common = np.median(disp, axis=0)
            self.common_known = True
        self.vel[fresh] = disp
        self.known[fresh] = True
        back = ok & (self.lost > 0)
        self.vel[back] = self.common if self.common_known else 0.0
        self.known[back] = self.common_known
        self.pos[ok] = xy[ok]
        self.lost[ok] = 0
        miss = ~ok & np.isfinite(self.pos[:, 0])
        # dead reckoning: a lost point moves with the structure
        step = self.common if self.common_known else self.vel[miss]
        self.pos[miss] = self.pos[miss] + step
        self.vel[miss] = self.common if self.common_known else self.vel[miss]
        self.lost[~ok] += 1
        self._new[:] = False

    def seed(self, j: int, xy):
        """Start point ``j`` at ``xy`` (velocity not known yet; the common motion if it is)."""
        self.pos[j] = xy
        self.vel[j] = self.common if self.common_known else 0.0
        self.known[j] = self.common_known
        self.lost[j] = 0
        self._new[j] = True
