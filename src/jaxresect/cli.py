"""The ``jaxresect`` command line.

Each subcommand lives in :mod:`jaxresect.commands` (one module per command, with a
``register(subparsers)`` function).  Any ``ValueError`` — bad input files, arguments — ends the
program with one line ``jaxresect: error: ...`` and exit status 2; never a traceback from inside
JAX.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys

__all__ = ["main", "COMMANDS"]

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


class JaxresectError(Exception):
    """An error to report as one line to the user (in addition to ``ValueError``)."""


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
        try:
            mod = importlib.import_module(f".commands.{name}", __package__)
        except ModuleNotFoundError as exc:
            if exc.name and exc.name.endswith(f"commands.{name}"):
                continue  # command not built (yet)
            raise
        mod.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    debug = os.environ.get("JAXRESECT_DEBUG", "") not in ("", "0")
    try:
        rc = args.func(args)
    except (ValueError, JaxresectError, FileNotFoundError, FileExistsError) as exc:
        if debug:
            raise
        msg = " ".join(str(exc).split())
        print(f"jaxresect: error: {msg}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("jaxresect: interrupted", file=sys.stderr)
        return 130
    return int(rc or 0)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
