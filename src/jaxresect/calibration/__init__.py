"""Camera calibration from board views: a JAX bundle adjustment with OpenCV's camera model.

* :func:`calibrate` -- intrinsics, their covariance and per-view errors from board corners;
* :func:`calibrate_rig` -- a rig of cameras: every camera's intrinsics and its pose relative
  to camera 0, by one joint adjustment (``cv2.stereoCalibrate``'s problem, for N cameras);
* :func:`detect_views` / :func:`select_views` -- corners from photos or a video, and a
  well-spread subset of many views;
* :func:`write_calibration` / :func:`read_covariance` -- the OpenCV FileStorage camera file;
* :func:`plot_calibration` -- corner coverage of the image and per-view errors.

See ``docs/calibration.md``.
"""

from .adjustment import Adjusted as Adjusted
from .adjustment import BoardViews as BoardViews
from .adjustment import adjust as adjust
from .model import INTRINSIC_NAMES as INTRINSIC_NAMES
from .model import Model as Model
from .options import CalibrationOptions as CalibrationOptions
from .result import Calibration as Calibration
from .result import RejectedView as RejectedView
from .rig import RigCalibration as RigCalibration
from .rig import calibrate_rig as calibrate_rig
from .solve import calibrate as calibrate
from .storage import read_covariance as read_covariance
from .storage import write_calibration as write_calibration

__all__ = ["Adjusted", "Calibration", "CalibrationOptions", "INTRINSIC_NAMES", "Model",
           "RejectedView", "RigCalibration", "adjust", "calibrate", "calibrate_rig",
           "read_covariance", "write_calibration"]
