"""Frames in: a video file, a folder or glob of images, or frames in memory.

Frame indices are the 0-based index in the whole video (or sorted image list), also when a
frame range is asked for; times are ``index / fps`` seconds.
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

__all__ = ["FrameSource", "open_frames", "IMAGE_EXTENSIONS"]

IMAGE_EXTENSIONS = (".png", ".jpg", ".jpeg", ".tif", ".tiff", ".bmp", ".pgm", ".ppm", ".webp")


def _natural_key(p: str):
    return [int(t) if t.isdigit() else t.lower() for t in re.split(r"(\d+)", os.path.basename(p))]


class FrameSource:
    """An iterable of ``(index, frame)`` pairs, ``frame`` uint8 ``(h, w, 3)`` BGR or ``(h, w)``.

    Parameters
    ----------
    source : a video file (anything ``cv2.VideoCapture`` reads), a folder of images, a glob
        pattern (``"frames/*.png"``), or a sequence of arrays.
    start, stop : the frame range ``start <= index < stop`` (``stop=None``: to the end).
    fps : frames per second; overrides the file's (image sequences have none).
    prefetch : decode in a background thread (OpenCV releases the GIL while decoding), so
        decoding overlaps the tracking of the previous frame.

    Raises ``ValueError`` (one line, naming the source) for a missing or unreadable input or
    an empty frame range.
    """

    def __init__(self, source, start: int = 0, stop: int | None = None, fps: float | None = None,
                 prefetch: bool = True):
        if start < 0:
            raise ValueError(f"argument 'start': must be >= 0, got {start}")
        if stop is not None and stop <= start:
            raise ValueError(f"argument 'stop': must be greater than start ({start}), got {stop}")
        if fps is not None and not (np.isfinite(fps) and fps > 0):
            raise ValueError(f"argument 'fps': must be positive, got {fps!r}")
        self.start, self.stop, self.prefetch = int(start), stop, bool(prefetch)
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
        self.fps = float(fps) if fps is not None else file_fps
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
        """Seconds of frame ``index`` (NaN without a frame rate)."""
        return index / self.fps if self.fps else float("nan")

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
                yield k, _as_image(img, self._files[k])
            return
        cap = cv2.VideoCapture(self.path)
        try:
            k = 0
            while k < self.start:  # grab() is exact for every codec, unlike seeking
                if not cap.grab():
                    return
                k += 1
            while stop is None or k < stop:
                ok, frame = cap.read()
                if not ok or frame is None:
                    return
                yield k, frame
                k += 1
        finally:
            cap.release()

    def __iter__(self) -> Iterator[tuple[int, np.ndarray]]:
        if not self.prefetch or self._arrays is not None:
            yield from self._frames()
            return
        q: queue.Queue = queue.Queue(maxsize=6)
        stop = threading.Event()
        done = object()

        def worker():
            try:
                for item in self._frames():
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
                prefetch: bool = True) -> FrameSource:
    """A :class:`FrameSource` (returned unchanged if ``source`` already is one)."""
    if isinstance(source, FrameSource):
        return source
    return FrameSource(source, start=start, stop=stop, fps=fps, prefetch=prefetch)
