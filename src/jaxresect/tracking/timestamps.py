"""Frame times: the container's presentation time stamps, a times file, and what they say.

A camera's frames are not at ``index / fps``: phones record variable frame rate, cameras drop or
duplicate frames under load.  The container's presentation time stamps (PTS) are the truth.

* :func:`container_times` reads every frame's PTS with PyAV by demuxing the packets (no
  decoding; sorted, so B-frame reordering does not matter), in seconds from the first frame.
* :func:`read_times_csv` (from :mod:`jaxresect.io`) reads a ``frame,time`` file (``--times
  times.csv``) for image sequences.
* :func:`analyse_times` finds dropped frames (an interval of about two or more nominal
  intervals), duplicated frames (an interval under half of one) and variable frame rate, and
  returns a :class:`TimingReport` (``as_dict()`` for ``summary.json``, ``warnings()`` for the
  console).

OpenCV's ``CAP_PROP_POS_MSEC`` (read after each ``cap.read()``) is the fallback when PyAV is not
installed; on FFmpeg-backed OpenCV 5.1 it agreed with PyAV's PTS to 1 microsecond on MKV and MP4
files with jittered and dropped frames (``docs/time.md``), but its ``CAP_PROP_FRAME_COUNT`` is an
estimate from the duration (60 for a 57-frame MKV) and is not used to detect truncation.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field

import numpy as np

from ..io import read_times_csv  # re-exported: io owns the format

__all__ = ["ContainerTimes", "TimingReport", "analyse_times", "container_times", "time_summary",
           "read_times_csv", "have_pyav"]


def have_pyav() -> bool:
    """Whether PyAV (``import av``) is available."""
    try:
        import av  # noqa: F401
    except ImportError:
        return False
    return True


RAW_STREAM_FORMATS = frozenset({"mjpeg", "h264", "hevc", "m4v", "mpegvideo", "rawvideo",
                                "image2pipe", "jpeg_pipe", "mjpeg_2000", "vc1", "dirac"})
"""FFmpeg's names for a bare video stream without a container (a file whose header is lost)."""


@dataclass(frozen=True)
class ContainerTimes:
    """Presentation times of a video's frames, as the container stores them.

    Attributes
    ----------
    times : ``(N,)`` seconds of every frame, from the first frame's PTS (frame 0 at 0).
    start : the first frame's PTS in seconds (the container's own clock).
    time_base : seconds per PTS tick (the resolution of the time stamps).
    declared_frames : frames the container's header declares (``None`` if it does not say).
    nominal_fps : the stream's declared (average or guessed) frame rate, ``None`` if absent.
    format : the container format FFmpeg found (``"avi"``, ``"mov,mp4,..."``; a raw stream's
        codec such as ``"mjpeg"`` when the file has no container header left).
    """

    times: np.ndarray
    start: float
    time_base: float
    declared_frames: int | None
    nominal_fps: float | None
    format: str = ""

    @property
    def raw_stream(self) -> bool:
        """FFmpeg read a bare elementary stream: no container, so no recorded frame rate or
        time stamps (FFmpeg then assumes 25 fps)."""
        return self.format.split(",")[0] in RAW_STREAM_FORMATS


def container_times(path: str | os.PathLike) -> ContainerTimes:
    """Every frame's presentation time stamp, read with PyAV (packets only, no decoding).

    Raises ``ValueError`` (one line naming the file) if PyAV is missing, the file cannot be
    opened, it has no video stream, or a packet has no time stamp.
    """
    try:
        import av
    except ImportError:
        raise ValueError(f"{path}: PyAV is not installed (pip install av); cannot read the "
                         "container's time stamps") from None
    try:
        container = av.open(str(path))
    except Exception as exc:  # av.error.* (FFmpeg's reasons)
        raise ValueError(f"{path}: cannot open the container ({exc})") from None
    try:
        if not container.streams.video:
            raise ValueError(f"{path}: no video stream in the container")
        vs = container.streams.video[0]
        tb = float(vs.time_base)
        pts = []
        try:
            for pkt in container.demux(vs):
                if pkt.size == 0:  # the flush packet at the end
                    continue
                p = pkt.pts if pkt.pts is not None else pkt.dts
                if p is None:
                    raise ValueError(f"{path}: a video packet has no time stamp")
                pts.append(int(p))
        except av.error.FFmpegError:
            pass  # a truncated file: keep the packets read so far
        if not pts:
            raise ValueError(f"{path}: the video stream has no packets")
        pts_arr = np.sort(np.asarray(pts, np.int64))
        declared = int(vs.frames) if vs.frames and vs.frames > 0 else None
        rate = vs.average_rate or vs.guessed_rate
        fps = float(rate) if rate and 0 < float(rate) < 10_000 else None
        return ContainerTimes(times=(pts_arr - pts_arr[0]) * tb, start=float(pts_arr[0] * tb),
                              time_base=tb, declared_frames=declared, nominal_fps=fps,
                              format=str(container.format.name))
    finally:
        container.close()


