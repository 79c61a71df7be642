"""A simulated robotic total station: the seeds' independent sensor.

The instrument tracks one prism fixed on the structure and records its 3D position

* at its own rate (typically 7-20 Hz), optionally with jittered sampling instants and lost
  samples,
* with millimetre noise (independent, per axis of its frame),
* on its own clock: ``t_sensor = t_true + clock_offset`` (the video's clock is the true one),
* in its own frame: ``q = R p_ref + t``, ``p_ref`` the prism in the structure reference axes.

The structure motion follows docs/conventions.md: a structure point ``p`` is at ``R_rel p + d`` with
``R_rel = Rz(yaw) Ry(pitch) Rx(roll)``; the translations ``surge, sway, heave`` are those of the
reference point ``origin`` (``d + (R_rel - I) origin``), so the prism is at
``origin + (surge, sway, heave) + R_rel (prism - origin)``.  The output is written as the CSV
``time,X,Y,Z`` that :func:`jaxresect.analysis.read_sensor` reads.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.interpolate import CubicSpline

from ..analysis import RigidTransform, write_sensor
from ..rotations import rpy_to_matrix

__all__ = ["TotalStation", "TotalStationRecord", "simulate_total_station", "random_station_frame"]


def _identity() -> RigidTransform:
    return RigidTransform(rotation=np.eye(3), translation=np.zeros(3))


@dataclass(frozen=True)
class TotalStation:
    """The simulated instrument.

    Attributes
    ----------
    prism : (3,)
        The prism's structure coordinates (m, the targets' frame).
    rate : float
        Nominal sampling rate (Hz).
    jitter : float
        Standard deviation of the true sampling instants about the nominal grid (s); the
        instrument time-stamps each sample exactly (on its own clock).
    noise : float or (3,)
        Standard deviation of the position noise per axis of the instrument frame (m).
    clock_offset : float
        ``t_sensor - t_true`` (s).
    frame : RigidTransform
        Structure reference axes -> instrument frame.
    dropout : float
        Probability that a sample is lost (its row has empty ``X,Y,Z``).
    origin : (3,)
        Reference point of the motion's translations (m).
    """

    prism: tuple = (0.0, 0.0, 0.0)
    rate: float = 10.0
    jitter: float = 0.0
    noise: float | tuple = 0.001
    clock_offset: float = 0.0
    frame: RigidTransform = field(default_factory=_identity)
    dropout: float = 0.0
    origin: tuple = (0.0, 0.0, 0.0)

    def __post_init__(self):
        if not (np.isfinite(self.rate) and self.rate > 0):
            raise ValueError(f"argument 'rate': must be a positive number of Hz, got {self.rate!r}")
        if not (0 <= self.jitter < 0.5 / self.rate):
            raise ValueError(f"argument 'jitter': must be in [0, half the sample interval), got "
                             f"{self.jitter!r}")
        if not (0 <= self.dropout < 1):
            raise ValueError(f"argument 'dropout': must be in [0, 1), got {self.dropout!r}")
        if np.any(np.asarray(self.noise, float) < 0):
            raise ValueError(f"argument 'noise': must be non-negative, got {self.noise!r}")


@dataclass(frozen=True)
class TotalStationRecord:
    """A simulated record and its truth.

    Attributes
    ----------
    time : (N,) ndarray
        Time stamps on the instrument's clock (s).
    xyz : (N, 3) ndarray
        Measured positions in the instrument frame (m); NaN rows are lost samples.
    true_time : (N,) ndarray
        The true (video-clock) instants of the samples (s).
    true_xyz : (N, 3) ndarray
        Noise-free positions in the instrument frame (m).
    true_reference : (N, 3) ndarray
        Noise-free prism positions in the structure reference axes (m).
    station : TotalStation
    """

    time: np.ndarray
    xyz: np.ndarray
    true_time: np.ndarray
    true_xyz: np.ndarray
    true_reference: np.ndarray
    station: TotalStation

    def write(self, path: str | os.PathLike) -> Path:
        """Write the measured record as CSV ``time,X,Y,Z`` (atomically)."""
        return write_sensor(path, self.time, self.xyz)


def _motion_at(motion, t: np.ndarray) -> np.ndarray:
    if callable(motion):
        m = np.asarray(motion(t), float)
        if m.shape != (len(t), 6):
            raise ValueError(f"argument 'motion': the callable returned shape {m.shape}, "
                             f"expected ({len(t)}, 6) (surge, sway, heave, roll, pitch, yaw)")
        return m
    try:
        ts, dof = motion
    except (TypeError, ValueError):
        raise ValueError("argument 'motion': expected a callable t -> (N, 6) or a pair "
                         "(times (F,), dof (F, 6))") from None
    ts = np.asarray(ts, float)
    dof = np.asarray(dof, float)
    if dof.shape != (len(ts), 6) or len(ts) < 4:
        raise ValueError(f"argument 'motion': sampled 6DOF must be (F, 6) with F >= 4 times, got "
                         f"{dof.shape} for {len(ts)} times")
    if np.any(t < ts[0]) or np.any(t > ts[-1]):
        raise ValueError(f"argument 'motion': samples needed from {t.min():.3f} s to "
                         f"{t.max():.3f} s but the motion covers {ts[0]:.3f} s to {ts[-1]:.3f} s")

    return CubicSpline(ts, dof, axis=0)(t)


def simulate_total_station(motion: Callable | tuple, t_start: float, t_end: float,
                           station: TotalStation = TotalStation(), *, angles: str = "deg",
                           seed: int | np.random.Generator | None = 0) -> TotalStationRecord:
    """Simulate the instrument's record of its prism between ``t_start`` and ``t_end``.

    Parameters
    ----------
    motion
        The structure's 6DOF as a callable ``t (N,) -> (N, 6)`` or sampled ``(times (F,),
        dof (F, 6))`` (interpolated by a cubic spline), columns ``surge, sway, heave`` (m) and
        ``roll, pitch, yaw`` (in ``angles``).
    angles
        ``"deg"`` (the motion table's unit, default) or ``"rad"`` (e.g.
        ``RegularWaves(...).sixdof`` of :mod:`jaxresect.synthetic`).
    t_start, t_end
        True (video-clock) span of the record (s).
    station
        The instrument (:class:`TotalStation`).
    seed
        Seed or generator for the jitter, the noise and the dropouts.
    """
    if not (np.isfinite(t_start) and np.isfinite(t_end) and t_end > t_start):
        raise ValueError(f"arguments 't_start', 't_end': need t_end > t_start, got {t_start!r}, "
                         f"{t_end!r}")
    if angles not in ("deg", "rad"):
        raise ValueError(f"argument 'angles': expected 'deg' or 'rad', got {angles!r}")
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    dt = 1.0 / station.rate
    n = int(np.floor((t_end - t_start) / dt)) + 1
    t_true = t_start + dt * np.arange(n)
    if station.jitter > 0:
        t_true = t_true + rng.normal(0.0, station.jitter, n)
        t_true = np.clip(t_true, t_start, t_end)
        t_true.sort()
    dof = _motion_at(motion, t_true)
    rpy = dof[:, 3:] if angles == "rad" else np.radians(dof[:, 3:])
    R = np.asarray(rpy_to_matrix(rpy))
    p0 = np.asarray(station.origin, float)
    lever = np.asarray(station.prism, float) - p0
    ref = p0 + dof[:, :3] + R @ lever
    true_xyz = station.frame.apply(ref)
    noise = np.broadcast_to(np.asarray(station.noise, float), (3,))
    xyz = true_xyz + rng.normal(0.0, 1.0, (n, 3)) * noise
    lost = rng.random(n) < station.dropout
    xyz[lost] = np.nan
    return TotalStationRecord(time=t_true + station.clock_offset, xyz=xyz, true_time=t_true,
                              true_xyz=true_xyz, true_reference=ref, station=station)


def random_station_frame(seed: int | np.random.Generator | None = 0, *, distance: float = 25.0,
                         tilt_deg: float = 0.5) -> RigidTransform:
    """A plausible instrument frame: any heading, a small tilt (levelling error), set up
    ``distance`` metres away, with survey-style coordinates (large offsets)."""
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    heading = rng.uniform(-np.pi, np.pi)
    tilt = np.radians(tilt_deg) * rng.normal(size=2)
    R = np.asarray(rpy_to_matrix(np.array([tilt[0], tilt[1], heading])))
    bearing = rng.uniform(-np.pi, np.pi)
    t = np.array([1000.0, 2000.0, 50.0]) + distance * np.array([np.cos(bearing),
                                                               np.sin(bearing), 0.0])
    return RigidTransform(rotation=R, translation=t)
