"""Frame-to-frame prediction of where each target will be: a constant-velocity guess.

The velocity is the last frame-to-frame displacement of a target that was measured in two
consecutive frames, damped while it is lost; the search radius grows with every frame a target
stays lost, up to three times the base radius.
"""

from __future__ import annotations

import numpy as np

__all__ = ["ConstantVelocity"]


class ConstantVelocity:
    """Constant-velocity predictor for ``n`` image points.

    Parameters
    ----------
    n : number of points.
    search : base search radius, pixels (how far a measurement may be from its prediction).
    damping : velocity factor per frame while a point is lost (the guess decays to "stays").
    """

    def __init__(self, n: int, search: float = 6.0, damping: float = 0.9):
        self.search = float(search)
        self.damping = float(damping)
        self.pos = np.full((n, 2), np.nan)
        self.vel = np.zeros((n, 2))
        self.lost = np.zeros(n, int)  # frames since the last measurement

    def predict(self) -> tuple[np.ndarray, np.ndarray]:
        """``(xy (n, 2), radius (n,))`` for the next frame (NaN for never-seen points)."""
        k = self.lost + 1
        # sum of a damped velocity over the k frames since the last measurement
        d = self.damping
        steps = np.where(self.lost == 0, 1.0, (1 - d ** k) / (1 - d) if d != 1 else k)
        xy = self.pos + self.vel * steps[:, None]
        radius = self.search * np.minimum(1.0 + 0.5 * self.lost, 3.0)
        return xy, radius

    def update(self, xy: np.ndarray, ok: np.ndarray):
        """Record the frame's measurements ``xy (n, 2)`` where ``ok (n,)``."""
        ok = np.asarray(ok, bool)
        fresh = ok & (self.lost == 0) & np.isfinite(self.pos[:, 0])
        self.vel[fresh] = xy[fresh] - self.pos[fresh]
        back = ok & (self.lost > 0)
        self.vel[back] = 0.0  # re-acquired: start again from rest
        self.pos[ok] = xy[ok]
        self.lost[ok] = 0
        self.lost[~ok] += 1

    def seed(self, j: int, xy):
        """Start point ``j`` at ``xy`` with zero velocity."""
        self.pos[j] = xy
        self.vel[j] = 0.0
        self.lost[j] = 0
