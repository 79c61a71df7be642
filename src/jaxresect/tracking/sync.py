"""A sync mark: the times an LED in the image switches, to a fraction of a frame.

Each image row integrates the light over its exposure window.  In the frame during which the
LED switches, its brightness is the fraction of that window the LED was on, so the switching
time follows from the brightness between the off and on levels:

    rising:  t_switch = t_row + e / 2 - f e        falling: t_switch = t_row - e / 2 + f e

with ``f`` the on-fraction, ``e`` the exposure time (default the full frame interval, a 360
degree shutter) and ``t_row = t_frame + readout * y / height`` the time of the LED's row.  A
switch that falls between two exposures (``e`` shorter than the interval) leaves no partial
frame; it is then placed mid-gap with the gap's uniform sigma.

Use: ``sampler = LedSampler(x, y, r)``; ``source.add_tap(sampler)`` before tracking (the frames
are read once); then ``sampler.result(source).as_dict()`` for ``summary.json``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .._rows import row_delay

__all__ = ["LedSampler", "LedSwitch", "SyncResult", "parse_led_spec", "find_switches"]


def parse_led_spec(spec: str) -> tuple[float, float, float]:
    """``"X,Y,R"`` (pixels) -> floats; one-line ``ValueError`` naming ``--sync-led``."""
    try:
        x, y, r = (float(v) for v in str(spec).split(","))
    except ValueError:
        raise ValueError(f"argument '--sync-led': expected X,Y,R in pixels, got {spec!r}") \
            from None
    if not (np.isfinite([x, y, r]).all() and r > 0):
        raise ValueError(f"argument '--sync-led': R must be positive and X, Y finite, got {spec!r}")
    return x, y, r


class LedSampler:
    """A frame tap: the mean grey level inside the disc ``(x, y, r)`` of every frame."""

    def __init__(self, x: float, y: float, r: float):
        self.x, self.y, self.r = float(x), float(y), float(r)
        self.values: dict[int, float] = {}
        self._mask = None

    def __call__(self, index: int, frame: np.ndarray) -> None:
        h, w = frame.shape[:2]
        x0, x1 = int(max(0, np.floor(self.x - self.r))), int(min(w, np.ceil(self.x + self.r) + 1))
        y0, y1 = int(max(0, np.floor(self.y - self.r))), int(min(h, np.ceil(self.y + self.r) + 1))
        if x1 <= x0 or y1 <= y0 or not (0 <= self.x < w and 0 <= self.y < h):
            raise ValueError(f"argument '--sync-led': the disc ({self.x:g}, {self.y:g}, "
                             f"{self.r:g}) is outside the {w}x{h} image")
        if 2 * self.r > min(w, h):
            raise ValueError(f"argument '--sync-led': the disc's radius {self.r:g} px is larger "
                             f"than the {w}x{h} image; give the LED's own disc")
        if self._mask is None or self._mask[0] != (x0, y0, x1, y1):
            yy, xx = np.mgrid[y0:y1, x0:x1]
            inner = (xx - self.x) ** 2 + (yy - self.y) ** 2 <= (0.75 * self.r) ** 2
            if not inner.any():
                inner = (xx - self.x) ** 2 + (yy - self.y) ** 2 <= self.r ** 2 + 0.5
            self._mask = ((x0, y0, x1, y1), inner)
        patch = frame[y0:y1, x0:x1].astype(np.float32)
        grey = patch.mean(-1) if patch.ndim == 3 else patch
        self.values[int(index)] = float(grey[self._mask[1]].mean())

    def result(self, source, exposure: float | None = None, readout: float = 0.0,
               height: int | None = None) -> SyncResult:
        """The switches, with frame times from ``source`` (a :class:`.video.FrameSource`)."""
        ks = np.array(sorted(self.values))
        if ks.size == 0:
            raise ValueError("sync LED: no frame was sampled (was the tap added before "
                             "tracking?)")
        t = np.array([source.time(int(k)) for k in ks])
        v = np.array([self.values[int(k)] for k in ks])
        h = height if height is not None else source.size[1]
        return find_switches(ks, t, v, y=self.y, height=h, exposure=exposure, readout=readout,
                             led=(self.x, self.y, self.r))


@dataclass(frozen=True)
class LedSwitch:
    """One switch: ``time`` (seconds, the frames' clock), ``sigma`` (s), ``direction``
    (``"on"``/``"off"``), ``frame`` (the partial frame, or the first frame after the switch),
    ``partial`` (whether a frame saw part of it; else it fell between exposures)."""

    time: float
    sigma: float
    direction: str
    frame: int
    partial: bool


@dataclass(frozen=True)
class SyncResult:
    """The switches of the sync LED and the levels they were measured against."""

    led: tuple
    switches: list = field(default_factory=list)
    levels: tuple = (float("nan"), float("nan"))
    noise: float = float("nan")
    exposure: float = float("nan")
    readout: float = 0.0

    def as_dict(self) -> dict:
        """JSON-ready (``summary.json``'s ``"sync_led"``)."""
        return {"led": {"x": self.led[0], "y": self.led[1], "r": self.led[2]},
                "exposure_s": self.exposure, "readout_s": self.readout,
                "levels": {"off": self.levels[0], "on": self.levels[1]},
                "noise_level": self.noise,
                "switches": [{"time": s.time, "sigma": s.sigma, "direction": s.direction,
                              "frame": s.frame, "partial": s.partial} for s in self.switches]}

    def lines(self) -> list[str]:
        if not self.switches:
            return [f"sync LED at ({self.led[0]:g}, {self.led[1]:g}): no switch found"]
        return [f"sync LED {s.direction} at {s.time:.4f} s (+- {s.sigma * 1e3:.2f} ms, frame "
                f"{s.frame})" for s in self.switches]


def find_switches(frames, times, values, *, y: float, height: int,
                  exposure: float | None = None, readout: float = 0.0,
                  led=(np.nan, np.nan, np.nan), min_contrast: float = 20.0) -> SyncResult:
    """The LED's switches from its per-frame mean level (see the module docstring).

    ``exposure`` defaults to the median frame interval; ``min_contrast`` (8-bit levels) is the
    least on/off difference that counts as an LED (below it: no switches).
    """
    k = np.asarray(frames)
    t = np.asarray(times, float)
    v = np.asarray(values, float)
    dt = np.diff(t)
    interval = float(np.median(dt)) if dt.size else float("nan")
    e = float(exposure) if exposure is not None else interval
    if v.size < 2 or not np.isfinite(t).all():
        return SyncResult(led=tuple(led), exposure=e, readout=readout)
    lo, hi = np.percentile(v, 5), np.percentile(v, 95)
    if hi - lo < min_contrast:
        return SyncResult(led=tuple(led), levels=(float(lo), float(hi)), exposure=e,
                          readout=readout)
    # plateau levels and their noise from the clearly-off / clearly-on frames
    mid = 0.5 * (lo + hi)
    off_v, on_v = v[v < lo + 0.1 * (hi - lo)], v[v > hi - 0.1 * (hi - lo)]
    off, on = float(np.median(off_v)), float(np.median(on_v))
    noise = float(np.sqrt(0.5 * (np.var(off_v) + np.var(on_v))))
    f = np.clip((v - off) / (on - off), 0.0, 1.0)
    state = v > mid
    t_row = t + row_delay(y, height, readout)
    switches = []
    i = 0
    n = v.size
    while i < n - 1:
        # a change of state between the last clear frame before and the first clear after
        j = i + 1
        while j < n and 0.05 < f[j] < 0.95:
            j += 1
        if j >= n:
            break
        if state[j] == state[i] or not (f[i] <= 0.05 or f[i] >= 0.95):
            i = j
            continue
        rising = bool(state[j])
        partial = list(range(i + 1, j))
        if partial:
            est = [(t_row[m] + e / 2 - f[m] * e) if rising else (t_row[m] - e / 2 + f[m] * e)
                   for m in partial]
            ts = float(np.mean(est))
            sig = float(e * noise / (on - off) / np.sqrt(len(partial)))
            frame = int(k[partial[0]])
        else:  # between the exposure windows of frames i and j
            a, b = t_row[i] + e / 2, t_row[j] - e / 2
            if b < a:  # the windows overlap or touch: the switch is where they meet
                a = b = 0.5 * (a + b)
            ts, frame = 0.5 * (a + b), int(k[j])
            sig = float(max((b - a) / np.sqrt(12), e * noise / (on - off)))
        switches.append(LedSwitch(time=ts, sigma=sig, direction="on" if rising else "off",
                                  frame=frame, partial=bool(partial)))
        i = j
    return SyncResult(led=tuple(led), switches=switches, levels=(off, on), noise=noise,
                      exposure=e, readout=readout)
