"""A floating structure on waves, filmed from the shore: scenes, motion, rendering, ground truth.

The simulator behind ``jaxresect simulate`` and ``jaxresect demo``: a box pontoon with circular
targets on several faces, regular or JONSWAP-wave 6DOF motion, a distorted camera on shore,
anti-aliased sub-pixel-exact rendering (noise, blur, lighting change, passing occluders, MJPG),
and the exact ground truth (poses, 6DOF, projected target centres).
"""

from .geometry import (
    SceneGeometry as SceneGeometry,
    Visibility as Visibility,
    polygon_centroid as polygon_centroid,
)
from .motion import (
    DOF_NAMES as DOF_NAMES,
    JonswapWaves as JonswapWaves,
    RegularWaves as RegularWaves,
    jonswap_spectrum as jonswap_spectrum,
    pose_to_sixdof as pose_to_sixdof,
    sixdof_about_point as sixdof_about_point,
    sixdof_relative_to as sixdof_relative_to,
    sixdof_to_pose as sixdof_to_pose,
)
from .occlusion import Occluder as Occluder
from .render import Renderer as Renderer, RenderOptions as RenderOptions
from .scene import (
    Face as Face,
    Scene as Scene,
    default_scene as default_scene,
    look_at as look_at,
    plane_scene as plane_scene,
)
from .simulation import Simulation as Simulation, simulate as simulate

__all__ = [
    "DOF_NAMES", "Face", "JonswapWaves", "Occluder", "RegularWaves", "RenderOptions",
    "Renderer", "Scene", "SceneGeometry", "Simulation", "Visibility", "default_scene",
    "jonswap_spectrum", "look_at", "plane_scene", "polygon_centroid", "pose_to_sixdof",
    "simulate", "sixdof_about_point", "sixdof_relative_to", "sixdof_to_pose",
]
