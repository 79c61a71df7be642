"""jaxresect: differentiable single-camera 6DOF of floating structures, in JAX."""
from . import _config  # noqa: F401  (enables float64 before anything else touches JAX)
from .camera import Camera as Camera
from .dlt import dlt as dlt, initial_pose as initial_pose
from .status import Status as Status

__version__ = "0.1.0"
