"""``jaxresect report RUN_DIR``: figures, statistics, RAOs and the sensor comparison as HTML."""

from __future__ import annotations

import re
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from ..report import ReportOptions


def _triple(text: str) -> tuple[float, float, float]:
    try:
        v = tuple(float(x) for x in text.split(","))
    except ValueError:
        v = ()
    if len(v) != 3:
        import argparse

        raise argparse.ArgumentTypeError(f"expected X,Y,Z (three numbers), got {text!r}")
    return v


def _window(text: str) -> tuple[float | None, float | None]:
    parts = text.split(",")
    try:
        if len(parts) != 2:
            raise ValueError
        lo, hi = (float(p) if p.strip() else None for p in parts)
    except ValueError:
        import argparse

        raise argparse.ArgumentTypeError(f"expected T0,T1 in seconds (either may be empty), "
                                         f"got {text!r}") from None
    return lo, hi


def _dofs(text: str) -> list[str]:
    from ..analysis import DOFS  # here, not at the top: --help must not load the analysis

    items = [t.strip() for t in text.split(",") if t.strip()]
    bad = [t for t in items if t not in DOFS]
    if bad or not items:
        import argparse

        raise argparse.ArgumentTypeError(f"expected degrees of freedom among {', '.join(DOFS)}, "
                                         f"got {text!r}")
    return items


def register(sub):
    p = sub.add_parser(
        "report", help="build report.html (figures, statistics, RAO, sensor comparison)",
        description="Build report.html with PNG figures and analysis.json from a run directory "
                    "of 'jaxresect run': 6DOF time series with sigma bands, statistics, spectra, "
                    "reprojection residuals, the tracking overlay; harmonic fits and RAOs with "
                    "--period / --waves / --wave-amplitude; free decay with --decay; the "
                    "comparison with a total station with --sensor.")
    p.add_argument("run_dir", metavar="RUN_DIR", help="run directory (with motion.csv)")
    p.add_argument("--waves", metavar="WAVES.csv",
                   help="wave record CSV time,elevation (s on the video clock, m)")
    p.add_argument("--period", type=float, metavar="S",
                   help="wave period for the harmonic fit (s; default with --waves: its peak)")
    p.add_argument("--wave-amplitude", type=float, metavar="M",
                   help="regular-wave amplitude (m, half the height) for RAOs without --waves")
    p.add_argument("--wave-phase", type=float, default=0.0, metavar="DEG",
                   help="phase of the given regular wave at --t-ref (deg; default 0: a crest)")
    p.add_argument("--t-ref", type=float, default=0.0, metavar="S",
                   help="time origin of the phases (s; default 0)")
    p.add_argument("--window", type=_window, metavar="T0,T1",
                   help="analyse only T0 <= t <= T1 seconds (e.g. the steady state; either end "
                        "may be left empty)")
    p.add_argument("--harmonics", type=int, default=1, metavar="N",
                   help="number of harmonics fitted (default 1)")
    p.add_argument("--decay", type=_dofs, default=[], metavar="DOF[,DOF]",
                   help="analyse these degrees of freedom as free-decay tests")
    p.add_argument("--decay-start", type=float, metavar="S",
                   help="release time of the decay test (s; default: detected)")
    p.add_argument("--sensor", metavar="TOTALSTATION.csv",
                   help="independent sensor CSV time,X,Y,Z (its clock, its frame, m)")
    p.add_argument("--prism", type=_triple, metavar="X,Y,Z",
                   help="structure coordinates of the sensor's prism (m; default: the origin)")
    p.add_argument("--fit-prism", action="store_true",
                   help="also fit the prism's structure coordinates")
    p.add_argument("--sensor-transform", metavar="T.json",
                   help="given transform structure -> sensor frame {rotation, translation} "
                        "(default: fitted to the data)")
    p.add_argument("--clock-offset", type=float, metavar="S",
                   help="given clock offset t_sensor - t_video (s; default: cross-correlation)")
    p.add_argument("--max-offset", type=float, metavar="S",
                   help="search the clock offset within +-S seconds")
    p.add_argument("--sensor-sigma", type=float, metavar="M",
                   help="sensor noise per axis (m) for the expected RMSE")
    p.add_argument("--export", action="append", choices=("npz", "mat"), default=[],
                   help="also write motion.npz / motion.mat (repeatable)")
    p.add_argument("--fps", type=float, help="frame rate when the run does not record it")
    p.add_argument("--out", metavar="DIR", help="output directory (default: RUN_DIR)")
    p.set_defaults(func=run)


_FLAGS = {"waves": "--waves", "sensor": "--sensor", "period": "--period",
          "wave_amplitude": "--wave-amplitude", "wave_phase_deg": "--wave-phase",
          "t_ref": "--t-ref", "n_harmonics": "--harmonics", "prism": "--prism",
          "sensor_transform": "--sensor-transform", "clock_offset": "--clock-offset",
          "max_offset": "--max-offset", "fit_prism": "--fit-prism",
          "sensor_sigma": "--sensor-sigma", "decay": "--decay", "decay_start": "--decay-start",
          "export": "--export", "window": "--window", "fps": "--fps"}
"""A field of :class:`~jaxresect.ReportOptions` -> the option that sets it."""


def report_options(args) -> ReportOptions:
    """The :class:`~jaxresect.ReportOptions` of the parsed options, checked before anything is
    read or written; a ``ValueError`` names the option (``argument --period: ...``)."""
    from ..report import ReportOptions  # here, not at the top: --help must not load JAX

    try:
        return ReportOptions(
            waves=args.waves, sensor=args.sensor, period=args.period,
            wave_amplitude=args.wave_amplitude, wave_phase_deg=args.wave_phase, t_ref=args.t_ref,
            n_harmonics=args.harmonics, prism=args.prism, sensor_transform=args.sensor_transform,
            clock_offset=args.clock_offset, max_offset=args.max_offset, fit_prism=args.fit_prism,
            sensor_sigma=args.sensor_sigma, decay=args.decay, decay_start=args.decay_start,
            export=args.export, window=args.window, fps=args.fps)
    except ValueError as exc:
        raise ValueError(re.sub(r"'(\w+)'", lambda m: _FLAGS.get(m[1], m[0]), str(exc))) from None


def run(args) -> int:
    from ..io.fs import check_output_dir
    from ..report import build_report

    options = report_options(args)
    check_output_dir(args.out if args.out is not None else args.run_dir, force=True)
    path = build_report(args.run_dir, options, out=args.out)
    print(f"report: {path}")
    return 0
