"""Frames in: a video file, a folder or glob of images, or frames in memory.

Frame indices are the 0-based index in the whole video (or sorted image list), also when a
frame range is asked for.  A frame's time (:meth:`FrameSource.time`) is, in order of precedence:
``index / fps`` with an explicit ``fps``; the ``times`` given (an array or a ``frame,time`` CSV);
the container's presentation time stamp (PyAV; OpenCV's ``CAP_PROP_POS_MSEC`` without PyAV),
seconds from the first frame; ``index / fps`` with the file's rate.  :meth:`FrameSource.timing`
reports dropped / duplicated frames, variable frame rate and truncation
(:mod:`.timestamps`).
"""

from __future__ import annotations

import glob
import os
import queue
import re
import threading
from collections.abc import Iterator, Sequence
from pathlib import Path

import cv2
import numpy as np

from .timestamps import TimingReport, analyse_times, container_times, have_pyav, read_times_csv

__all__ = ["FrameSource", "open_frames", "IMAGE_EXTENSIONS"]

IMAGE_EXTENSIONS = (".png", ".jpg", ".jpeg", ".tif", ".tiff", ".bmp", ".pgm", ".ppm", ".webp")
CONTAINER_EXTENSIONS = (".avi", ".mp4", ".mov", ".mkv", ".m4v", ".webm", ".mpg", ".mpeg", ".wmv",
                        ".flv", ".3gp", ".ts", ".mts", ".m2ts")
"""Video files that carry a container (a frame rate and time stamps of their own)."""


def _natural_key(p: str):
    return [int(t) if t.isdigit() else t.lower() for t in re.split(r"(\d+)", os.path.basename(p))]


