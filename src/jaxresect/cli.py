"""The ``jaxresect`` command line.

Each subcommand lives in :mod:`jaxresect.commands` (one module per command, with a
``register(subparsers)`` function that imports nothing heavy: a command imports NumPy, OpenCV or
JAX only when it runs).  So ``--help`` and argument errors answer without loading JAX.  Before a
command that uses JAX runs, the command line calls :func:`jaxresect.configure` (float64, one CPU
device per core, the compilation cache); ``jaxresect track`` without ``--camera``/``--targets`` is
OpenCV work and never imports JAX.

Any ``ValueError`` (bad input files, arguments) ends the program with one line
``jaxresect: error: ...`` and exit status 2; never a traceback from inside JAX.
``JAXRESECT_DEBUG=1`` shows the traceback instead.  Ctrl-C ends it with ``jaxresect:
interrupted`` and status 130, leaving the old outputs (a latched SIGINT: see
:func:`jaxresect.io.fs.catch_interrupts`); SIGTERM and SIGHUP the same, with 143 and 129.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys

__all__ = ["main", "console_main", "build_parser", "COMMANDS"]

COMMANDS = (
    "demo",
    "run",
    "track",
    "calibrate",
    "resect",
    "design",
    "report",
    "simulate",
    "info",
)
"""Subcommand modules under :mod:`jaxresect.commands`, in the order ``--help`` lists them."""


def build_parser() -> argparse.ArgumentParser:
    from . import __version__

    parser = argparse.ArgumentParser(
        prog="jaxresect",
        description="Six degrees of freedom of a floating structure from a single video camera: "
                    "target tracking, DLT, vmapped least-squares space resection, motion-prior "
                    "smoothing, inverse resection.",
    )
    parser.add_argument("--version", action="version", version=f"jaxresect {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMANDS:
        importlib.import_module(f".commands.{name}", __package__).register(sub)
    return parser


def uses_jax(args: argparse.Namespace) -> bool:
    """Whether the parsed command will compute with JAX (and so needs :func:`configure` first).

    ``info`` configures JAX itself, after printing what needs no JAX; ``track`` uses JAX only
    for the pose of the targets (``--camera`` and ``--targets``).
    """
    if args.command == "info":
        return False
    if args.command == "track":
        return bool(getattr(args, "camera", None) or getattr(args, "targets", None))
    return True


def in_users_words(message: str, parser: argparse.ArgumentParser, command: str) -> str:
    """``message`` with each ``argument 'name'`` of the library's options that is one of the
    command's flags written as the user typed it (``argument --sigma-px``): the options are
    checked once, where they are made, and name their fields."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction) and command in action.choices:
            for opt in action.choices[command]._actions:
                if opt.option_strings and opt.dest:
                    flag = max(opt.option_strings, key=len)
                    message = message.replace(f"argument '{opt.dest}'", f"argument {flag}")
    return message


def _interrupted(name: str, status: int) -> int:
    print("jaxresect: interrupted" + ("" if name == "SIGINT" else f" ({name})"), file=sys.stderr)
    return status


def main(argv: list[str] | None = None) -> int:
    from .io.fs import catch_interrupts, interrupt_name, interrupt_status, raise_if_interrupted

    catch_interrupts()
    # OpenCV's own "[ WARN:...]" lines would come before ours: the command line keeps to its
    # one line (a user's own setting wins; the library never sets this)
    os.environ.setdefault("OPENCV_LOG_LEVEL", "ERROR")
    try:
        parser = build_parser()
        args = parser.parse_args(argv)
    except KeyboardInterrupt:
        return _interrupted(interrupt_name(), interrupt_status())
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    debug = os.environ.get("JAXRESECT_DEBUG", "") not in ("", "0")
    try:
        if uses_jax(args):
            from ._runtime.config import configure

            configure()
        rc = args.func(args)
        raise_if_interrupted()   # a KeyboardInterrupt swallowed where Python delivered it
    except (ValueError, FileNotFoundError, FileExistsError) as exc:
        if debug:
            raise
        msg = in_users_words(" ".join(str(exc).split()), parser, args.command)
        print(f"jaxresect: error: {msg}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return _interrupted(interrupt_name(), interrupt_status())
    except MemoryError:
        if debug:
            raise
        print("jaxresect: error: out of memory (try a shorter input or fewer frames at a time)",
              file=sys.stderr)
        return 2
    return int(rc or 0)


def console_main() -> None:
    """The console script ``jaxresect`` and ``python -m jaxresect.cli``: :func:`main`'s status as
    the exit status.

    After an interrupt (130, 143, 129) the process ends by ``os._exit`` once the streams are
    flushed, skipping the interpreter's finalization: under load the test suite saw a run
    print ``jaxresect: interrupted`` (main had returned 130) and still end by SIGINT
    (status -2).  CPython can do that at exit under ``-m`` (3.12 sets its "unhandled
    KeyboardInterrupt" flag when the interrupt ended code run from a string, even if caught),
    and a library's finalizer can re-deliver it; nothing is left to clean up by then (the
    staging directory went with the exception), so the status is made 130 for certain (129
    and 143 after SIGHUP and SIGTERM)."""
    rc = main()
    if rc in (129, 130, 143):
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except (OSError, ValueError):
                pass
        os._exit(rc)
    sys.exit(rc)


if __name__ == "__main__":  # pragma: no cover
    console_main()
