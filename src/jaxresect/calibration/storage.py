"""The camera file of a calibration: OpenCV FileStorage (YAML or XML), written atomically.

Fields (``cv2.FileStorage`` and :meth:`jaxresect.Camera.load` read them as they are):

* ``image_width``, ``image_height``;
* ``camera_matrix`` (3x3) and ``distortion_coefficients`` (5x1, or 8x1 with ``--rational``),
  as OpenCV's calibration sample writes them;
* ``avg_reprojection_error``: RMS of a corner (px) over the used views;
* ``camera_matrix_std`` (3x3, the standard deviation of each element, zero where fixed) and
  ``distortion_std`` (the shape of ``distortion_coefficients``);
* ``intrinsics_covariance`` (9x9, or 12x12), in the order ``intrinsics_names``
  (``fx fy cx cy k1 k2 p1 p2 k3[ k4 k5 k6]``), the poses of the views marginalised;
* ``sigma0`` (px), ``nr_of_frames`` (used views), ``flags`` (the options, as text);
* ``view_names``, ``per_view_reprojection_errors`` (RMS px of each view, rejected ones too),
  ``view_used`` (1 used, 0 rejected), ``extrinsic_parameters`` (one row ``rvec, tvec`` per view,
  metres); ``blunder_corners`` (rows ``view, corner index``) when corners were left out.

:func:`read_covariance` reads the covariance back (for the uncertainty budget).
"""

from __future__ import annotations

import datetime
import os
from pathlib import Path

import cv2
import numpy as np

from ..io.fs import atomic_write

__all__ = ["write_calibration", "read_covariance", "optional_covariance"]


def _flags(model) -> str:
    on = [name for name, flag in (("fix_aspect", model.fix_aspect),
                                  ("zero_tangent", model.zero_tangent),
                                  ("rational", model.rational)) if flag]
    return " ".join(on) if on else "none"


def write_calibration(path: str | os.PathLike, cal, **meta) -> Path:
    """Write :class:`~.result.Calibration` ``cal`` to ``path`` (``.yml``, ``.yaml``, ``.xml``).

    ``meta``: extra scalar fields (e.g. ``pattern="chessboard:9x6"``, ``square_size=0.025``).
    """
    path = Path(path)
    if path.suffix.lower() not in (".yml", ".yaml", ".xml"):
        raise ValueError(f"{path}: a calibration is written as OpenCV FileStorage "
                         "(.yml, .yaml or .xml)")
    K_std = np.zeros((3, 3))
    s = dict(zip(cal.names, cal.std))
    K_std[0, 0], K_std[1, 1], K_std[0, 2], K_std[1, 2] = s["fx"], s["fy"], s["cx"], s["cy"]
    dist_std = np.asarray(cal.std[4:], float).reshape(-1, 1)

    def write(tmp: Path):
        fs = cv2.FileStorage(str(tmp), cv2.FILE_STORAGE_WRITE)
        fs.write("calibration_time",
                 datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"))
        fs.write("image_width", int(cal.image_size[0]))
        fs.write("image_height", int(cal.image_size[1]))
        for k, v in meta.items():
            fs.write(k, v if isinstance(v, str) else float(v))
        fs.write("flags", _flags(cal.model))
        fs.write("nr_of_frames", int(cal.used.sum()))
        fs.write("camera_matrix", np.asarray(cal.K, np.float64))
        fs.write("distortion_coefficients", np.asarray(cal.dist, np.float64).reshape(-1, 1))
        fs.write("avg_reprojection_error", float(cal.rms))
        fs.write("sigma0", float(cal.sigma0))
        fs.write("camera_matrix_std", K_std)
        fs.write("distortion_std", dist_std)
        fs.write("intrinsics_names", " ".join(cal.names))
        fs.write("intrinsics_covariance", np.asarray(cal.covariance, np.float64))
        fs.startWriteStruct("view_names", cv2.FileNode_SEQ)
        for n in cal.view_names:
            fs.write("", str(n))
        fs.endWriteStruct()
        fs.write("per_view_reprojection_errors",
                 np.nan_to_num(np.asarray(cal.per_view_rms, np.float64)).reshape(-1, 1))
        fs.write("view_used", np.asarray(cal.used, np.int32).reshape(-1, 1))
        fs.write("extrinsic_parameters", np.c_[cal.rvecs, cal.tvecs].astype(np.float64))
        if cal.blunders:
            fs.write("blunder_corners", np.asarray(cal.blunders, np.int32).reshape(-1, 2))
        fs.release()

    return atomic_write(path, write)


def read_covariance(path: str | os.PathLike) -> tuple[tuple[str, ...], np.ndarray]:
    """``(names, covariance)`` of the intrinsics from a camera file written by
    :func:`write_calibration`; one-line ``ValueError`` when the file has none."""
    return _covariance(Path(path), required=True)


def optional_covariance(path: str | os.PathLike):
    """``(names, covariance)`` from an OpenCV camera file (``.yml``, ``.yaml``, ``.xml``) that
    carries ``intrinsics_covariance``, or ``None`` when it has none (another calibration tool's
    file, or a ``.json`` camera file); a malformed covariance is a one-line ``ValueError``."""
    path = Path(path)
    if path.suffix.lower() not in (".yml", ".yaml", ".xml"):
        return None
    return _covariance(path, required=False)


def _covariance(path: Path, required: bool):
    if not path.exists():
        if not required:
            return None
        raise ValueError(f"{path}: camera file not found")
    try:
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    except (cv2.error, SystemError):
        if not required:
            return None
        raise ValueError(f"{path}: not a readable OpenCV FileStorage file") from None
    try:
        node = fs.getNode("intrinsics_covariance")
        if node.empty():
            if not required:
                return None
            raise ValueError(f"{path}: no field 'intrinsics_covariance' (calibrate with "
                             "'jaxresect calibrate' to get one)")
        cov = np.asarray(node.mat(), float)
        nnode = fs.getNode("intrinsics_names")
        names = tuple(nnode.string().split()) if not nnode.empty() else ()
    finally:
        fs.release()
    if cov.ndim != 2 or cov.shape[0] != cov.shape[1] or len(names) != cov.shape[0]:
        raise ValueError(f"{path}: field 'intrinsics_covariance' must be square, one row per "
                         "name in 'intrinsics_names'")
    return names, cov
