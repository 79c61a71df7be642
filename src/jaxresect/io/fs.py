"""Safe file output: atomic files and run directories built aside.

* :func:`atomic_write` writes a temporary file beside the target and renames it over the
  target: a reader never sees a half-written file and an interrupted run leaves the old file.
  A symlink is written through (its target is replaced), a non-regular target (a device, a
  directory, a FIFO) is refused, and the new file gets the permissions the umask gives (or the
  old file's).  Failures name the user's path in one line (:class:`OutputError`).
* :func:`check_writable` is the same check made before any work.
* :func:`staged_dir` builds a run directory beside its final place and moves it there only at
  the end: on a failure or an interrupt the old directory (or nothing) is left.
* :func:`catch_interrupts` (the CLI's) latches SIGINT: Python may deliver the
  ``KeyboardInterrupt`` where it is swallowed (inside a garbage-collector callback of JAX, for
  one), so every commit (:func:`atomic_write`, :func:`staged_dir`) first checks the latch and
  raises ``KeyboardInterrupt`` again rather than write the output of an interrupted run.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import stat
import sys
import tempfile
import threading
from collections.abc import Callable, Collection, Iterator
from pathlib import Path

_interrupted = threading.Event()


def _on_sigint(signum, frame):  # noqa: ARG001
    _interrupted.set()
    raise KeyboardInterrupt


def _quiet_unraisable(unraisable) -> None:
    """``sys.unraisablehook`` while the latch is installed: a ``KeyboardInterrupt`` that
    Python could not raise (it landed in a garbage-collector callback) is latched already,
    so it is not printed as an "Exception ignored" traceback; anything else goes to the
    previous hook."""
    if isinstance(unraisable.exc_value, KeyboardInterrupt) and _interrupted.is_set():
        return
    _previous_unraisablehook(unraisable)


_previous_unraisablehook = sys.unraisablehook


def catch_interrupts() -> None:
    """Install the latching SIGINT handler (the command line calls this; a library import
    never does).  Main thread only; elsewhere a no-op.  A swallowed interrupt is not printed
    (:func:`_quiet_unraisable`): the latch re-raises it at the next commit."""
    global _previous_unraisablehook
    if threading.current_thread() is threading.main_thread():
        _interrupted.clear()
        signal.signal(signal.SIGINT, _on_sigint)
        if sys.unraisablehook is not _quiet_unraisable:
            _previous_unraisablehook = sys.unraisablehook
            sys.unraisablehook = _quiet_unraisable


def interrupted() -> bool:
    """Whether a SIGINT arrived since :func:`catch_interrupts` (even one whose
    ``KeyboardInterrupt`` was swallowed)."""
    return _interrupted.is_set()


def raise_if_interrupted() -> None:
    """Raise ``KeyboardInterrupt`` if :func:`interrupted`: before every commit, and when a
    command returns."""
    if _interrupted.is_set():
        raise KeyboardInterrupt


class OutputError(OSError, ValueError):
    """An output that cannot be written; one line naming the user's path (a ``ValueError``
    for the CLI's one-line errors, and an ``OSError`` for callers that expect one)."""


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _describe(mode: int) -> str:
    if stat.S_ISDIR(mode):
        return "a directory"
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return "a device"
    if stat.S_ISFIFO(mode):
        return "a FIFO"
    if stat.S_ISSOCK(mode):
        return "a socket"
    return "not a regular file"


def _target(path: Path) -> Path:
    """The file a write to ``path`` replaces: symlinks followed (like a shell redirect); a
    non-regular existing target is refused."""
    real = Path(os.path.realpath(path)) if path.is_symlink() else path
    try:
        st = real.stat()
    except FileNotFoundError:
        st = None
    except OSError as exc:
        raise OutputError(f"{path}: cannot be written ({exc.strerror})") from None
    if st is not None and not stat.S_ISREG(st.st_mode):
        raise OutputError(f"{path}: is {_describe(st.st_mode)}, not a regular file; refusing to "
                          f"replace it")
    parent = real.parent if str(real.parent) else Path(".")
    if not parent.is_dir():
        raise OutputError(f"{path}: directory {path.parent if str(path.parent) else '.'} does "
                          f"not exist")
    return real


def _probe(directory: Path, label: str) -> None:
    """Create and remove a file in ``directory``: a read-only filesystem or a directory
    without write permission is found before any work (``os.access`` says yes to root)."""
    try:
        fd, tmp = tempfile.mkstemp(prefix=".jaxresect-probe.", dir=directory)
        os.close(fd)
        os.unlink(tmp)
    except OSError as exc:
        raise OutputError(f"{label}: cannot write in {directory} ({exc.strerror})") from None


def check_writable(path: str | os.PathLike, force: bool = True) -> Path:
    """Check, before any work, that ``path`` can be written as a file: its directory exists and
    is writable, it is not a directory, device or other non-regular file, and (unless ``force``)
    it does not exist yet.  Returns the path; raises :class:`OutputError` in one line."""
    path = Path(path)
    if path.exists() and not force and not path.is_dir():
        raise OutputError(f"{path}: exists (use --force to overwrite)")
    real = _target(path)
    _probe(real.parent if str(real.parent) else Path("."), str(path))
    return path


