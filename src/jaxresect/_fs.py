"""Atomic file output: write to a temporary file beside the target, then rename over it."""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Callable
from pathlib import Path


def atomic_write(path: str | os.PathLike, write: Callable[[Path], None]) -> Path:
    """Call ``write(tmp_path)`` and move ``tmp_path`` onto ``path`` in one rename.

    A reader never sees a half-written file and an interrupted run leaves the old file intact.
    The temporary file keeps ``path``'s suffix so writers that choose a format by extension
    (OpenCV ``FileStorage``, matplotlib) behave.
    """
    path = Path(path)
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.exists():
        raise ValueError(f"{path}: directory {parent} does not exist")
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=path.suffix or ".tmp", dir=parent)
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        write(tmp_path)
        os.replace(tmp_path, path)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp_path.unlink()
        raise
    return path


def atomic_write_text(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    return atomic_write(path, lambda p: p.write_text(text, encoding="utf-8"))


def prepare_output_dir(path: str | os.PathLike, force: bool) -> Path:
    """Create the output directory ``path``; an existing non-empty one is refused (one-line
    ``ValueError``) unless ``force``: results are never overwritten silently."""
    out = Path(path)
    if out.exists() and not out.is_dir():
        raise ValueError(f"{out}: exists and is not a directory")
    if out.exists() and any(out.iterdir()) and not force:
        raise ValueError(f"{out}: directory exists and is not empty (use --force to overwrite)")
    out.mkdir(parents=True, exist_ok=True)
    return out
