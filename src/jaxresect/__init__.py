"""jaxresect: differentiable single-camera 6DOF of floating structures, in JAX.

Targets tracked in a video (:mod:`jaxresect.tracking`) -> DLT initial values
(:mod:`jaxresect.resection.starts.dlt`) -> vmapped least-squares space resection
(:mod:`jaxresect.resection`)
-> motion-prior smoothing (:mod:`jaxresect.smoothing`) -> inverse resection to the structure's
six degrees of freedom (:mod:`jaxresect.motion`).  Conventions: ``docs/conventions.md``.

Importing jaxresect changes nothing global and loads no JAX: the names below are imported when
first used.  Call :func:`jaxresect.configure` once, before the first JAX computation, for float64
(which the solvers need), one CPU device per core and the compilation cache.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

from ._runtime.config import Configuration as Configuration
from ._runtime.config import configure as configure

__version__ = "0.1.0"

_SUBPACKAGES = {"analysis": "analysis", "design": "design", "priors": "smoothing.priors",
                "synthetic": "synthetic", "tracking": "tracking"}
"""Public subpackage -> the module it is (imported on first use)."""

_NAMES = {
    "Camera": "camera",
    "PARAMETER_NAMES": "collinearity",
    "DLTResult": "resection.starts.dlt",
    "initial_pose": "resection.starts.dlt",
    "solve_dlt": "resection.starts.dlt",
    "DOF_NAMES": "motion",
    "Motion": "motion",
    "build_report": "report",
    "ReportOptions": "report",
    "AdjustmentOptions": "resection",
    "Resection": "resection",
    "resect": "resection",
    "Rig": "rig",
    "RigResection": "resection.joint_result",
    "resect_rig": "resection.joint",
    "estimate_rig": "calibration.video_rig",
    "Smoothed": "smoothing",
    "SmoothOptions": "smoothing",
    "smooth": "smoothing",
    "RigSmoothed": "smoothing.rig",
    "smooth_rig": "smoothing.rig",
    "Huber": "_numerics.robust",
    "Cauchy": "_numerics.robust",
    "Status": "status",
    "TrackOptions": "tracking",
    "TrackResult": "tracking",
    "track": "tracking",
}
"""Public name -> the module it lives in (imported on first use, PEP 562)."""

__all__ = sorted(["Configuration", "configure", *_SUBPACKAGES, *_NAMES])


def __getattr__(name: str):
    if name in _SUBPACKAGES:
        return importlib.import_module(f".{_SUBPACKAGES[name]}", __name__)
    module = _NAMES.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{module}", __name__), name)
    globals()[name] = value  # later look-ups skip __getattr__
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))


if TYPE_CHECKING:  # the same names, for type checkers and editors
    from . import analysis as analysis
    from . import design as design
    from . import synthetic as synthetic
    from . import tracking as tracking
    from ._numerics.robust import Cauchy as Cauchy
    from ._numerics.robust import Huber as Huber
    from .camera import Camera as Camera
    from .collinearity import PARAMETER_NAMES as PARAMETER_NAMES
    from .motion import DOF_NAMES as DOF_NAMES
    from .motion import Motion as Motion
    from .report import ReportOptions as ReportOptions
    from .report import build_report as build_report
    from .resection import AdjustmentOptions as AdjustmentOptions
    from .resection import Resection as Resection
    from .resection import resect as resect
    from .resection.starts.dlt import DLTResult as DLTResult
    from .resection.starts.dlt import initial_pose as initial_pose
    from .resection.starts.dlt import solve_dlt as solve_dlt
    from .smoothing import Smoothed as Smoothed
    from .smoothing import SmoothOptions as SmoothOptions
    from .smoothing import priors as priors
    from .smoothing import smooth as smooth
    from .status import Status as Status
    from .tracking import TrackOptions as TrackOptions
    from .tracking import TrackResult as TrackResult
    from .tracking import track as track
