"""Residuals with a pattern common to every frame: what a wrong camera model (its distortion)
or wrong target coordinates leave, whatever ``sigma_px`` says.

Each frame's adjustment absorbs what it can of a model error in its six pose parameters; the
rest stays in the residuals, the same in every frame for a target that stays in one part of
the image.  Noise averages out over the frames instead.  So the test is on each target's mean
residual over the valid frames: ``chi2 = sum_j c_j |m_j|^2 / s^2`` (``c_j`` the target's
frames, ``s`` the residuals' scatter about their own target's mean, per coordinate), against
its ``2 n`` degrees of freedom.  A pattern is reported when it is both significant (``chi2``
beyond ``dof + 8 sqrt(2 dof)``) and visible (its RMS at least :data:`MIN_PATTERN_PX`): then
an F test of the share a distortion change explains (least squares of the means on the
derivatives of OpenCV's ``k1, k2, p1, p2``, beyond what a change of pose could still do: both
by central differences of ``cv2.projectPoints`` at a valid frame's pose) says which to check
first: the camera file or the targets' coordinates.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Systematic", "systematic_residuals", "MIN_PATTERN_PX"]

MIN_PATTERN_PX = 0.1
"""A pattern smaller than this (RMS of the targets' mean residuals, px) is not reported: a
tracker's sub-pixel bias on a noiseless render is significant but harmless."""


DISTORTION_F = 10.0
"""The F statistic above which the pattern is called a distortion's (a random pattern gives
about 1)."""


@dataclass(frozen=True)
class Systematic:
    """Attributes: ``rms_px`` the RMS over targets of each target's mean residual; ``noise_px``
    the residuals' scatter about those means (per coordinate); ``chi2``, ``dof`` the test;
    ``distortion_share`` the part of the pattern (sum of squares, beyond a change of pose) a
    distortion change explains (0..1); ``targets`` the targets in the test."""

    rms_px: float
    noise_px: float
    chi2: float
    dof: int
    distortion_share: float
    targets: int
    distortion_f: float = 0.0
    """The F statistic of the distortion's four columns (beyond a pose change)."""

    @property
    def significant(self) -> bool:
        return bool(self.dof > 0 and self.chi2 > self.dof + 8.0 * np.sqrt(2.0 * self.dof)
                    and self.rms_px >= MIN_PATTERN_PX)

    def warning(self) -> str | None:
        """The warning line, or None when there is no pattern to report."""
        if not self.significant:
            return None
        head = (f"the residuals have a pattern common to every frame ({self.rms_px:.2f} px RMS "
                f"of the targets' mean residuals against {self.noise_px:.2f} px of noise)")
        if self.distortion_f >= DISTORTION_F:
            return (head + f": {100 * self.distortion_share:.0f} % of it is a radial/tangential "
                    "signature, as a wrong distortion leaves; check the camera file "
                    "(jaxresect calibrate)")
        return (head + ": not a distortion signature; check the targets' coordinates and the "
                "camera file")

    def as_dict(self) -> dict:
        return {"rms_px": self.rms_px, "noise_px": self.noise_px, "chi2": self.chi2,
                "dof": self.dof, "distortion_share": self.distortion_share,
                "targets": self.targets, "distortion_f": self.distortion_f,
                "warning": self.warning()}


def _derivatives(camera, X, R, t):
    """``(P, J)``: the targets' pixels' derivatives ``(n, 2, 6)`` with respect to the pose
    (rotation vector, translation) and ``(n, 2, 4)`` to OpenCV's ``k1, k2, p1, p2``, by
    central differences of ``cv2.projectPoints`` (independent of the adjustment's model)."""
    import cv2

    K = np.asarray(camera.K, float)
    d = np.zeros(5)
    dist = np.asarray(camera.dist_opencv(), float).ravel()
    d[:min(5, dist.size)] = dist[:5]
    rv = cv2.Rodrigues(np.asarray(R, float))[0].ravel()
    tv = np.asarray(t, float)

    def px(rv_, tv_, d_):
        return cv2.projectPoints(X, rv_, tv_, K, d_)[0].reshape(-1, 2)

    P, J = [], []
    for k in range(6):
        e = np.zeros(6)
        e[k] = 1e-6 if k < 3 else 1e-6 * max(np.linalg.norm(tv), 1.0)
        P.append((px(rv + e[:3], tv + e[3:], d) - px(rv - e[:3], tv - e[3:], d)) / (2 * e[k]))
    for k in (0, 1, 2, 3):
        e = np.zeros(5)
        e[k] = 1e-6
        J.append((px(rv, tv, d + e) - px(rv, tv, d - e)) / 2e-6)
    return np.stack(P, -1), np.stack(J, -1)


def systematic_residuals(camera, object_points, R, t, image_points, residuals,
                         valid) -> Systematic:
    """The test of the module docstring on a whole record: ``object_points (n, 3)``, a
    representative pose ``R, t`` (a valid frame's), ``image_points``, ``residuals`` ``(F, n,
    2)`` (px, NaN where not seen), ``valid`` ``(F,)`` the frames with a pose."""
    v = np.asarray(residuals, float)
    ok = np.asarray(valid, bool)[:, None] & np.all(np.isfinite(v), -1) & \
        np.all(np.isfinite(np.asarray(image_points, float)), -1)
    c = ok.sum(0)
    use = c >= 3
    if use.sum() < 6:
        return Systematic(np.nan, np.nan, 0.0, 0, 0.0, int(use.sum()))
    vz = np.where(ok[..., None], v, 0.0)
    m = vz.sum(0) / np.maximum(c, 1)[:, None]                        # (n, 2) mean residuals
    dev = np.where(ok[..., None], v - m[None], 0.0)
    s2 = float(np.sum(dev[:, use] ** 2) / max(2 * (c[use].sum() - use.sum()), 1))
    chi2 = float(np.sum(c[use, None] * m[use] ** 2) / max(s2, 1e-300))
    rms = float(np.sqrt(np.mean(np.sum(m[use] ** 2, -1))))
    P, J = _derivatives(camera, np.asarray(object_points, float)[use], R, t)
    w = np.sqrt(c[use])[:, None, None]
    y = (w[..., 0] * m[use]).reshape(-1)

    def rss(cols):
        A = (w * cols).reshape(-1, cols.shape[-1])
        coef, *_ = np.linalg.lstsq(A, y, rcond=None)
        return float(np.sum((y - A @ coef) ** 2))

    # what a change of pose could do, the frames' adjustments took already: the share is of
    # the rest, and an F test says whether the distortion's four columns explain it
    rest, left = rss(P), rss(np.concatenate([P, J], -1))
    share = 1.0 - left / rest if rest > 0 else 0.0
    free = max(y.size - 10, 1)
    f_stat = ((rest - left) / 4.0) / max(left / free, 1e-300)
    return Systematic(rms_px=rms, noise_px=float(np.sqrt(s2)), chi2=chi2,
                      dof=int(2 * use.sum()), distortion_share=max(share, 0.0),
                      targets=int(use.sum()), distortion_f=float(f_stat))
