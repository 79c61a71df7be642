"""Target tracking in video: circular targets, coded patterns and natural features.

The image-processing half of the method (``jaxresect track``): find the reference points in
every frame to a small fraction of a pixel, and never report a target where it is not.
"""

from .circles import (
    CircleModel as CircleModel,
    Drop as Drop,
    detect_circle as detect_circle,
    measure_circle as measure_circle,
)
from .overlay import Overlay as Overlay
from .patterns import parse_pattern as parse_pattern
from .pose import Pose as Pose, project_points as project_points, solve_pose as solve_pose
from .prediction import ConstantVelocity as ConstantVelocity
from .tracker import TrackOptions as TrackOptions, TrackResult as TrackResult, track as track
from .video import FrameSource as FrameSource, open_frames as open_frames

__all__ = [
    "CircleModel", "ConstantVelocity", "Drop", "FrameSource", "Overlay", "Pose", "TrackOptions",
    "TrackResult", "detect_circle", "measure_circle", "open_frames", "parse_pattern",
    "project_points", "solve_pose", "track",
]