class FrameSource:
    """An iterable of ``(index, frame)`` pairs, ``frame`` uint8 ``(h, w, 3)`` BGR or ``(h, w)``.

    Parameters
    ----------
    source : a video file (anything ``cv2.VideoCapture`` reads), a folder of images, a glob
        pattern (``"frames/*.png"``), or a sequence of arrays.
    start, stop : the frame range ``start <= index < stop`` (``stop=None``: to the end).
    fps : frames per second; overrides the file's (image sequences have none) and its time
        stamps: times are then ``index / fps``.
    times : per-frame times in seconds, an array over the whole video (or image list) or a
        ``frame,time`` CSV path (:func:`.timestamps.read_times_csv`); excludes ``fps``.
    prefetch : decode in a background thread (OpenCV releases the GIL while decoding), so
        decoding overlaps the tracking of the previous frame.

    Raises ``ValueError`` (one line, naming the source) for a missing or unreadable input or
    an empty frame range.
    """

    def __init__(self, source, start: int = 0, stop: int | None = None, fps: float | None = None,
                 prefetch: bool = True, times=None):
        if start < 0:
            raise ValueError(f"argument 'start': must be >= 0, got {start}")
        if stop is not None and stop <= start:
            raise ValueError(f"argument 'stop': must be greater than start ({start}), got {stop}")
        if fps is not None and not (np.isfinite(fps) and fps > 0):
            raise ValueError(f"argument 'fps': must be positive, got {fps!r}")
        if fps is not None and times is not None:
            raise ValueError("arguments 'fps' and 'times' exclude each other (give one)")
        self.start, self.stop, self.prefetch = int(start), stop, bool(prefetch)
        self._table: np.ndarray | None = None  # seconds per frame index (NaN: unknown)
        self._time_source = "none"
        self._resolution = 0.0
        self._declared: int | None = None
        self._pos_msec: dict[int, float] | None = None
        self._decoded: int | None = None  # one past the last frame decoded, at the end
        self._taps: list = []
        self._container_fps = None
        self._guessed: str | None = None
        self._arrays: Sequence | None = None
        self._files: list[str] | None = None
        self.path: str = "<frames>"
        file_fps = None
        if isinstance(source, (str, os.PathLike)):
            self.path = str(source)
            p = Path(source)
            if any(ch in self.path for ch in "*?[") and not p.exists():
                files = sorted(glob.glob(self.path), key=_natural_key)
                files = [f for f in files if f.lower().endswith(IMAGE_EXTENSIONS)]
                if not files:
                    raise ValueError(f"{self.path}: no image files match this pattern")
                self._files = files
            elif p.is_dir():
                files = sorted((str(f) for f in p.iterdir()
                                if f.suffix.lower() in IMAGE_EXTENSIONS), key=_natural_key)
                if not files:
                    raise ValueError(f"{self.path}: folder contains no image files "
                                     f"({', '.join(IMAGE_EXTENSIONS)})")
                self._files = files
            elif not p.exists():
                raise ValueError(f"{self.path}: video file not found")
            elif p.suffix.lower() in IMAGE_EXTENSIONS:
                self._files = [self.path]
            else:
                cap = cv2.VideoCapture(self.path)
                if not cap.isOpened():
                    raise ValueError(f"{self.path}: cannot open video (not a video OpenCV can "
                                     "read, or a corrupt file)")
                ok, frame = cap.read()
                if not ok or frame is None:
                    cap.release()
                    raise ValueError(f"{self.path}: no frame could be decoded from this video")
                self._first_shape = frame.shape
                f = cap.get(cv2.CAP_PROP_FPS)
                file_fps = float(f) if f and np.isfinite(f) and 0 < f < 10_000 else None
                n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT) or 0)
                self._n_total = n if n > 0 else None
                cap.release()
                if fps is None and times is None:
                    self._container_clock()
        else:
            arrays = source
            if isinstance(arrays, np.ndarray) and arrays.ndim in (2, 3) and arrays.dtype != object:
                arrays = [arrays] if arrays.ndim == 2 or arrays.shape[-1] in (3, 4) else arrays
            if len(arrays) == 0:
                raise ValueError("argument 'source': no frames given")
            self._arrays = arrays
            self._first_shape = np.asarray(arrays[0]).shape
            self._n_total = len(arrays)
        if self._files is not None:
            first = cv2.imread(self._files[0], cv2.IMREAD_UNCHANGED)
            if first is None:
                raise ValueError(f"{self._files[0]}: cannot be read as an image")
            self._first_shape = first.shape
            self._n_total = len(self._files)
            _one_size(self._files, first.shape)
        if times is not None:
            self._set_times(times)
        if fps is not None:
            self._time_source = "fps"
        elif self._table is None and self._pos_msec is None and file_fps:
            self._time_source = "fps"
        self.fps = float(fps) if fps is not None else (file_fps or self._table_fps())
        if self._n_total is not None and self.start >= self._n_total:
            raise ValueError(f"{self.path}: start frame {self.start} is beyond the last frame "
                             f"({self._n_total - 1})")

    @property
    def size(self) -> tuple[int, int]:
        """``(width, height)`` of the frames."""
        return int(self._first_shape[1]), int(self._first_shape[0])

    @property
    def count(self) -> int | None:
        """Frames in the range (``None`` when the container does not say)."""
        if self._n_total is None:
            return None
        end = self._n_total if self.stop is None else min(self.stop, self._n_total)
        return max(0, end - self.start)

    def time(self, index: int) -> float:
        """Seconds of frame ``index`` (NaN when unknown; see the module docstring)."""
        if self._time_source == "fps":
            return index / self.fps if self.fps else float("nan")
        if self._table is not None:
            return float(self._table[index]) if 0 <= index < len(self._table) else float("nan")
        if self._pos_msec is not None:  # seconds from frame 0 (decoded by now)
            return self._pos_msec.get(index, float("nan")) - self._pos_msec.get(0, float("nan"))
        return float("nan")

    @property
    def time_source(self) -> str:
        """``"fps"``, ``"file"``, ``"pts"``, ``"pos_msec"`` or ``"none"``."""
        return self._time_source

    def add_tap(self, tap) -> None:
        """Call ``tap(index, frame)`` for every frame decoded (e.g. a sync-LED sampler), in the
        decoding thread, before the frame is handed on."""
        self._taps.append(tap)

    def timing(self) -> TimingReport:
        """Dropped / duplicated frames, variable frame rate and truncation of the frame range,
        from the frame times; after an iteration to the end, also whether fewer frames were
        decoded than the container declares."""
        end = self._decoded
        if end is None:
            end = self._n_total if self.stop is None or self._n_total is None \
                else min(self.stop, self._n_total)
        end = end if end is not None else self.start
        ks = np.arange(self.start, end)
        t = np.array([self.time(int(k)) for k in ks])
        declared = decoded = None
        if self._declared is not None and self._decoded is not None:
            declared = (self._declared if self.stop is None
                        else min(self.stop, self._declared)) - self.start
            decoded = self._decoded - self.start
        nominal = self.fps if self._time_source == "fps" else self._container_fps
        return analyse_times(t, ks, source=self._time_source, nominal_fps=nominal,
                             resolution=self._resolution, declared_frames=declared,
                             decoded_frames=decoded,
                             guessed_rate=self._guessed if self._time_source == "pts" else None)

    # ------------------------------------------------------------------ times
    def _container_clock(self):
        ct = None
        if have_pyav():
            try:
                ct = container_times(self.path)
            except ValueError:  # PyAV cannot parse what OpenCV decodes: OpenCV's clock
                ct = None
        if ct is None:
            self._pos_msec = {}
            self._time_source = "pos_msec"
            return
        self._table = ct.times
        self._time_source = "pts"
        self._resolution = ct.time_base
        self._container_fps = ct.nominal_fps
        self._declared = max(ct.declared_frames or 0, len(ct.times))
        if ct.raw_stream and Path(self.path).suffix.lower() in CONTAINER_EXTENSIONS:
            rate = "" if ct.nominal_fps is None else f"{ct.nominal_fps:g} fps, "
            self._guessed = (f"no container header (FFmpeg reads a bare "
                             f"{ct.format} stream): the frame times ({rate}FFmpeg's default) "
                             f"are a guess, not the recording's; give --fps")

    def _set_times(self, times):
        if isinstance(times, (str, os.PathLike)):
            frames, t = read_times_csv(times)
            name = str(times)
            if self._n_total is not None:
                # rows past the video's last frame time no frame: memory for the frames only
                keep = frames < self._n_total
                frames, t = frames[keep], t[keep]
                n = self._n_total
            else:
                n = int(frames[-1]) + 1 if frames.size else 0
                if n > 64 * frames.size + 100_000:
                    raise ValueError(f"{name}: frame {int(frames[-1])} is far past the "
                                     f"others ({frames.size} rows): a frame number mistyped?")
            table = np.full(n, np.nan)
            table[frames] = t
        else:
            name = "argument 'times'"
            table = np.asarray(times, float).ravel()
        end = self._n_total if self.stop is None or self._n_total is None \
            else min(self.stop, self._n_total)
        if end is not None:
            missing = [k for k in range(self.start, end) if k >= len(table)
                       or not np.isfinite(table[k])]
            if missing:
                raise ValueError(f"{name}: no time for frame {missing[0]} (the times must cover "
                                 f"frames {self.start}..{end - 1})")
        self._table = table
        self._time_source = "file"

    def _table_fps(self) -> float | None:
        if self._table is None:
            return None
        dt = np.diff(self._table[np.isfinite(self._table)])
        med = float(np.median(dt)) if dt.size else 0.0
        return 1.0 / med if med > 0 else None

    # ------------------------------------------------------------------ iteration
    def _frames(self) -> Iterator[tuple[int, np.ndarray]]:
        stop = self.stop
        if self._arrays is not None:
            end = len(self._arrays) if stop is None else min(stop, len(self._arrays))
            for k in range(self.start, end):
                yield k, _as_image(np.asarray(self._arrays[k]), f"frame {k}")
            return
        if self._files is not None:
            end = len(self._files) if stop is None else min(stop, len(self._files))
            for k in range(self.start, end):
                img = cv2.imread(self._files[k], cv2.IMREAD_UNCHANGED)
                if img is None:
                    raise ValueError(f"{self._files[k]}: cannot be read as an image")
                if img.shape[:2] != self._first_shape[:2]:
                    # one camera's frames: an image of another size is not one of them
                    h, w = self._first_shape[:2]
                    raise ValueError(f"{self._files[k]}: image is {img.shape[1]}x"
                                     f"{img.shape[0]}, the others are {w}x{h}")
                yield k, _as_image(img, self._files[k])
            return
        cap = cv2.VideoCapture(self.path)
        pos = self._pos_msec
        k = 0
        try:
            while k < self.start:  # grab() is exact for every codec, unlike seeking
                if not cap.grab():
                    return
                if pos is not None:
                    pos[k] = cap.get(cv2.CAP_PROP_POS_MSEC) / 1e3
                k += 1
            while stop is None or k < stop:
                ok, frame = cap.read()
                if not ok or frame is None:
                    break
                if pos is not None:
                    pos[k] = cap.get(cv2.CAP_PROP_POS_MSEC) / 1e3
                yield k, frame
                k += 1
            self._decoded = k
        finally:
            cap.release()

    def _tapped(self) -> Iterator[tuple[int, np.ndarray]]:
        for k, frame in self._frames():
            for tap in self._taps:
                tap(k, frame)
            yield k, frame

    def __iter__(self) -> Iterator[tuple[int, np.ndarray]]:
        if not self.prefetch or self._arrays is not None:
            yield from self._tapped()
            return
        q: queue.Queue = queue.Queue(maxsize=6)
        stop = threading.Event()
        done = object()

        def worker():
            try:
                for item in self._tapped():
                    while not stop.is_set():
                        try:
                            q.put(item, timeout=0.1)
                            break
                        except queue.Full:
                            continue
                    if stop.is_set():
                        return
                q.put(done)
            except BaseException as exc:  # hand the error to the consumer
                q.put(exc)

        th = threading.Thread(target=worker, name="jaxresect-decode", daemon=True)
        th.start()
        try:
            while True:
                item = q.get()
                if item is done:
                    return
                if isinstance(item, BaseException):
                    raise item
                yield item
        finally:
            stop.set()
            while th.is_alive():
                try:
                    q.get_nowait()
                except queue.Empty:
                    th.join(0.05)