@dataclass(frozen=True)
class TimingReport:
    """What the frame times say about the recording.

    Attributes
    ----------
    source : where the times came from: ``"pts"`` (container, PyAV), ``"pos_msec"`` (OpenCV),
        ``"file"`` (``--times``), ``"fps"`` (``index / fps``), ``"none"``.
    n_frames : frames analysed.  duration : last minus first time, seconds.
    nominal_fps : the declared rate (or the override); ``None`` if unknown.
    median_fps : ``1 / median interval``.
    interval_ms : ``(min, median, max)`` frame interval, milliseconds.
    jitter_ms : standard deviation of the regular intervals (without drops and duplicates), ms.
    dropped : ``[(frame, missing), ...]``: ``missing`` frames are missing just before ``frame``
        (its interval is about ``missing + 1`` nominal intervals).
    duplicated : frames whose interval is under half the nominal one (0 for a repeated PTS).
    variable_frame_rate : the regular intervals vary beyond the time stamps' resolution (more
        than 2 % or two ticks), or frames were dropped or duplicated.
    declared_frames, decoded_frames : the container's declared count and the frames decoded.
    truncated : fewer frames decoded than the container declares or holds.
    """

    source: str
    n_frames: int
    duration: float
    nominal_fps: float | None
    median_fps: float | None
    interval_ms: tuple[float, float, float] | None
    jitter_ms: float | None
    dropped: list = field(default_factory=list)
    duplicated: list = field(default_factory=list)
    variable_frame_rate: bool = False
    declared_frames: int | None = None
    decoded_frames: int | None = None
    truncated: bool = False
    guessed_rate: str | None = None
    """Why the frame rate is a guess (a video without its container header), or None."""

    @property
    def n_dropped(self) -> int:
        return int(sum(m for _, m in self.dropped))

    def as_dict(self) -> dict:
        """JSON-ready (``summary.json``'s ``"timing"``)."""
        return {
            "source": self.source, "n_frames": self.n_frames, "duration_s": self.duration,
            "nominal_fps": self.nominal_fps, "median_fps": self.median_fps,
            "interval_ms": list(self.interval_ms) if self.interval_ms else None,
            "jitter_ms": self.jitter_ms, "variable_frame_rate": self.variable_frame_rate,
            "n_dropped": self.n_dropped,
            "dropped": [{"before_frame": int(f), "missing": int(m)} for f, m in self.dropped],
            "n_duplicated": len(self.duplicated),
            "duplicated": [int(f) for f in self.duplicated],
            "declared_frames": self.declared_frames, "decoded_frames": self.decoded_frames,
            "truncated": self.truncated,
        }

    def warnings(self) -> list[str]:
        """One line per problem (empty for a clean constant-rate recording)."""
        out = [] if self.guessed_rate is None else [self.guessed_rate]
        if self.dropped:
            where = ", ".join(f"{m} before frame {f}" for f, m in self.dropped[:5])
            more = "" if len(self.dropped) <= 5 else f" (+{len(self.dropped) - 5} more gaps)"
            out.append(f"{self.n_dropped} dropped frame(s) by the time stamps: {where}{more}")
        if self.duplicated:
            where = ", ".join(str(f) for f in self.duplicated[:5])
            out.append(f"{len(self.duplicated)} duplicated frame(s) (interval under half the "
                       f"nominal): frame {where}{'...' if len(self.duplicated) > 5 else ''}")
        if self.variable_frame_rate and not (self.dropped or self.duplicated):
            lo, med, hi = self.interval_ms
            out.append(f"variable frame rate: intervals {lo:.2f}..{hi:.2f} ms (median {med:.2f},"
                       f" jitter {self.jitter_ms:.2f} ms); the time column holds the true times")
        if self.truncated:
            out.append(f"truncated video: {self.decoded_frames} frames decoded, the container "
                       f"declares {self.declared_frames}")
        return out


