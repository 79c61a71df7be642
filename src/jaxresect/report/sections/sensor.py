"""The comparison with an independent sensor (a total station tracking a prism): clock offset,
transformation, agreement per axis."""

from __future__ import annotations

import html

import numpy as np

from ...analysis import RigidTransform, SensorRecord, compare_with_sensor
from ...plots import plot_bland_altman, plot_clock_offset, plot_sensor_timeseries
from ..markup import number, table
from ..options import ReportOptions
from ..page import Figures, Section
from ..run import RunData

__all__ = ["sensor_section"]


def sensor_section(figures: Figures, run: RunData, options: ReportOptions, rec: SensorRecord,
                   transform: RigidTransform | None) -> Section:
    """The whole record compared with ``rec`` (prism, clock offset, transform and noise from
    ``options``; ``transform`` read from ``options.sensor_transform``); ``analysis.json``'s
    ``sensor``."""
    o = options
    origin = _origin(run.summary)
    prism_given = o.prism is not None
    comp = compare_with_sensor(run.series, rec, prism=o.prism if prism_given else origin,
                               origin=origin, transform=transform, clock_offset=o.clock_offset,
                               max_offset=o.max_offset, fit_prism=o.fit_prism,
                               sensor_sigma=o.sensor_sigma)
    results = {"sensor": comp.as_dict()}
    body = (f"<p>Sensor record <code>{html.escape(str(rec.path))}</code>: {len(rec.time)} "
            f"samples at {number(rec.rate)} Hz; {len(comp.time)} compared. Prism at structure "
            f"coordinates ({', '.join(number(v) for v in comp.prism)}) m"
            + ("" if prism_given else " (not given: the reference point was used)")
            + (" (fitted)" if o.fit_prism else "") + ".</p>")
    c = comp.clock
    if c is not None:
        body += (f"<p>Clock offset (t_sensor − t_video) by cross-correlation: "
                 f"<b>{c.offset:.4f} s</b> ± {number(c.offset_std, 2)} s (peak correlation "
                 f"{c.peak_correlation:.4f}; coarse {c.coarse_offset:.4f} s).</p>")
        if c.ambiguous:
            body += (f'<p class="warn">The offset is ambiguous: {c.second_offset:.3f} s fits '
                     "almost as well (periodic motion?). Give --max-offset or --clock-offset.</p>")
    else:
        body += f"<p>Clock offset (given): {comp.clock_offset:.4f} s.</p>"
    Tm = comp.transform
    body += (f"<p>Transformation structure reference → sensor frame "
             f"({'fitted to these data' if comp.transform_fitted else 'given'}): rotation "
             f"{number(Tm.angle_deg)}°, translation "
             f"({', '.join(number(v, 6) for v in Tm.translation)}) m.</p>")
    rows = []
    for ax, a in comp.axes.items():
        rows.append([ax, str(a.n), number(a.bias * 1000, 3), number(a.sd * 1000, 3),
                     number(a.rmse * 1000, 3), number(a.expected_rmse * 1000, 3),
                     number(a.correlation, 5),
                     f"{number(a.loa_low * 1000, 3)} … {number(a.loa_high * 1000, 3)}"])
    body += table(["axis", "n", "bias [mm]", "sd [mm]", "RMSE [mm]", "expected RMSE [mm]",
                   "correlation", "95 % LoA [mm]"], rows)
    exp_note = ("the video's sigmas" + (f" and the sensor noise {number(o.sensor_sigma * 1000)} mm"
                                        if o.sensor_sigma is not None else
                                        " only (give --sensor-sigma for the sensor's part)"))
    body += (f'<p class="note">3D RMSE {number(comp.rmse_3d * 1000, 3)} mm. Expected RMSE: from '
             f"{exp_note}. Axes are those of the structure reference (X surge, Y sway, Z heave)"
             + ("; with a fitted transformation the biases are zero by construction." if
                comp.transform_fitted else ".") + "</p>")
    body += figures(plot_sensor_timeseries(comp), "sensor_timeseries",
                    "Prism displacement from the video and from the sensor, and their "
                    "difference.")
    body += figures(plot_bland_altman(comp), "bland_altman",
                    "Bland-Altman: difference against mean, bias and 95 % limits of "
                    "agreement per axis.")
    if c is not None:
        body += figures(plot_clock_offset(c), "clock_offset",
                        "Cross-correlation score against the trial clock offset.")
    return Section("sensor", "Comparison with the independent sensor", body, results)


def _origin(summary: dict) -> np.ndarray:
    """The run's reference point of the translations (``summary.json``'s ``origin``; zero
    without a usable one)."""
    o = summary.get("origin")
    if isinstance(o, dict):
        o = [o.get(k, o.get(k.lower())) for k in ("X", "Y", "Z")]
    try:
        a = np.asarray(o, float).reshape(3)
        if np.all(np.isfinite(a)):
            return a
    except (TypeError, ValueError):
        pass
    return np.zeros(3)