def _as_image(img: np.ndarray, name: str) -> np.ndarray:
    if img.dtype != np.uint8:
        if img.dtype == np.uint16:
            img = (img >> 8).astype(np.uint8)
        elif np.issubdtype(img.dtype, np.floating) and np.nanmax(img) <= 1.0:
            img = np.clip(img * 255 + 0.5, 0, 255).astype(np.uint8)
        else:
            img = np.clip(img, 0, 255).astype(np.uint8)
    if img.ndim == 3 and img.shape[2] == 4:
        img = img[..., :3]
    if img.ndim not in (2, 3):
        raise ValueError(f"{name}: expected an image (h, w) or (h, w, 3), got shape {img.shape}")
    return img


def open_frames(source, start: int = 0, stop: int | None = None, fps: float | None = None,
                prefetch: bool = True, times=None) -> FrameSource:
    """A :class:`FrameSource` (returned unchanged if ``source`` already is one)."""
    if isinstance(source, FrameSource):
        return source
    return FrameSource(source, start=start, stop=stop, fps=fps, prefetch=prefetch, times=times)


def _one_size(files: list[str], shape) -> None:
    """Every image of a folder the size of the first (a folder is one camera's frames), read
    from the files' headers before any frame is tracked (Pillow, matplotlib's dependency:
    a header costs a fraction of a decode); an unreadable one is left to the reader."""
    from PIL import Image, UnidentifiedImageError

    h, w = shape[:2]
    for path in files[1:]:
        try:
            with Image.open(path) as im:
                size = im.size
        except (OSError, UnidentifiedImageError, ValueError):
            continue
        if size != (w, h):
            raise ValueError(f"{path}: image is {size[0]}x{size[1]}, the others are {w}x{h}")