def analyse_times(times, frames=None, *, source: str = "pts", nominal_fps: float | None = None,
                  resolution: float = 0.0, declared_frames: int | None = None,
                  decoded_frames: int | None = None,
                  guessed_rate: str | None = None) -> TimingReport:
    """Dropped / duplicated frames and variable frame rate from per-frame ``times`` (seconds).

    ``frames`` are the frame indices (default ``0..N-1``); ``nominal_fps`` the declared rate
    (default: from the median interval, which is robust to a few drops); ``resolution`` the
    time stamps' tick (seconds), below which interval differences are not variation.
    ``declared_frames`` / ``decoded_frames`` flag a truncated video when the second is smaller;
    ``guessed_rate`` says why the times are a guess (a warning of its own).
    """
    t = np.asarray(times, float)
    n = int(t.size)
    frames = np.arange(n) if frames is None else np.asarray(frames)
    trunc = (declared_frames is not None and decoded_frames is not None
             and decoded_frames < declared_frames)
    base = dict(source=source, n_frames=n, declared_frames=declared_frames,
                decoded_frames=decoded_frames, truncated=bool(trunc), guessed_rate=guessed_rate)
    if n < 2 or not np.isfinite(t).all():
        return TimingReport(duration=float(t[-1] - t[0]) if n > 1 else 0.0,
                            nominal_fps=nominal_fps, median_fps=None, interval_ms=None,
                            jitter_ms=None, **base)
    dt = np.diff(t)
    med = float(np.median(dt))
    nominal = 1.0 / nominal_fps if nominal_fps else med
    if med > 0 and abs(med - nominal) > 0.25 * nominal:  # a wrong declared rate: trust the data
        nominal = med
    if nominal <= 0:  # every frame at the same time: all duplicates
        return TimingReport(duration=0.0, nominal_fps=nominal_fps, median_fps=None,
                            interval_ms=(0.0, 0.0, 0.0), jitter_ms=0.0,
                            duplicated=[int(f) for f in frames[1:]],
                            variable_frame_rate=True, **base)
    ratio = dt / nominal
    gap = ratio > 1.5
    dup = ratio < 0.5
    dropped = [(int(frames[i + 1]), int(max(1, round(ratio[i]) - 1))) for i in np.flatnonzero(gap)]
    duplicated = [int(frames[i + 1]) for i in np.flatnonzero(dup)]
    regular = dt[~gap & ~dup]
    jitter = float(np.std(regular)) if regular.size else 0.0
    spread = float(np.ptp(regular)) if regular.size else 0.0
    variable = bool(dropped or duplicated or spread > max(0.02 * nominal, 2.0 * resolution))
    return TimingReport(duration=float(t[-1] - t[0]), nominal_fps=nominal_fps,
                        median_fps=1.0 / med if med > 0 else None,
                        interval_ms=(float(dt.min() * 1e3), med * 1e3, float(dt.max() * 1e3)),
                        jitter_ms=jitter * 1e3, dropped=dropped, duplicated=duplicated,
                        variable_frame_rate=variable, **base)


def time_summary(source, led=None, *, readout: float = 0.0,
                 exposure: float | None = None) -> dict:
    """``summary.json``'s time section after the frames were read: ``{"timing": ...}`` from
    ``source.timing()`` (a :class:`~.video.FrameSource`), plus ``"sync_led"`` when ``led`` (a
    :class:`~.sync.LedSampler` added to the source with ``source.add_tap(led)`` before
    tracking) is given; and ``"warnings"``, the lines to print."""
    timing = source.timing()
    out = {"timing": timing.as_dict(), "warnings": timing.warnings()}
    if led is not None:
        sync = led.result(source, exposure=exposure, readout=readout)
        out["sync_led"] = sync.as_dict()
    return out
