"""Safe file output: atomic files and run directories built aside.

* :func:`atomic_write` writes a temporary file beside the target and renames it over the
  target: a reader never sees a half-written file and an interrupted run leaves the old file.
  A symlink is written through (its target is replaced); a FIFO, ``/dev/null`` or a terminal
  is written into as a shell redirect would; any other non-regular target (a directory, a
  device such as ``/dev/full``) is refused; the new file gets the permissions the umask
  gives (or the old file's).  Failures name the user's path in one line (:class:`OutputError`).
* :func:`check_writable` is the same check made before any work.
* :func:`staged_dir` builds a run directory beside its final place and moves it there only at
  the end: on a failure or an interrupt the old directory (or nothing) is left.
* Staging names carry the process id (:func:`stage_prefix`); a run sweeps what a killed run
  (SIGKILL, a power cut) left beside its output (:func:`sweep_stale`).
* :func:`catch_interrupts` (the CLI's) latches SIGINT, SIGTERM and SIGHUP: Python may deliver the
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
_signal_number = [signal.SIGINT]
_CAUGHT = tuple(getattr(signal, n) for n in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, n))


def _on_signal(signum, frame):  # noqa: ARG001
    _signal_number[0] = signum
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
    """Install the latching handler of SIGINT, SIGTERM and SIGHUP (the command line calls
    this; a library import never does): each becomes a ``KeyboardInterrupt``, so the staging
    of the output is removed on the way out.  A signal that the parent set to be ignored
    (``nohup``) stays ignored.  Main thread only; elsewhere a no-op.  A swallowed interrupt
    is not printed (:func:`_quiet_unraisable`): the latch re-raises it at the next commit."""
    global _previous_unraisablehook
    if threading.current_thread() is threading.main_thread():
        _interrupted.clear()
        _signal_number[0] = signal.SIGINT
        for sig in _CAUGHT:
            if sig == signal.SIGINT or signal.getsignal(sig) is signal.SIG_DFL:
                signal.signal(sig, _on_signal)
        if sys.unraisablehook is not _quiet_unraisable:
            _previous_unraisablehook = sys.unraisablehook
            sys.unraisablehook = _quiet_unraisable


def interrupt_status() -> int:
    """The exit status of a run ended by the latched signal: 128 + its number (130 for
    SIGINT, 143 for SIGTERM, 129 for SIGHUP), as a shell reports it."""
    return 128 + int(_signal_number[0])


def interrupt_name() -> str:
    """The latched signal's name (``SIGTERM``)."""
    return signal.Signals(_signal_number[0]).name


def stage_prefix(name: str, kind: str) -> str:
    """The prefix of a staging entry beside (or in) the output ``name``:
    ``.NAME.KIND-PID-`` (``kind``: ``new``, ``old`` or ``tmp``), so that a later run can tell
    a killed run's leftovers (:func:`sweep_stale`) from a live run's."""
    return f".{name}.{kind}-{os.getpid()}-"


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:          # another user's process: alive
        return True
    return True


