"""A floating structure on waves, filmed from the shore: scenes, motion, rendering, ground truth.

The simulator behind ``jaxresect simulate`` and ``jaxresect demo``: a box pontoon with circular
targets on several faces, regular or JONSWAP-wave 6DOF motion, a distorted camera on shore,
anti-aliased sub-pixel-exact rendering (noise, blur, lighting change, passing occluders, MJPG),
and the exact ground truth (poses, 6DOF, projected target centres).
"""

from .geometry import SceneGeometry as SceneGeometry
from .geometry import Visibility as Visibility
from .geometry import polygon_centroid as polygon_centroid
from .motion import DOF_NAMES as DOF_NAMES
from .motion import JonswapWaves as JonswapWaves
from .motion import RegularWaves as RegularWaves
from .motion import jonswap_spectrum as jonswap_spectrum
from .motion import pose_to_sixdof as pose_to_sixdof
from .motion import sixdof_about_point as sixdof_about_point
from .motion import sixdof_relative_to as sixdof_relative_to
from .motion import sixdof_to_pose as sixdof_to_pose
from .occlusion import Occluder as Occluder
from .render import Renderer as Renderer
from .render import RenderOptions as RenderOptions
from .scene import Face as Face
from .scene import Scene as Scene
from .scene import default_scene as default_scene
from .scene import look_at as look_at
from .scene import plane_scene as plane_scene
from .simulation import Simulation as Simulation
from .simulation import simulate as simulate

__all__ = [
    "DOF_NAMES", "Face", "JonswapWaves", "Occluder", "RegularWaves", "RenderOptions",
    "Renderer", "Scene", "SceneGeometry", "Simulation", "Visibility", "default_scene",
    "jonswap_spectrum", "look_at", "plane_scene", "polygon_centroid", "pose_to_sixdof",
    "simulate", "sixdof_about_point", "sixdof_relative_to", "sixdof_to_pose",
]
