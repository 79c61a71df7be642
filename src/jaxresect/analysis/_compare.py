"""Comparison of the video's 6DOF with an independent sensor (the seeds' total station).

Steps (:func:`compare_with_sensor`):

1. The track of the sensor's point (the prism, at structure coordinates ``prism``) in the
   reference structure axes, from the 6DOF (:func:`~jaxresect.analysis.point_track`), with its
   covariance from the sigmas.
2. The clock offset (:func:`~jaxresect.analysis.estimate_clock_offset`), unless given.
3. The video track is interpolated linearly at the sensor's instants (on the video clock); the
   denser video record is the one resampled.  Samples where either is missing are left out.
4. The rigid transformation structure reference -> sensor frame: given, or fitted to the pairs
   (Kabsch).  The sensor's positions are mapped into the structure reference axes with it.
5. Per axis of the structure reference (X = surge, Y = sway, Z = heave directions) the
   difference ``video - sensor``: ``bias`` (mean), ``sd``, ``rmse``, Pearson correlation of the
   two displacement records and the Bland-Altman limits of agreement ``bias +- 1.96 sd``.

When the transformation is fitted, its translation absorbs any constant difference: the biases
are then zero by construction, and only a *given* transformation measures them.

``expected_rmse`` is what the noise alone predicts: the video part propagated from the sigmas
through the interpolation weights, plus ``sensor_sigma`` (the instrument's per-axis noise) when
it is given.  A measured RMSE well above it means something the noise does not explain (a
wrong prism position, clock drift, lag, a systematic error of either sensor).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import optimize
from scipy.spatial.transform import Rotation

from ..io import SensorRecord
from ._clock import ClockOffset, estimate_clock_offset
from ._prism import point_track
from ._rigid import RigidTransform, fit_rigid_transform
from ._series import MotionSeries, resample

__all__ = ["AxisAgreement", "SensorComparison", "compare_with_sensor", "bland_altman"]

AXES = ("X", "Y", "Z")


@dataclass(frozen=True)
class AxisAgreement:
    """Agreement of the two sensors along one structure axis (metres; ``correlation`` 0..1)."""

    axis: str
    n: int
    bias: float
    sd: float
    rmse: float
    correlation: float
    loa_low: float
    loa_high: float
    expected_rmse: float

    def as_dict(self) -> dict:
        return dict(self.__dict__)


@dataclass(frozen=True)
class SensorComparison:
    """Result of :func:`compare_with_sensor`.

    Attributes
    ----------
    time : (M,) ndarray
        The compared instants on the video clock (s).
    video, sensor : (M, 3) ndarray
        The point's positions from the video and from the sensor, both in the reference
        structure axes (m).
    rest : (3,) ndarray
        The point's reference position ``prism`` (displacements are ``video - rest``).
    axes : dict[str, AxisAgreement]
        Per axis ``X, Y, Z``.
    rmse_3d : float
        ``sqrt(mean |video - sensor|^2)`` (m).
    transform : RigidTransform
        Structure reference -> sensor frame.
    transform_fitted : bool
        Whether it was fitted to these data (then the biases are zero by construction).
    clock : ClockOffset or None
        The estimated offset (``None`` when it was given).
    clock_offset : float
        The offset used (s, ``t_sensor = t_video + offset``).
    prism : (3,) ndarray
        The structure coordinates of the point (fitted when ``fit_prism``).
    sensor_sigma : float or None
        The sensor noise used in ``expected_rmse`` (m per axis).
    """

    time: np.ndarray
    video: np.ndarray
    sensor: np.ndarray
    rest: np.ndarray
    axes: dict
    rmse_3d: float
    transform: RigidTransform
    transform_fitted: bool
    clock: ClockOffset | None
    clock_offset: float
    prism: np.ndarray
    sensor_sigma: float | None

    def as_dict(self) -> dict:
        return {
            "n": int(len(self.time)), "clock_offset_s": self.clock_offset,
            "clock": None if self.clock is None else self.clock.as_dict(),
            "transform": self.transform.as_dict(), "transform_fitted": self.transform_fitted,
            "prism": self.prism.tolist(), "rmse_3d_m": self.rmse_3d,
            "sensor_sigma_m": self.sensor_sigma,
            "axes": {k: v.as_dict() for k, v in self.axes.items()},
        }


def bland_altman(a: np.ndarray, b: np.ndarray):
    """Bland-Altman statistics of two measurements of the same quantity.

    Returns ``(mean, difference, bias, loa_low, loa_high)``: the per-sample means ``(a + b) / 2``,
    differences ``a - b``, their mean and the 95 % limits of agreement ``bias +- 1.96 sd``.
    """
    a = np.asarray(a, float)
    b = np.asarray(b, float)
    m = np.isfinite(a) & np.isfinite(b)
    d = a[m] - b[m]
    bias = float(d.mean())
    sd = float(d.std(ddof=1)) if len(d) > 1 else float("nan")
    return (a[m] + b[m]) / 2, d, bias, bias - 1.96 * sd, bias + 1.96 * sd


def _fit_prism(series, origin, t_s, q, T0, p_init, fix_transform):
    """Least squares of the prism's structure coordinates (and of the transform unless fixed)
    at the sensor instants ``t_s`` (video clock)."""
    P0, _ = point_track(series, p_init, origin)
    m = np.isfinite(resample(series.time, P0, t_s)).all(1) & np.isfinite(q).all(1)
    t_s, q = t_s[m], q[m]

    def unpack(x):
        if fix_transform:
            return T0.rotation, T0.translation, x
        return Rotation.from_rotvec(x[:3]).as_matrix(), x[3:6], x[6:9]

    def res(x):
        R, t, p = unpack(x)
        P, _ = point_track(series, p, origin)
        Pi = resample(series.time, P, t_s)
        r = q - (Pi @ R.T + t)
        return np.where(np.isfinite(r), r, 0.0).ravel()

    x0 = np.asarray(p_init, float) if fix_transform else np.concatenate(
        [Rotation.from_matrix(T0.rotation).as_rotvec(), T0.translation, p_init])
    sol = optimize.least_squares(res, x0, x_scale="jac")
    R, t, p = unpack(sol.x)
    return RigidTransform(rotation=R, translation=t), p


def compare_with_sensor(series: MotionSeries, sensor: SensorRecord, *, prism=None,
                        origin=(0.0, 0.0, 0.0), transform: RigidTransform | None = None,
                        clock_offset: float | None = None, max_offset: float | None = None,
                        fit_prism: bool = False,
                        sensor_sigma: float | None = None) -> SensorComparison:
    """Compare the 6DOF with a sensor that tracks one structure point (module docstring).

    Parameters
    ----------
    series
        The 6DOF (:func:`~jaxresect.analysis.motion_series`).
    sensor
        The sensor record (:func:`~jaxresect.analysis.read_sensor`).
    prism : (3,), optional
        The point's structure coordinates (m; default: ``origin``).
    origin : (3,)
        The reference point of the table's translations (the run's ``origin``).
    transform
        Structure reference -> sensor frame; fitted to the data when not given.
    clock_offset
        ``t_sensor - t_video`` (s); estimated by cross-correlation when not given.
    max_offset
        Search range of the clock offset (s).
    fit_prism
        Also fit the prism's structure coordinates (needs rotations large enough to separate
        the lever arm from the translation; the starting value is ``prism``); with an
        estimated clock offset, the offset is then estimated again with the fitted prism.
    sensor_sigma
        The sensor's noise sd per axis (m), for ``expected_rmse``.
    """
    origin = np.asarray(origin, float).reshape(3)
    prism = origin.copy() if prism is None else np.asarray(prism, float).reshape(3)
    P, cov = point_track(series, prism, origin)
    clock = None
    if clock_offset is None:
        clock = estimate_clock_offset(series.time, P, sensor.time, sensor.xyz,
                                      transform=transform, max_offset=max_offset)
        clock_offset = clock.offset
    tv = sensor.time - clock_offset
    Pi, si = resample(series.time, P, tv,
                      sigma_src=np.sqrt(np.diagonal(cov, axis1=1, axis2=2)))
    m = np.isfinite(Pi).all(1) & np.isfinite(sensor.xyz).all(1)
    if m.sum() < 8:
        raise ValueError(f"{sensor.name}: only {int(m.sum())} samples overlap the video after "
                         f"the clock offset of {clock_offset:.3f} s")
    fitted = transform is None
    if fitted:
        transform = fit_rigid_transform(Pi[m], sensor.xyz[m])
    if fit_prism:
        T0 = transform
        transform, prism = _fit_prism(series, origin, tv, sensor.xyz, T0, prism, not fitted)
        P, cov = point_track(series, prism, origin)
        if clock is not None:  # the offset found with the first-guess prism, found again
            clock = estimate_clock_offset(series.time, P, sensor.time, sensor.xyz,
                                          transform=None if fitted else T0,
                                          max_offset=max_offset)
            clock_offset = clock.offset
            tv = sensor.time - clock_offset
            transform, prism = _fit_prism(series, origin, tv, sensor.xyz, transform, prism,
                                          not fitted)
            P, cov = point_track(series, prism, origin)
        Pi, si = resample(series.time, P, tv,
                          sigma_src=np.sqrt(np.diagonal(cov, axis1=1, axis2=2)))
        m = np.isfinite(Pi).all(1) & np.isfinite(sensor.xyz).all(1)
    video = Pi[m]
    sens = transform.inverse_apply(sensor.xyz[m])
    diff = video - sens
    axes = {}
    for j, ax in enumerate(AXES):
        _, d, bias, lo, hi = bland_altman(video[:, j], sens[:, j])
        sj = si[m, j]
        cam2 = float(np.mean(sj[np.isfinite(sj)] ** 2)) if np.isfinite(sj).any() else np.nan
        exp = np.sqrt(cam2 + (sensor_sigma ** 2 if sensor_sigma is not None else 0.0))
        with np.errstate(invalid="ignore", divide="ignore"):
            corr = float(np.corrcoef(video[:, j], sens[:, j])[0, 1])
        axes[ax] = AxisAgreement(axis=ax, n=int(len(d)), bias=bias, sd=float(d.std(ddof=1)),
                                 rmse=float(np.sqrt(np.mean(d ** 2))), correlation=corr,
                                 loa_low=lo, loa_high=hi, expected_rmse=float(exp))
    return SensorComparison(
        time=tv[m], video=video, sensor=sens, rest=prism.copy(), axes=axes,
        rmse_3d=float(np.sqrt(np.mean(np.sum(diff ** 2, 1)))), transform=transform,
        transform_fitted=fitted, clock=clock, clock_offset=float(clock_offset), prism=prism,
        sensor_sigma=sensor_sigma)