def sweep_stale(parent: Path, name: str) -> None:
    """Remove what a killed run left in ``parent`` for the output ``name``: staging entries
    (:func:`stage_prefix`) whose process is gone.  A live run's staging is left alone."""
    head = f".{name}."
    try:
        entries = list(os.scandir(parent))
    except OSError:
        return
    for entry in entries:
        rest = entry.name[len(head):] if entry.name.startswith(head) else ""
        kind, _, tail = rest.partition("-")
        pid = tail.partition("-")[0]
        if kind not in ("new", "old", "tmp") or not pid.isdigit() or int(pid) == os.getpid():
            continue
        if _alive(int(pid)):
            continue
        path = Path(entry.path)
        if path.is_dir() and not path.is_symlink():
            shutil.rmtree(path, ignore_errors=True)
        else:
            with contextlib.suppress(OSError):
                path.unlink()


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
    non-regular existing target is refused; any other OSError (a name or path too long, a loop
    of links) is one line naming ``path``."""
    real, st = path, None
    try:
        real = Path(os.path.realpath(path)) if path.is_symlink() else path
        st = real.stat()
    except FileNotFoundError:     # a new file (or a dangling link's new target)
        pass
    except OSError as exc:
        raise _os_error(path, exc) from None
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


def _shown(path) -> str:
    """``path`` as a message shows it: an over-long one cut in the middle."""
    text = os.fspath(path)
    return text if len(text) <= 160 else f"{text[:80]}...{text[-60:]}"


def _os_error(path, exc: OSError) -> OutputError:
    return OutputError(f"{_shown(path)}: cannot be written ({exc.strerror or exc})")


def _stream(path: Path) -> bool:
    """Whether ``path`` (symlinks followed) is written through like a shell redirect rather
    than replaced: a FIFO or pipe (``/dev/stdout`` into a pipe), ``/dev/null``, or a terminal.
    Other devices (``/dev/full``, a disk) are refused by :func:`_target`."""
    try:
        st = path.stat()
    except OSError:
        return False
    if stat.S_ISFIFO(st.st_mode):
        return True
    if not stat.S_ISCHR(st.st_mode):
        return False
    try:
        null = os.stat(os.devnull)
    except OSError:
        null = None
    if null is not None and (st.st_dev, st.st_ino) == (null.st_dev, null.st_ino):
        return True
    try:
        fd = os.open(path, os.O_WRONLY | os.O_NOCTTY | os.O_NONBLOCK)
    except OSError:
        return False
    try:
        return os.isatty(fd)
    finally:
        os.close(fd)


def _no_trailing_slash(path) -> None:
    text = os.fspath(path)
    if text.endswith(("/", os.sep)) and len(text) > 1:
        raise OutputError(f"{_shown(text)}: ends with '/', a directory's name; this output is a "
                          f"file: give a file name")


def check_writable(path: str | os.PathLike, force: bool = True) -> Path:
    """Check, before any work, that ``path`` can be written as a file: its directory exists and
    is writable, it is not a directory, device or socket, it is not named as a directory (a
    trailing ``/``), and (unless ``force``) it does not exist yet.  A FIFO, ``/dev/null`` or a
    terminal (``/dev/stdout``) is written through, as a shell redirect does.
    Returns the path; raises :class:`OutputError` in one line."""
    _no_trailing_slash(path)
    path = Path(path)
    try:
        if _stream(path):
            return path
        if path.exists() and not force and not path.is_dir():
            raise OutputError(f"{path}: exists (use --force to overwrite)")
        real = _target(path)
        _probe(real.parent if str(real.parent) else Path("."), str(path))
    except OutputError:
        raise
    except OSError as exc:        # a name or path too long, a loop of links
        raise _os_error(path, exc) from None
    return path


def atomic_write(path: str | os.PathLike, write: Callable[[Path], None]) -> Path:
    """Call ``write(tmp_path)`` and move ``tmp_path`` onto ``path`` in one rename.

    The temporary file keeps ``path``'s suffix so writers that choose a format by extension
    (OpenCV ``FileStorage``, matplotlib) behave.  A FIFO, ``/dev/null`` or a terminal
    (``/dev/stdout``: :func:`_stream`) gets the finished file's bytes written into it instead.
    Returns ``path``.
    """
    _no_trailing_slash(path)
    path = Path(path)
    if _stream(path):
        with tempfile.TemporaryDirectory(prefix=".jaxresect-stream.") as d:
            tmp = Path(d) / f"out{path.suffix or '.tmp'}"
            write(tmp)
            raise_if_interrupted()
            try:
                with open(path, "wb") as dst, open(tmp, "rb") as src:
                    shutil.copyfileobj(src, dst)
            except OSError as exc:
                raise _os_error(path, exc) from None
        return path
    real = _target(path)
    parent = real.parent if str(real.parent) else Path(".")
    try:
        old_mode = stat.S_IMODE(real.stat().st_mode)
    except OSError:
        old_mode = 0o666 & ~_umask()
    sweep_stale(parent, real.name)
    try:
        fd, tmp = tempfile.mkstemp(prefix=stage_prefix(real.name, "tmp"),
                                   suffix=real.suffix or ".tmp", dir=parent)
    except OSError as exc:
        raise _os_error(path, exc) from None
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
            raise _os_error(path, exc) from None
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
    try:
        return _check_output_dir(out, force, owned)
    except OutputError:
        raise
    except OSError as exc:        # a name or path too long, a loop of links
        raise _os_error(out, exc) from None


def _check_output_dir(out: Path, force: bool, owned) -> Path:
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
    """SIGINT, SIGTERM and SIGHUP held back for a few system calls (main thread only)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    sigs = set(_CAUGHT)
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
        sweep_stale(parent, final.name)
        stage = Path(tempfile.mkdtemp(prefix=stage_prefix(final.name, "new"), dir=parent))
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
                old = Path(tempfile.mkdtemp(prefix=stage_prefix(final.name, "old"), dir=parent))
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
        if isinstance(exc, OutputError) and str(stage) in str(exc):
            # name the directory the user asked for, not the staging one
            raise OutputError(str(exc).replace(str(stage), str(out))) from None
        if isinstance(exc, OSError) and not isinstance(exc, OutputError):
            raise _os_error(out, exc) from None
        raise
