"""Whole-video space resection: every frame's exterior orientation, in one vmapped solve.

The data flow, one module each: the observations checked once (:mod:`.observations`); the
closed-form starts (:mod:`.starts`); one frame's least-squares adjustment of the collinearity
equations (:mod:`.adjustment`); the frames layer that runs a per-frame kernel over a video
(:mod:`.frames`); the whole-video solve (:mod:`.solve`): the minima decided on the host
(:mod:`.search`), the report there in JAX (:mod:`.report`); and beside it the targets' eccentricity
(:mod:`.eccentricity`) and the rolling shutter (:mod:`.rolling_shutter`).

>>> res = jr.resect(cam, object_points, image_points)
>>> rvecs, tvecs = res.to_opencv()          # as cv2.solvePnP returns them
>>> res.motion().values                     # surge, sway, heave (m), roll, pitch, yaw (deg)
"""

from .options import AdjustmentOptions as AdjustmentOptions
from .result import Resection as Resection
from .solve import resect as resect

__all__ = ["AdjustmentOptions", "Resection", "resect"]
