"""The clock offset between the video and an independent sensor, by cross-correlation.

Convention: ``offset`` is what the sensor's clock reads ahead of the video's,
``t_sensor = t_video + offset``; subtract it from the sensor's times to put them on the video
clock.

Method.  Both 3D tracks (the structure point from the 6DOF, the sensor's positions) are
interpolated onto uniform grids at the finer of the two sampling intervals and their means
removed.  For every lag the 3x3 cross-covariance ``C`` of the overlapping parts is formed; when
the sensor's frame is unknown the score is the largest correlation over all rotations, ``(s1 +
s2 + sign(det(U V^T)) s3) / sqrt(E_a E_b)`` from the SVD ``C = U S V^T`` (Kabsch), so no
transformation is needed to find the offset; when it is known (the sensor track already in
structure axes) the score is ``trace(C) / sqrt(E_a E_b)``.  The highest score, refined by a
parabola through its neighbours, is the coarse offset; it is then refined to a fraction of a
sample by minimising the RMS difference at the sensor's own instants (the video track
interpolated there; the rigid transformation re-fitted for every trial offset when it is not
given).

A strictly periodic record (a regular-wave test with no start or end in view) determines the
offset only modulo the period; ``ambiguous`` says so (the second-highest correlation peak is
closer to the highest than the noise allows to distinguish).  Give ``max_offset`` (or a record
with the ramp-up) in that case.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import optimize, signal

from ._rigid import RigidTransform, fit_rigid_transform
from ._series import fill_gaps, longest_stretch, resample

__all__ = ["ClockOffset", "estimate_clock_offset"]


@dataclass(frozen=True)
class ClockOffset:
    """Result of :func:`estimate_clock_offset` (seconds; ``t_sensor = t_video + offset``).

    Attributes
    ----------
    offset, offset_std : float
        The refined offset and its standard deviation (from the residuals and the track's
        speed, to first order).
    coarse_offset : float
        From the cross-correlation peak alone.
    peak_correlation : float
        Normalised correlation at the peak (1 = identical shapes).
    ambiguity : float
        Second-highest correlation peak / highest.
    second_offset : float
        The offset of that second-highest peak (s; NaN when there is none).
    ambiguous : bool
        The second peak is within two standard errors of the highest (``rho1 - rho2 < 2 sqrt(2)
        (1 - rho1^2) / sqrt(n)``, ``n`` the samples of the sparser record in the overlap): the
        records do not tell the two offsets apart better than their noise, as for strictly
        periodic motion.  The offset then chosen among the tied peaks is the one with the
        largest overlap, then the smallest ``|offset|``.
    trial_offsets, scores : ndarray
        The correlation score at each trial offset (s), in increasing order (for plots).
    grid_dt : float
        Interval of the correlation grid.
    """

    offset: float
    offset_std: float
    coarse_offset: float
    peak_correlation: float
    ambiguity: float
    second_offset: float
    ambiguous: bool
    trial_offsets: np.ndarray
    scores: np.ndarray
    grid_dt: float

    def as_dict(self) -> dict:
        return {k: getattr(self, k) for k in ("offset", "offset_std", "coarse_offset",
                                               "peak_correlation", "ambiguity", "second_offset",
                                               "ambiguous", "grid_dt")}


def _on_grid(t, x, dt):
    """``x`` on the uniform grid ``dt`` over its longest stretch (:func:`longest_stretch`:
    memory for the samples present), its mean removed."""
    keep = longest_stretch(t, dt)
    t, x = t[keep], x[keep]
    g = t[0] + dt * np.arange(int(np.floor((t[-1] - t[0]) / dt + 1e-9)) + 1)
    out = np.empty((len(g), x.shape[1]))
    for j in range(x.shape[1]):
        ok = np.isfinite(x[:, j])
        out[:, j] = np.interp(g, t[ok], x[ok, j])
    return g, out - out.mean(axis=0)


def _xcorr_scores(a, b, rotation_invariant):
    na, nb = len(a), len(b)
    lags = signal.correlation_lags(na, nb, "full")
    C = np.empty((len(lags), 3, 3))
    for i in range(3):
        for j in range(3):
            C[:, i, j] = signal.correlate(a[:, i], b[:, j], "full", method="fft")
    ones_a, ones_b = np.ones(na), np.ones(nb)
    count = signal.correlate(ones_a, ones_b, "full", method="fft")
    ea = signal.correlate((a ** 2).sum(1), ones_b, "full", method="fft")
    eb = signal.correlate(ones_a, (b ** 2).sum(1), "full", method="fft")
    if rotation_invariant:
        U, S, Vt = np.linalg.svd(C)
        sgn = np.sign(np.linalg.det(U @ Vt))
        num = S[:, 0] + S[:, 1] + sgn * S[:, 2]
    else:
        num = np.trace(C, axis1=1, axis2=2)
    with np.errstate(divide="ignore", invalid="ignore"):
        score = num / np.sqrt(np.maximum(ea, 0) * np.maximum(eb, 0))
    return lags, np.round(count).astype(int), score


def _refine_parabola(y, i):
    if 0 < i < len(y) - 1 and np.all(np.isfinite(y[i - 1: i + 2])):
        den = y[i - 1] - 2 * y[i] + y[i + 1]
        if den < 0:
            return float(np.clip(0.5 * (y[i - 1] - y[i + 1]) / den, -0.5, 0.5))
    return 0.0


def estimate_clock_offset(t_video: np.ndarray, track: np.ndarray, t_sensor: np.ndarray,
                          sensor_xyz: np.ndarray, *, transform: RigidTransform | None = None,
                          max_offset: float | None = None, min_overlap: float = 0.5,
                          refine: bool = True) -> ClockOffset:
    """Clock offset between a structure point's video track and a sensor's record of it.

    Parameters
    ----------
    t_video : (F,) ndarray
        Video times (s).
    track : (F, 3) ndarray
        The point in the structure reference axes (m; NaN in invalid frames), e.g. from
        :func:`~jaxresect.analysis.point_track`.
    t_sensor : (N,) ndarray
        Sensor times on its own clock (s).
    sensor_xyz : (N, 3) ndarray
        The sensor's positions in its own frame (m; NaN rows lost).
    transform
        Structure reference -> sensor frame, when known; otherwise the search is invariant to
        the sensor's orientation.
    max_offset
        Only offsets with ``|offset| <= max_offset`` (s) are searched (default: any offset
        that leaves ``min_overlap``).
    min_overlap
        Minimum overlap of the two records, as a fraction of the shorter one.
    refine
        Refine the correlation peak by least squares at the sensor's instants.
    """
    t_video = np.asarray(t_video, float)
    t_sensor = np.asarray(t_sensor, float)
    track = np.asarray(track, float)
    sensor_xyz = np.asarray(sensor_xyz, float)
    okv = np.isfinite(track).all(1)
    oks = np.isfinite(sensor_xyz).all(1)
    if okv.sum() < 8 or oks.sum() < 8:
        raise ValueError("estimate_clock_offset: fewer than 8 valid samples in the video track "
                         "or the sensor record")
    q = sensor_xyz if transform is None else transform.inverse_apply(sensor_xyz)
    dt = min(float(np.median(np.diff(t_video))), float(np.median(np.diff(t_sensor))))
    ga, a = _on_grid(t_video[okv], track[okv], dt)
    gb, b = _on_grid(t_sensor[oks], q[oks], dt)
    lags, count, score = _xcorr_scores(a, b, transform is None)
    # b[m] (sensor time gb0 + m dt) ~ a[m + lag] (video time ga0 + (m + lag) dt)
    offsets = gb[0] - ga[0] - lags * dt
    allowed = count >= min_overlap * min(len(a), len(b))
    if max_offset is not None:
        allowed &= np.abs(offsets) <= max_offset
    if not allowed.any():
        raise ValueError("estimate_clock_offset: no offset gives the required overlap "
                         f"(min_overlap={min_overlap}, max_offset={max_offset}); do the video "
                         "and the sensor record cover the same test?")
    s = np.where(allowed, score, -np.inf)
    i = int(np.argmax(s))
    pk, _ = signal.find_peaks(np.where(np.isfinite(s), s, -1.0))
    pk = [k for k in pk if np.isfinite(s[k])]
    if i not in pk:
        pk.append(i)
    # sd of a correlation coefficient ~ (1 - rho^2) / sqrt(n), n the independent samples in the
    # overlap (those of the sparser record); a difference of two has sqrt(2) that
    step = max(np.median(np.diff(t_video)), np.median(np.diff(t_sensor)))
    n_eff = count[i] * dt / step
    se = np.sqrt(2) * (1 - s[i] ** 2) / np.sqrt(max(n_eff, 1.0))
    tied = [k for k in pk if s[i] - s[k] < 2 * se]
    ambiguous = len([k for k in tied if abs(k - i) > 1]) > 0
    if ambiguous:  # indistinguishable peaks: the one with most overlap, then the smallest offset
        i = min(tied, key=lambda k: (-count[k], abs(offsets[k])))
    frac = _refine_parabola(s, i)
    coarse = float(gb[0] - ga[0] - (lags[i] + frac) * dt)
    others = [k for k in pk if abs(k - i) > 1]
    if others and s[i] > 0:
        k2 = max(others, key=lambda k: s[k])
        amb, second = float(s[k2] / s[i]), float(offsets[k2])
    else:
        amb, second = 0.0, float("nan")
    order = np.argsort(offsets)
    lag_s, score_s = offsets[order], np.where(allowed, score, np.nan)[order]
    if not refine:
        return ClockOffset(coarse, float("nan"), coarse, float(s[i]), amb, second, ambiguous,
                           lag_s, score_s, dt)

    def cost(o):
        p = resample(t_video, track, t_sensor - o)
        m = np.isfinite(p).all(1) & oks
        if m.sum() < 8:
            return np.inf, None, m, p
        T = transform if transform is not None else fit_rigid_transform(p[m], sensor_xyz[m])
        r = sensor_xyz[m] - T.apply(p[m])
        return float(np.mean(r ** 2)), T, m, p

    dv = np.median(np.diff(t_video))
    lo, hi = coarse - 2 * max(dt, dv), coarse + 2 * max(dt, dv)
    sol = optimize.minimize_scalar(lambda o: cost(o)[0], bounds=(lo, hi), method="bounded",
                                   options={"xatol": 1e-5 * dv})
    off = float(sol.x)
    mse, T, m, p = cost(off)
    # sd(offset): Gauss-Newton, r = q - T(P(t - o)) => dr/do = R v(t - o), v the track's speed
    vel = np.gradient(fill_gaps(track, len(track)), t_video, axis=0)
    v = resample(t_video, vel, t_sensor - off)[m] @ T.rotation.T
    g = float(np.nansum(v ** 2))
    n_par = 1 + (6 if transform is None else 0)
    s2 = mse * 3 * m.sum() / max(3 * m.sum() - n_par, 1)
    std = float(np.sqrt(s2 / g)) if g > 0 else float("inf")
    return ClockOffset(off, std, coarse, float(s[i]), amb, second, ambiguous, lag_s, score_s, dt)