def atomic_write(path: str | os.PathLike, write: Callable[[Path], None]) -> Path:
    """Call ``write(tmp_path)`` and move ``tmp_path`` onto ``path`` in one rename.

    The temporary file keeps ``path``'s suffix so writers that choose a format by extension
    (OpenCV ``FileStorage``, matplotlib) behave.  Returns ``path``.
    """
    path = Path(path)
    real = _target(path)
    parent = real.parent if str(real.parent) else Path(".")
    try:
        old_mode = stat.S_IMODE(real.stat().st_mode)
    except OSError:
        old_mode = 0o666 & ~_umask()
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{real.name}.", suffix=real.suffix or ".tmp",
                                   dir=parent)
    except OSError as exc:
        raise OutputError(f"{path}: cannot be written ({exc.strerror})") from None
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        write(tmp_path)
        os.chmod(tmp_path, old_mode)
        with _signals_blocked():
            raise_if_interrupted()
            os.replace(tmp_path, real)
    except BaseException as exc:
        with contextlib.suppress(OSError):
            tmp_path.unlink()
        if isinstance(exc, OSError) and not isinstance(exc, OutputError):
            raise OutputError(f"{path}: cannot be written ({exc.strerror or exc})") from None
        raise
    return path


def atomic_write_text(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    return atomic_write(path, lambda p: p.write_text(text, encoding="utf-8"))


def prepare_output_dir(path: str | os.PathLike, force: bool) -> Path:
    """Create the output directory ``path``; an existing non-empty one is refused (one-line
    ``ValueError``) unless ``force``: results are never overwritten silently."""
    out = check_output_dir(path, force)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"{out}: cannot create the directory ({exc.strerror})") from None
    _probe(out, str(out))
    return out


def check_output_dir(path: str | os.PathLike, force: bool,
                     owned: Callable[[str], bool] | None = None) -> Path:
    """The checks of :func:`prepare_output_dir` without creating anything: ``path`` is a
    directory or absent, empty unless ``force``, and its parent (or nearest existing ancestor)
    is writable.  With ``owned`` (a test of an entry's name: is it one of the files this
    command writes?) an existing directory holding anything else is refused even with
    ``force``: replacing it whole would delete the user's other files."""
    out = Path(path)
    if out.exists() and not out.is_dir():
        raise OutputError(f"{out}: exists and is not a directory")
    if out.exists() and any(out.iterdir()) and not force:
        raise OutputError(f"{out}: directory exists and is not empty (use --force to overwrite)")
    if owned is not None and out.is_dir():
        real, cwd = Path(os.path.realpath(out)), Path(os.getcwd()).resolve()
        if real == cwd or real in cwd.parents:
            raise OutputError(f"{out}: is the current directory (or holds it); give a new or "
                              f"run directory")
        others = sorted(p.name for p in out.iterdir() if not owned(p.name))
        if others:
            shown = ", ".join(others[:3]) + (", ..." if len(others) > 3 else "")
            raise OutputError(f"{out}: holds {len(others)} file(s) that this command does not "
                              f"write ({shown}); refusing to replace it: give a new directory")
    base = Path(os.path.realpath(out))
    while not base.exists():
        base = base.parent
    if not base.is_dir():
        raise OutputError(f"{out}: {base} is not a directory")
    _probe(base if base != Path(os.path.realpath(out)) else base.parent, str(out))
    return out


def names(*fixed: str, suffixes: Collection[str] = ()) -> Callable[[str], bool]:
    """An ``owned`` test for :func:`staged_dir`: these names, names ending in ``suffixes``,
    and the hidden leftovers of a killed run (``.NAME.*`` temporary files of these names, the
    report's and the probe's staging)."""
    ours = (".report.new-", ".figures.old-", ".jaxresect-probe.",
            *(f".{n}." for n in fixed))

    def owned(name: str) -> bool:
        if name.startswith("."):
            return name.startswith(ours)
        return name in fixed or name.endswith(tuple(suffixes))

    return owned


@contextlib.contextmanager
def _signals_blocked() -> Iterator[None]:
    """SIGINT/SIGTERM held back for a few system calls (main thread only)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    sigs = {signal.SIGINT, signal.SIGTERM}
    old = signal.pthread_sigmask(signal.SIG_BLOCK, sigs)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


@contextlib.contextmanager
def staged_dir(path: str | os.PathLike, force: bool,
               owned: Callable[[str], bool] | None = None) -> Iterator[Path]:
    """Build the directory ``path`` aside: yields a new hidden directory beside it; when the
    block ends normally that directory replaces ``path`` (an old one, allowed only with
    ``force`` unless empty, is removed whole: no stale files; ``owned`` as in
    :func:`check_output_dir` keeps that from deleting anything else); when it raises (or is
    interrupted) the staging directory is removed and ``path`` is left as it was."""
    out = check_output_dir(path, force, owned)
    final = Path(os.path.realpath(out))
    parent = final.parent
    created = []                        # parents made here, removed again on failure
    p = parent
    while not p.exists():
        created.append(p)
        p = p.parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
        stage = Path(tempfile.mkdtemp(prefix=f".{final.name}.new-", dir=parent))
    except OSError as exc:
        raise OutputError(f"{out}: cannot create the directory ({exc.strerror})") from None
    try:
        os.chmod(stage, stat.S_IMODE(final.stat().st_mode) if final.is_dir()
                 else 0o777 & ~_umask())
        yield stage
        old = None
        with _signals_blocked():
            raise_if_interrupted()
            if final.is_dir():
                old = Path(tempfile.mkdtemp(prefix=f".{final.name}.old-", dir=parent))
                os.replace(final, old / final.name)
            try:
                os.replace(stage, final)
            except OSError:
                if old is not None:  # put the old directory back
                    os.replace(old / final.name, final)
                    shutil.rmtree(old, ignore_errors=True)
                raise
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    except BaseException as exc:
        shutil.rmtree(stage, ignore_errors=True)
        for d in created:               # innermost first; only while empty
            with contextlib.suppress(OSError):
                d.rmdir()
        if isinstance(exc, OSError) and not isinstance(exc, OutputError):
            raise OutputError(f"{out}: cannot be written ({exc.strerror or exc})") from None
        raise
