"""The machine line every benchmark prints and records: CPU, cores, OS, Python, package
versions and JAX devices (the ratios are the evidence; this says where they were measured)."""

from __future__ import annotations

import os
import platform
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

DEFAULT_PACKAGES = ("jax", "jaxlib", "numpy", "opencv-python-headless")


def cpu_name() -> str:
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def machine(*extra_packages: str) -> str:
    """``"<cpu>, N cores, <OS>, python X, jax Y, ..., devices [...]"``."""
    import jax

    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    parts = [cpu_name(), f"{cores} cores", f"{platform.system()} {platform.release()}",
             f"python {platform.python_version()}"]
    for name in DEFAULT_PACKAGES + tuple(extra_packages):
        try:
            parts.append(f"{name.replace('-python-headless', '')} {version(name)}")
        except PackageNotFoundError:
            parts.append(f"{name} (not installed)")
    parts.append(f"devices {[str(d) for d in jax.devices()]}")
    return ", ".join(parts)


def commit() -> str:
    """The short hash of the checked-out commit, with ``+dirty`` when the library or the
    experiments differ from it (what a recorded result measured)."""
    import subprocess
    from pathlib import Path

    root = Path(__file__).resolve().parent.parent
    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=root,
                              capture_output=True, text=True, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--", "src", "experiments/*.py"],
                               cwd=root, capture_output=True, text=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return head + ("+dirty" if dirty else "")


def append_record(path: Path, title: str, text: str) -> None:
    """Append ``text`` (ending in a newline) to the record ``path``, its ``# title`` first when
    the file is new: a record keeps its history, each run a dated section of its own."""
    path.parent.mkdir(parents=True, exist_ok=True)
    head = "" if path.exists() else f"# {title}\n\n"
    with open(path, "a") as f:
        f.write(head + text)
