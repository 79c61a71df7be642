"""A report is built aside, in a staging directory inside the output directory, and moved into
place at the end: a failure or an interrupt leaves the previous report (or nothing), never a
mixture."""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path

from ..io.fs import OutputError, stage_prefix, sweep_stale

__all__ = ["staged", "publish"]


@contextlib.contextmanager
def staged(out: Path) -> Iterator[Path]:
    """A staging directory inside ``out`` (made, with its parents, when missing) for the report
    to be written into; at the end of the ``with`` block the report is moved into place
    (:func:`publish`).  On a failure or an interrupt the directories made for it are removed;
    the staging directory always."""
    made = [] if out.exists() else [p for p in (out, *out.parents) if not p.exists()]
    try:
        out.mkdir(parents=True, exist_ok=True)
        sweep_stale(out, "report")      # a killed run's staging
        sweep_stale(out, "figures")
        stage = Path(tempfile.mkdtemp(prefix=stage_prefix("report", "new"), dir=out))
    except OSError as exc:
        raise OutputError(f"{out}: cannot write the report here ({exc.strerror})") from None
    try:
        yield stage
        publish(stage, out)
    except BaseException:
        for d in made:
            with contextlib.suppress(OSError):
                d.rmdir()
        raise
    finally:
        shutil.rmtree(stage, ignore_errors=True)


def publish(stage: Path, out: Path) -> None:
    """Move a report built in ``stage`` into ``out``: ``figures/`` replaced whole when it holds
    only PNG figures (no stale figures of an earlier report; otherwise figure by figure), then
    the files, ``report.html`` last."""
    figs = stage / "figures"
    old = out / "figures"
    ours = old.is_dir() and all(p.is_file() and p.suffix == ".png" for p in old.iterdir())
    if old.is_dir() and ours:          # an earlier report's figures only: replaced whole
        trash = Path(tempfile.mkdtemp(prefix=stage_prefix("figures", "old"), dir=out))
        os.replace(old, trash / "figures")
        shutil.rmtree(trash, ignore_errors=True)
    if figs.is_dir() and not old.exists():
        os.replace(figs, old)
    elif figs.is_dir():                # the user keeps other things there: figure by figure
        for f in figs.iterdir():
            os.replace(f, old / f.name)
    names = sorted(p.name for p in stage.iterdir() if p.is_file())
    for name in sorted(names, key=lambda n: n == "report.html"):
        os.replace(stage / name, out / name)
