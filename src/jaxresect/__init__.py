"""jaxresect: differentiable single-camera 6DOF of floating structures, in JAX.

Targets tracked in a video (:mod:`jaxresect.tracking`) -> DLT initial values
(:mod:`jaxresect.dlt`) -> vmapped least-squares space resection (:mod:`jaxresect.resection`)
-> motion-prior smoothing (:mod:`jaxresect.smoothing`) -> inverse resection to the structure's
six degrees of freedom (:mod:`jaxresect.motion`).  float64 is enabled on import (see
:mod:`jaxresect._config`).
"""

from . import _config  # noqa: F401  (float64, CPU devices, compilation cache: before any JAX use)
from . import analysis as analysis
from . import design as design
from . import priors as priors
from . import synthetic as synthetic
from . import tracking as tracking
from .camera import Camera as Camera
from .collinearity import PARAMETER_NAMES as PARAMETER_NAMES
from .dlt import DLTResult as DLTResult
from .dlt import initial_pose as initial_pose
from .dlt import solve_dlt as solve_dlt
from .motion import DOF_NAMES as DOF_NAMES
from .motion import Motion as Motion
from .report import build_report as build_report
from .resection import AdjustmentOptions as AdjustmentOptions
from .resection import Resection as Resection
from .resection import resect as resect
from .smoothing import Smoothed as Smoothed
from .smoothing import smooth as smooth
from .status import Status as Status
from .tracking import TrackOptions as TrackOptions
from .tracking import TrackResult as TrackResult
from .tracking import track as track

__version__ = "0.1.0"

__all__ = [
    "PARAMETER_NAMES", "DOF_NAMES", "AdjustmentOptions", "Camera", "DLTResult", "Motion",
    "Resection", "Status", "TrackOptions", "TrackResult", "analysis", "build_report", "design",
    "Smoothed", "initial_pose", "priors", "resect", "smooth", "solve_dlt", "synthetic", "track",
    "tracking",
]
