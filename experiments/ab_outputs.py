"""The same job's outputs under two versions of the code: byte for byte, and where they differ,
by how much.

Runs ``jaxresect demo`` (the embedded default scene, the whole pipeline) once under each
source tree, each in a fresh process with an empty compilation cache, and compares every file
the run wrote: identical bytes, or the largest difference of each numeric column of a CSV
table (absolute, and relative to the column's spread).  The wall-clock time of each demo (a
new user's first run) is printed beside it.

    git worktree add /tmp/old <commit>
    python experiments/ab_outputs.py /tmp/old/src src [--seconds 5] [--record]
"""

from __future__ import annotations

import argparse
import csv
import datetime as dt
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _machine  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "experiments" / "results" / "ab_outputs.md"


def commit_of(src: Path) -> str:
    out = subprocess.run(["git", "-C", str(src), "rev-parse", "--short", "HEAD"],
                         capture_output=True, text=True)
    dirty = subprocess.run(["git", "-C", str(src), "status", "--porcelain", "--", "."],
                           capture_output=True, text=True).stdout.strip()
    return out.stdout.strip() + ("+changes" if dirty else "")


def run_demo(src: Path, out: Path, seconds: float) -> float:
    env = dict(os.environ, PYTHONPATH=str(src.resolve()),
               JAXRESECT_CACHE_DIR=tempfile.mkdtemp(prefix="ab-cache-"))
    t = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "jaxresect.cli", "demo", "--out", str(out),
                           "--seconds", str(seconds), "--no-progress", "--force"],
                          env=env, capture_output=True, text=True, cwd=tempfile.gettempdir())
    wall = time.perf_counter() - t
    if proc.returncode != 0:
        raise SystemExit(f"demo under {src} failed:\n{proc.stderr[-3000:]}")
    return wall


def table(path: Path):
    with open(path, newline="") as f:
        rows = list(csv.reader(row for row in f if not row.startswith("#")))
    return rows[0], rows[1:]


def compare_csv(a: Path, b: Path) -> list[str]:
    ha, ra = table(a)
    hb, rb = table(b)
    if ha != hb or len(ra) != len(rb):
        return [f"columns or rows differ ({len(ha)}x{len(ra)} vs {len(hb)}x{len(rb)})"]
    out = []
    for j, name in enumerate(ha):
        ca, cb = [r[j] for r in ra], [r[j] for r in rb]
        if ca == cb:
            continue
        try:
            xa = np.array([float(v) if v else np.nan for v in ca])
            xb = np.array([float(v) if v else np.nan for v in cb])
        except ValueError:
            out.append(f"{name}: text differs")
            continue
        if not np.array_equal(np.isnan(xa), np.isnan(xb)):
            out.append(f"{name}: missing values differ")
            continue
        d = np.nanmax(np.abs(xa - xb))
        spread = np.nanstd(xa)
        out.append(f"{name}: max |diff| {d:.3g} ({d / spread if spread > 0 else np.inf:.2g} "
                   f"of its spread)")
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("old", type=Path, help="the first source tree (its src/ folder)")
    ap.add_argument("new", type=Path, help="the second source tree (its src/ folder)")
    ap.add_argument("--seconds", type=float, default=5.0, help="demo length (default 5)")
    ap.add_argument("--record", action="store_true", help=f"append to {RESULTS.name}")
    args = ap.parse_args()
    work = Path(tempfile.mkdtemp(prefix="ab-"))
    walls = {}
    for name, src in (("old", args.old), ("new", args.new)):
        walls[name] = run_demo(src, work / name, args.seconds)
        print(f"{name} ({commit_of(src)}): demo {walls[name]:.1f} s", flush=True)
    lines = []
    files = sorted(p.relative_to(work / "old") for p in (work / "old").rglob("*") if p.is_file())
    for rel in files:
        a, b = work / "old" / rel, work / "new" / rel
        if not b.exists():
            lines.append(f"| {rel} | missing in the new run |")
        elif a.read_bytes() == b.read_bytes():
            lines.append(f"| {rel} | identical bytes |")
        elif rel.suffix == ".csv":
            lines.append(f"| {rel} | " + "; ".join(compare_csv(a, b)) + " |")
        else:
            lines.append(f"| {rel} | bytes differ |")
    extra = sorted(p.relative_to(work / "new") for p in (work / "new").rglob("*")
                   if p.is_file() and not (work / "old" / p.relative_to(work / "new")).exists())
    lines += [f"| {rel} | only in the new run |" for rel in extra]
    import jaxresect as jr

    jr.configure()      # for the machine line's devices (after both runs: nothing beside them)
    text = "\n".join([
        f"## {dt.date.today()}: `jaxresect demo --seconds {args.seconds:g}`, "
        f"{commit_of(args.old)} against {commit_of(args.new)}", "",
        f"Machine: {_machine.machine()}", "",
        f"Wall clock of each demo (a fresh process, empty compilation cache): "
        f"{walls['old']:.1f} s and {walls['new']:.1f} s.", "",
        "| file | old against new |", "|---|---|", *lines, ""])
    print(text)
    if args.record:
        _machine.append_record(RESULTS, "The same job under two versions of the code "
                               "(experiments/ab_outputs.py)", text + "\n")


if __name__ == "__main__":
    main()
