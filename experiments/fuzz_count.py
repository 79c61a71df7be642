"""The hostile-input harness (issues 18 and 44), counted: every case of ``tests/test_fuzz.py``
and ``tests/test_interrupt.py`` (each asserting its one expected line, or that nothing is left
behind), run, and the count of cases handled recorded with the commit.

    python experiments/fuzz_count.py [--record]
"""

from __future__ import annotations

import argparse
import datetime as dt
import os
import re
import subprocess
import sys
from pathlib import Path

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import _machine  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
FILES = ("tests/test_fuzz.py", "tests/test_interrupt.py")


def _count(args: list[str]) -> dict:
    out = subprocess.run([sys.executable, "-m", "pytest", *args, "-m", "", "-rA",
                          "-p", "no:cacheprovider"], cwd=ROOT, capture_output=True, text=True)
    # one line per case in the short summary: PASSED / FAILED / ERROR / XFAIL / SKIPPED
    found: dict = {}
    for word in re.findall(r"^(PASSED|FAILED|ERROR|XFAIL|SKIPPED) ", out.stdout, re.M):
        key = {"PASSED": "passed", "FAILED": "failed", "ERROR": "error", "XFAIL": "xfailed",
               "SKIPPED": "skipped"}[word]
        found[key] = found.get(key, 0) + 1
    return found


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--record", action="store_true")
    args = ap.parse_args()
    rows = []
    total = handled = 0
    for f in FILES:
        c = _count([f])
        n = sum(c.values())
        ok = c.get("passed", 0) + c.get("xfailed", 0)
        total += n
        handled += ok
        rows.append(f"| {f} | {n} | {ok} | {c.get('failed', 0) + c.get('error', 0)} |")
    lines = [f"## {dt.date.today()}, commit {_machine.commit()}", "",
             f"Machine: {_machine.cpu_name()}", "",
             f"{total} hostile cases, {handled} handled as expected (one line naming the "
             "problem, exit status 2, nothing created or changed; or the expected warning; or "
             "nothing left behind an interrupt).", "",
             "| file | cases | handled | not |", "|---|---|---|---|", *rows]
    text = "\n".join(lines) + "\n\n"
    print(text)
    if args.record:
        _machine.append_record(ROOT / "experiments" / "results" / "fuzz.md",
                               "Hostile inputs: the harness's count", text)


if __name__ == "__main__":
    main()
