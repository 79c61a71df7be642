"""Target tracking in video: circular targets, coded patterns and natural features.

The image-processing half of the method (``jaxresect track``): find the reference points in
every frame to a small fraction of a pixel, and never report a target where it is not.
"""

from .circles import CircleModel as CircleModel
from .circles import Drop as Drop
from .circles import detect_circle as detect_circle
from .circles import measure_circle as measure_circle
from .overlay import Overlay as Overlay
from .patterns import board_targets as board_targets
from .patterns import parse_pattern as parse_pattern
from .pose import Pose as Pose
from .pose import project_points as project_points
from .pose import solve_pose as solve_pose
from .prediction import ConstantVelocity as ConstantVelocity
from .tracker import TrackOptions as TrackOptions
from .tracker import TrackResult as TrackResult
from .tracker import track as track
from .video import FrameSource as FrameSource
from .video import open_frames as open_frames

__all__ = [
    "CircleModel", "ConstantVelocity", "Drop", "FrameSource", "Overlay", "Pose", "TrackOptions",
    "TrackResult", "board_targets", "detect_circle", "measure_circle", "open_frames",
    "parse_pattern",
    "project_points", "solve_pose", "track",
]
