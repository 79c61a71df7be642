"""Design studies: predicted precision, its gradients, and target-layout optimisation.

* :func:`predict` — the Cramér-Rao bound of the collinearity model for a camera, a layout, one
  or more poses and a pixel noise: covariance of the exterior orientation and of the 6DOF;
  :class:`Estimation` says which 6DOF (reference pose, origin) and whether the interior is
  estimated too.
* :class:`Criterion` — scalar criteria (worst sigma, rms, trace, log-det) in mm / mrad.
* :func:`sensitivity` — gradients of a criterion with respect to the targets, the intrinsics
  and the camera's placement.
* :func:`optimise_layout`, :func:`placement_map` — place and move targets on
  :class:`Region` rectangles over a range of expected poses, with spacing and visibility
  constraints (the given :class:`Targets`, :class:`LayoutOptions`); the map of where one more
  target helps.
* :func:`monte_carlo` — the prediction checked through the real :func:`jaxresect.resect`.
"""

from .criterion import KINDS as KINDS
from .criterion import Criterion as Criterion
from .criterion import normalised_covariance as normalised_covariance
from .estimation import Estimation as Estimation
from .layout import Layout as Layout
from .layout import LayoutOptions as LayoutOptions
from .layout import PlacementMap as PlacementMap
from .layout import Targets as Targets
from .layout import layout_criterion as layout_criterion
from .layout import optimise_layout as optimise_layout
from .layout import placement_map as placement_map
from .montecarlo import MonteCarlo as MonteCarlo
from .montecarlo import monte_carlo as monte_carlo
from .precision import Prediction as Prediction
from .precision import information as information
from .precision import look_at as look_at
from .precision import motion_poses as motion_poses
from .precision import pose_from_sixdof as pose_from_sixdof
from .precision import predict as predict
from .precision import visibility as visibility
from .regions import Region as Region
from .regions import read_regions as read_regions
from .regions import region_grid as region_grid
from .regions import regions_from_scene as regions_from_scene
from .rig import Placement as Placement
from .rig import RigMonteCarlo as RigMonteCarlo
from .rig import RigPrediction as RigPrediction
from .rig import monte_carlo_rig as monte_carlo_rig
from .rig import place_camera as place_camera
from .rig import predict_rig as predict_rig
from .sensitivity import Sensitivity as Sensitivity
from .sensitivity import move_camera as move_camera
from .sensitivity import sensitivity as sensitivity

__all__ = [
    "KINDS", "Criterion", "Estimation", "Layout", "LayoutOptions", "MonteCarlo", "Placement",
    "PlacementMap", "Prediction", "Region", "RigMonteCarlo", "RigPrediction", "Sensitivity",
    "Targets", "information", "layout_criterion", "look_at", "monte_carlo", "monte_carlo_rig",
    "motion_poses", "move_camera", "normalised_covariance", "optimise_layout", "place_camera",
    "placement_map", "pose_from_sixdof", "predict", "predict_rig", "read_regions",
    "region_grid", "regions_from_scene", "sensitivity", "visibility",
]
