"""The files a report's options name (wave record, sensor record, transform), read once, before
anything is written; :func:`check_report_inputs` reads them before a run starts."""

from __future__ import annotations

import os
from typing import NamedTuple

from ..analysis import (
    RigidTransform,
    SensorRecord,
    WaveRecord,
    read_sensor,
    read_transform,
    read_wave_record,
)
from .options import ReportOptions, as_options

__all__ = ["ReportInputs", "read_inputs", "check_report_inputs"]


class ReportInputs(NamedTuple):
    """The records :class:`ReportOptions` names, read."""

    wave: WaveRecord | None
    """``options.waves``, read (``None`` without one)."""
    sensor: SensorRecord | None
    """``options.sensor``, read (``None`` without one)."""
    transform: RigidTransform | None
    """``options.sensor_transform``, read when it is a path (``None``: fitted to the data)."""


def read_inputs(options: ReportOptions) -> ReportInputs:
    """Read the wave, sensor and transform files of ``options`` (one-line ``ValueError`` naming
    the file, the line and the column on a problem)."""
    wave = read_wave_record(options.waves) if options.waves is not None else None
    sensor = read_sensor(options.sensor) if options.sensor is not None else None
    T = options.sensor_transform
    transform = read_transform(T) if isinstance(T, (str, os.PathLike)) else T
    return ReportInputs(wave=wave, sensor=sensor, transform=transform)


def check_report_inputs(options: ReportOptions) -> None:
    """What :func:`~jaxresect.report.build_report` would refuse, checked before a run starts
    (the pipeline calls this before tracking): the numbers were checked when ``options`` was
    made; this reads the wave, sensor and transform files it names."""
    read_inputs(as_options(options))
