"""The programs XLA compiles before a new user's first results: each program, its size, its
compile time and the call that builds it.

Each call runs in a fresh process with an empty compilation cache and no kept programs
(``JAXRESECT_CACHE=0``, ``JAXRESECT_EXPORT=0``), as a new user meets it, on the narrow 3D
field of ``scenes.py`` (101 frames x 12 targets, then a second video length, 173 frames):

* ``resect``: ``jr.configure()`` and the first ``jr.resect``;
* ``resect, second length``: then a ``jr.resect`` of another length (another bucket);
* ``grad resect``: the first ``jax.grad`` of the last frame's heave through ``jr.resect``;
* ``smooth``: the first ``jr.smooth`` (fps 30, the learned prior);
* ``grad smooth``: the first ``jax.grad`` of the last frame's heave through ``jr.smooth``.

JAX's compile log (``jax_log_compiles``) names each program and its compile time; XLA's
``--xla_dump_to`` gives each program's HLO (its instruction count before optimisation).  The
table is printed (and with ``--record`` written to experiments/results/programs.md); the wall
clock of each call, compiles included, is printed beside the sum of its compile times.

    python experiments/compile_programs.py [--record] [--top 12]
"""

from __future__ import annotations

import argparse
import collections
import datetime as dt
import json
import os
import re
import subprocess
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _machine  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "experiments" / "results" / "programs.md"

CHILD = r'''
import json, logging, sys, time
sys.path.insert(0, {experiments!r})
t0 = time.perf_counter()
import jaxresect as jr
jr.configure()
import jax
jax.config.update("jax_log_compiles", True)
records = []
class Grab(logging.Handler):
    def emit(self, rec):
        m = rec.getMessage()
        if "Finished XLA compilation of" in m or "Finished jaxpr to MLIR" in m:
            records.append((time.perf_counter() - t0, m))
h = Grab(); h.setLevel(logging.DEBUG)
for name in ("jax._src.interpreters.pxla", "jax._src.dispatch", "jax"):
    lg = logging.getLogger(name); lg.addHandler(h); lg.setLevel(logging.DEBUG)
import numpy as np
import scenes
t_import = time.perf_counter() - t0
what = {what!r}
K, X, _, _, uv = scenes.narrow_field(101, noise=0.3, seed=0)
cam = jr.Camera.from_opencv(K, None, (1280, 720))
t1 = time.perf_counter()
if what == "resect":
    jax.block_until_ready(jr.resect(cam, X, uv).R)
elif what == "resect2":
    jax.block_until_ready(jr.resect(cam, X, uv).R)
    t1 = time.perf_counter()
    uv2 = scenes.narrow_field(173, noise=0.3, seed=0)[4]
    jax.block_until_ready(jr.resect(cam, X, uv2).R)
elif what == "grad_resect":
    f = lambda X: jr.resect(cam, X, uv).motion().values[-1, 2]
    jax.block_until_ready(jax.grad(f)(jax.numpy.asarray(X)))
elif what == "smooth":
    jax.block_until_ready(jr.smooth(cam, X, uv, fps=30.0).R)
elif what == "grad_smooth":
    f = lambda X: jr.smooth(cam, X, uv, fps=30.0).motion().values[-1, 2]
    jax.block_until_ready(jax.grad(f)(jax.numpy.asarray(X)))
wall = time.perf_counter() - t1
print("RESULT " + json.dumps({{"import_s": t_import, "wall_s": wall, "log": records}}))
'''

CALLS = {"resect": "first jr.resect (101 frames)",
         "resect2": "a second length (173 frames), after the first",
         "grad_resect": "first jax.grad through jr.resect",
         "smooth": "first jr.smooth",
         "grad_smooth": "first jax.grad through jr.smooth"}

COMPILE = re.compile(r"Finished XLA compilation of (.+?) in ([0-9.eE+-]+) sec")


def hlo_sizes(dump: Path) -> dict[str, list[int]]:
    """Instruction counts of each dumped module, by its name (``jit_<fn>``)."""
    sizes = collections.defaultdict(list)
    for p in dump.glob("*.before_optimizations.txt"):
        m = re.match(r"module_\d+\.(.+?)\.before_optimizations\.txt", p.name)
        if m:
            text = p.read_text(errors="replace")
            sizes[m.group(1)].append(sum(1 for line in text.splitlines() if " = " in line))
    return sizes


def run(what: str) -> dict:
    dump = Path(tempfile.mkdtemp(prefix="hlo-"))
    env = dict(os.environ, JAXRESECT_CACHE="0", JAXRESECT_EXPORT="0",
               XLA_FLAGS=(os.environ.get("XLA_FLAGS", "") + f" --xla_dump_to={dump}").strip())
    code = CHILD.format(experiments=str(Path(__file__).resolve().parent), what=what)
    proc = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                          text=True)
    line = [x for x in proc.stdout.splitlines() if x.startswith("RESULT ")]
    if proc.returncode != 0 or not line:
        raise SystemExit(f"{what}: failed\n{proc.stderr[-3000:]}")
    out = json.loads(line[0][len("RESULT "):])
    programs = collections.defaultdict(lambda: [0, 0.0])
    for _, msg in out["log"]:
        m = COMPILE.search(msg)
        if m:
            programs[m.group(1)][0] += 1
            programs[m.group(1)][1] += float(m.group(2))
    out["programs"] = dict(programs)
    out["hlo"] = hlo_sizes(dump)
    return out


def hlo_of(name: str, hlo: dict) -> str:
    key = "jit_" + name.removeprefix("jit(").removesuffix(")")
    sizes = hlo.get(key) or []
    return "" if not sizes else f"{max(sizes):,}"


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--record", action="store_true", help=f"append to {RESULTS.name}")
    ap.add_argument("--top", type=int, default=12, help="programs shown per call (default 12)")
    ap.add_argument("--only", choices=sorted(CALLS), nargs="*", default=None)
    args = ap.parse_args()
    lines, summary = [], []
    for what in args.only or CALLS:
        out = run(what)
        progs = sorted(out["programs"].items(), key=lambda kv: -kv[1][1])
        total = sum(s for _, s in out["programs"].values())
        n = sum(c for c, _ in out["programs"].values())
        summary.append(f"| {CALLS[what]} | {out['wall_s']:.1f} | {n} | {total:.1f} | "
                       f"{out['import_s']:.1f} |")
        for name, (count, secs) in progs[:args.top]:
            lines.append(f"| {CALLS[what]} | `{name}` | {count} | {secs:.2f} | "
                         f"{hlo_of(name, out['hlo'])} |")
        rest = progs[args.top:]
        if rest:
            lines.append(f"| {CALLS[what]} | {len(rest)} others | "
                         f"{sum(c for _, (c, _) in rest)} | "
                         f"{sum(s for _, (_, s) in rest):.2f} | |")
        print(summary[-1], flush=True)
    import jaxresect as jr

    jr.configure()
    text = "\n".join([
        f"## {dt.date.today()}: the programs of a new user's first calls "
        f"(code at {_machine.commit()})", "",
        f"Machine: {_machine.machine()}", "",
        "| call | wall s (compiles included) | programs compiled | their compile s | "
        "import + configure s |", "|---|---|---|---|---|", *summary, "",
        "| call | program | compiles | compile s | HLO instructions (largest) |",
        "|---|---|---|---|---|", *lines, ""])
    print(text)
    if args.record:
        _machine.append_record(RESULTS, "Programs compiled before the first results "
                               "(experiments/compile_programs.py)", text + "\n")


if __name__ == "__main__":
    main()
