"""Reading and writing the project's files (``docs/conventions.md``): every file format
jaxresect reads or writes, one module per family.

* :mod:`.targets`: targets, CSV ``id,X,Y,Z`` (id is text; metres), optional sigmas and circles.
* :mod:`.observations`: observations, CSV ``frame,id,x,y`` (+ optional ``time``, ``quality``,
  ...), a target not visible in a frame having no row there; seeds, CSV ``id,x,y``.
* :mod:`.tables`: the poses / motion table, CSV, one row per frame, columns
  :data:`MOTION_COLUMNS` (+ extras), its pose columns (:func:`pose_columns`); frame times, CSV
  ``frame,time`` (:func:`read_times_csv`).
* :mod:`.export`: the motion table as NumPy ``.npz`` or MATLAB ``.mat`` (:func:`export_motion`,
  :func:`read_motion`).
* :mod:`.residuals`: residuals, CSV ``frame,id,res_x,res_y,outlier`` (``residuals.csv``).
* :mod:`.records`: other instruments' records, a position sensor's ``time,X,Y,Z``
  (:class:`SensorRecord`), a wave probe's ``time,elevation`` (:class:`WaveRecord`), both on
  :func:`read_numeric_csv`.
* :mod:`.design`: the design study's ``sigmas.csv`` and ``design.json``.
* :mod:`.simulation`: the simulator's ``hidden.csv`` and ``scene.json``.
* :mod:`._csv`: the CSV layer under all of them (:func:`csv_rows`, :func:`csv_number`).

Camera files are the camera's (:meth:`jaxresect.camera.Camera.save` / ``load``; a calibration's
OpenCV FileStorage, :mod:`jaxresect.calibration.storage`); JSON is written by one writer
(``null`` for NaN, :mod:`jaxresect.io.json`).

Every reader names the file, the line and the column of the first problem it finds, in one line
(``ValueError``).  Every writer is atomic.
"""

from ._csv import csv_number, csv_rows
from .design import read_design_summary, read_sigmas, write_design_summary, write_sigmas
from .export import COLUMN_UNITS, EXPORT_FORMATS, column_unit, export_motion, read_motion
from .observations import (
    Observations,
    read_observations,
    read_seeds,
    write_observations,
    write_seeds,
)
from .records import (
    SensorRecord,
    WaveRecord,
    read_numeric_csv,
    read_sensor,
    read_wave_record,
    write_sensor,
    write_wave_record,
)
from .residuals import Residuals, read_residuals, write_residuals
from .simulation import Hidden, read_hidden, read_scene, write_hidden, write_scene
from .tables import (
    DEFAULT_FPS,
    MOTION_COLUMNS,
    pose_columns,
    read_table,
    read_times_csv,
    write_table,
)
from .targets import (
    CIRCLE_COLUMNS,
    SIGMA_COLUMNS,
    read_surveyed_targets,
    read_target_circles,
    read_targets,
    write_targets,
)

__all__ = [
    "DEFAULT_FPS",
    "MOTION_COLUMNS",
    "Observations",
    "read_targets",
    "read_surveyed_targets",
    "read_target_circles",
    "CIRCLE_COLUMNS",
    "SIGMA_COLUMNS",
    "write_targets",
    "read_observations",
    "write_observations",
    "read_seeds",
    "write_seeds",
    "pose_columns",
    "write_table",
    "read_table",
    "read_times_csv",
    "export_motion",
    "read_motion",
    "EXPORT_FORMATS",
    "COLUMN_UNITS",
    "column_unit",
    "Residuals",
    "read_residuals",
    "write_residuals",
    "csv_rows",
    "csv_number",
    "read_numeric_csv",
    "SensorRecord",
    "read_sensor",
    "write_sensor",
    "WaveRecord",
    "read_wave_record",
    "write_wave_record",
    "write_sigmas",
    "read_sigmas",
    "write_design_summary",
    "read_design_summary",
    "Hidden",
    "write_hidden",
    "read_hidden",
    "write_scene",
    "read_scene",
]
