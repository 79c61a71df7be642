"""Annotated frames for checking the tracking by eye: an overlay video or a contact sheet.

The path's suffix chooses: ``.avi`` (MJPG) or ``.mp4`` (``mp4v``) write every frame annotated;
``.png`` / ``.jpg`` write one contact sheet of about a dozen frames spread over the run.
Tracked targets are green (a circle and a sub-pixel cross, with the id); targets that were
looked for but dropped are red, at their predicted position.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import cv2
import numpy as np

from ..io import fs
from ..io.fs import atomic_write

__all__ = ["Overlay", "annotate"]

VIDEO_SUFFIXES = {".avi": "MJPG", ".mp4": "mp4v"}
SHEET_SUFFIXES = (".png", ".jpg", ".jpeg")


def annotate(frame: np.ndarray, ids, xy: np.ndarray, ok: np.ndarray, predicted: np.ndarray | None,
             label: str = "", scale: float = 1.0) -> np.ndarray:
    """A BGR copy of ``frame`` (scaled by ``scale``) with the targets drawn on it."""
    img = frame if frame.ndim == 3 else cv2.cvtColor(frame, cv2.COLOR_GRAY2BGR)
    if scale != 1.0:
        img = cv2.resize(img, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
    else:
        img = img.copy()
    sh = 4  # fractional bits: draw at sub-pixel positions
    f = 1 << sh

    def pt(p):
        # pixel centres are integers at every scale: x' = (x + 0.5) s - 0.5
        q = (np.asarray(p, float) + 0.5) * scale - 0.5
        return int(round(q[0] * f)), int(round(q[1] * f))

    for j, tid in enumerate(ids):
        if ok[j] and np.all(np.isfinite(xy[j])):
            c = pt(xy[j])
            cv2.circle(img, c, int(9 * f * max(scale, 0.5)), (0, 220, 0), 1, cv2.LINE_AA, sh)
            d = int(4 * f * max(scale, 0.5))
            cv2.line(img, (c[0] - d, c[1]), (c[0] + d, c[1]), (0, 255, 0), 1, cv2.LINE_AA, sh)
            cv2.line(img, (c[0], c[1] - d), (c[0], c[1] + d), (0, 255, 0), 1, cv2.LINE_AA, sh)
            colour, anchor = (0, 255, 0), xy[j]
        elif predicted is not None and np.all(np.isfinite(predicted[j])):
            c = pt(predicted[j])
            d = int(5 * f * max(scale, 0.5))
            red = (0, 0, 255)
            cv2.line(img, (c[0] - d, c[1] - d), (c[0] + d, c[1] + d), red, 1, cv2.LINE_AA, sh)
            cv2.line(img, (c[0] - d, c[1] + d), (c[0] + d, c[1] - d), red, 1, cv2.LINE_AA, sh)
            colour, anchor = (0, 0, 255), predicted[j]
        else:
            continue
        a = pt(anchor)
        cv2.putText(img, str(tid), (a[0] // f + 8, a[1] // f - 8), cv2.FONT_HERSHEY_SIMPLEX,
                    0.4, colour, 1, cv2.LINE_AA)
    if label:
        cv2.putText(img, label, (8, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 2,
                    cv2.LINE_AA)
        cv2.putText(img, label, (8, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 1,
                    cv2.LINE_AA)
    return img


class Overlay:
    """Collects annotated frames and writes them (atomically) on :meth:`close`.

    Parameters
    ----------
    path : ``.avi`` / ``.mp4`` for a video, ``.png`` / ``.jpg`` for a contact sheet.
    size : ``(width, height)`` of the frames.
    fps : frame rate of the overlay video.
    count : frames expected (lets the contact sheet pick its frames in advance).
    first : index of the first frame.
    n_sheet : frames on the contact sheet.
    """

    def __init__(self, path: str | os.PathLike, size: tuple[int, int], fps: float | None = None,
                 count: int | None = None, first: int = 0, n_sheet: int = 12):
        self.path = Path(path)
        suffix = self.path.suffix.lower()
        if suffix not in VIDEO_SUFFIXES and suffix not in SHEET_SUFFIXES:
            raise ValueError(f"argument '--overlay': {self.path}: expected a .avi or .mp4 video "
                             "or a .png / .jpg contact sheet")
        parent = self.path.parent if str(self.path.parent) else Path(".")
        if not parent.is_dir():
            raise ValueError(f"argument '--overlay': {self.path}: directory {parent} does not "
                             "exist")
        self.video = suffix in VIDEO_SUFFIXES
        self.size, self.fps = size, fps or 25.0
        self.n_sheet = n_sheet
        self._thumbs: list[tuple[int, np.ndarray]] = []
        self._stride = 1
        self._picks = None
        if not self.video and count:
            self._picks = set(np.unique(np.linspace(first, first + count - 1, n_sheet)
                                        .round().astype(int)).tolist())
        self._tmp = None
        self._writer = None
        if self.video:
            fs.sweep_stale(parent, self.path.name)
            fd, tmp = tempfile.mkstemp(prefix=fs.stage_prefix(self.path.name, "tmp"),
                                       suffix=suffix, dir=parent)
            os.close(fd)
            self._tmp = Path(tmp)
            self._writer = cv2.VideoWriter(str(self._tmp),
                                           cv2.VideoWriter_fourcc(*VIDEO_SUFFIXES[suffix]),
                                           float(self.fps), tuple(size))
            if not self._writer.isOpened():
                self._tmp.unlink(missing_ok=True)
                raise ValueError(f"argument '--overlay': {self.path}: OpenCV cannot write this "
                                 "video format here")

    def wants(self, k: int) -> bool:
        """Whether frame ``k`` will be used (so that unused frames are not annotated)."""
        if self.video:
            return True
        if self._picks is not None:
            return k in self._picks
        return k % self._stride == 0

    def add(self, k: int, frame: np.ndarray, ids, xy, ok, predicted=None, time=None):
        """Annotate and keep (or write) frame ``k``."""
        label = f"frame {k}"
        if time is not None and np.isfinite(time):
            label += f"  t={time:.3f}s"
        if self.video:
            self._writer.write(annotate(frame, ids, xy, ok, predicted, label))
            return
        if not self.wants(k):
            return
        scale = min(1.0, 640.0 / frame.shape[1])
        self._thumbs.append((k, annotate(frame, ids, xy, ok, predicted, label, scale)))
        if self._picks is None and len(self._thumbs) > 4 * self.n_sheet:
            self._thumbs = self._thumbs[::2]
            self._stride *= 2

    def close(self) -> Path | None:
        """Write the video / contact sheet; returns its path (``None`` if nothing was added)."""
        if self.video:
            self._writer.release()
            os.replace(self._tmp, self.path)
            return self.path
        if not self._thumbs:
            return None
        thumbs = self._thumbs
        if len(thumbs) > self.n_sheet:
            pick = np.linspace(0, len(thumbs) - 1, self.n_sheet).round().astype(int)
            thumbs = [thumbs[i] for i in pick]
        cols = min(3, len(thumbs))
        rows = -(-len(thumbs) // cols)
        th, tw = thumbs[0][1].shape[:2]
        sheet = np.full((rows * (th + 4) + 4, cols * (tw + 4) + 4, 3), 40, np.uint8)
        for i, (_, im) in enumerate(thumbs):
            r, c = divmod(i, cols)
            y0, x0 = 4 + r * (th + 4), 4 + c * (tw + 4)
            sheet[y0:y0 + th, x0:x0 + tw] = im

        def write(tmp: Path):
            if not cv2.imwrite(str(tmp), sheet):
                raise ValueError(f"{self.path}: the contact sheet could not be written")

        return atomic_write(self.path, write)

    def abort(self):
        """Discard a half-written overlay (after an error)."""
        if self._writer is not None:
            self._writer.release()
            if self._tmp is not None:
                self._tmp.unlink(missing_ok=True)
