"""The run report: figures (PNG) and a self-contained HTML page from a run directory.

A run directory (written by ``jaxresect run``) holds ``motion.csv`` (the motion table; with
smoothing also the per-frame ``raw_*`` columns), and optionally ``residuals.csv``
(``frame,id,res_x,res_y,outlier``, pixels, observed minus model), ``summary.json``,
``observations.csv`` and ``overlay.png`` (tracking contact sheet).  :func:`build_report` writes
into the output directory (default: the run directory)

* ``report.html`` -- the page, linking the figures by relative paths;
* ``figures/*.png`` -- every figure;
* ``analysis.json`` -- every number on the page (statistics, spectral peaks, harmonic fits and
  RAOs, free decay, sensor comparison), NaN as ``null``;
* ``motion.npz`` / ``motion.mat`` when asked (``export``).

Everything is written atomically, the page last.  What to analyse is a
:class:`ReportOptions`, checked when it is made::

    build_report("runs/test07", ReportOptions(waves="probe.csv", period=2.5))

The modules: ``options`` (:class:`ReportOptions`), ``inputs`` (the files the options name,
:func:`check_report_inputs`), ``run`` (:class:`RunData`, :func:`load_run`), ``sections`` (one
module per part of the page, each returning a ``Section``), ``page`` (sections and figures to
HTML), ``publish`` (written aside, moved into place), ``build`` (:func:`build_report`).
"""

from ..io import Residuals as Residuals
from ..io import read_residuals as read_residuals
from .build import build_report as build_report
from .inputs import check_report_inputs as check_report_inputs
from .options import ReportOptions as ReportOptions
from .run import RunData as RunData
from .run import load_run as load_run

__all__ = ["build_report", "ReportOptions", "check_report_inputs", "load_run", "RunData",
           "Residuals", "read_residuals"]
