"""Benchmark (issue 20): the cost of one gradient through jr.resect against one forward solve.

Scene: 9 targets in a 2 x 2 x 0.6 m field at ~6 m (f = 800 px), 0.3 px noise, smooth motion,
``--frames`` frames (default 10,000).  Quantity: the last frame's heave relative to the first,
and its standard deviation.  Timed in one process, warm (median of repeats) and cold (the first
call, compile included):

* forward, eager: ``jr.resect(...)`` (the answer path users call);
* forward, traced: the same under ``jax.jit``;
* gradient: ``jax.jit(jax.grad(...))`` with respect to the target coordinates, for the heave
  and for its sigma; and ``jax.grad(...)`` called without ``jit``, as the README does;
* the smoother: ``jr.smooth(...)`` eagerly, and ``jax.grad`` of its heave (eager: the smoother
  is differentiated at its eager answer), against the smoother's own forward call; with
  ``--windows CHUNK`` also in windows (``chunk_frames=CHUNK, overlap=256``);
* the uncertainty budget (poses from jr.resect held, 2 mm target sigmas): ``jax.grad`` of the
  last frame's total heave sigma w.r.t. the targets' sigmas, against the budget's forward;
* the calibration (20 synthetic chessboard views, 9 x 6 corners, 0.3 px): ``jax.grad`` of
  fx w.r.t. every corner, against ``calibrate``'s forward.

The ratio gradient / forward is the issue's measure (goal at most 3x on 10,000 frames).

    python experiments/bench_gradients.py [--frames 10000] [--record]
"""

from __future__ import annotations

import argparse
import datetime as dt
import os
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import jaxresect as jr

jr.configure()

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import _machine  # noqa: E402
import scenes  # noqa: E402

RESULTS = Path(__file__).parent / "results" / "gradients.md"


def timed(fn, repeats):
    t0 = time.perf_counter()
    jax.block_until_ready(fn())
    cold = time.perf_counter() - t0
    warm = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn())
        warm.append(time.perf_counter() - t0)
    return cold, float(np.median(warm))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=10000)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--record", action="store_true")
    ap.add_argument("--no-smooth", action="store_true", help="leave out jr.smooth's rows")
    ap.add_argument("--only-smooth", action="store_true", help="only jr.smooth's rows")
    ap.add_argument("--only-calibrate", action="store_true", help="only calibrate's rows")
    ap.add_argument("--windows", type=int, default=None, metavar="CHUNK",
                    help="also jr.smooth in windows of CHUNK + 256 frames (chunk_frames), its "
                         "forward and gradient")
    a = ap.parse_args()
    K, X, _, _, uv = scenes.narrow_field(a.frames, noise=0.3, n=9, f=800.0)
    cam = jr.Camera(K[0, 0], K[1, 1], K[0, 2], K[1, 2], np.zeros(5), width=1280, height=720)
    X = jnp.asarray(X)

    def heave(XX):
        return jr.resect(cam, XX, uv).motion().values[-1, 2]

    def sigma(XX):
        return jr.resect(cam, XX, uv).motion().sigmas[-1, 2]

    rows = []
    if not (a.only_smooth or a.only_calibrate):
        rows.append(("forward, eager", *timed(lambda: heave(X), a.repeats)))
        fwd_jit = jax.jit(heave)
        rows.append(("forward, jit", *timed(lambda: fwd_jit(X), a.repeats)))
        g = jax.jit(jax.grad(heave))
        rows.append(("grad heave, jit", *timed(lambda: g(X), a.repeats)))
        # the README's form: jax.grad called as it is, no jit around it (its trace and
        # compilation must be cached between calls, as jit's are)
        rows.append(("grad heave, no jit", *timed(lambda: jax.grad(heave)(X), a.repeats)))
        gs = jax.jit(jax.grad(sigma))
        rows.append(("grad sigma_heave, jit", *timed(lambda: gs(X), a.repeats)))
    if not (a.no_smooth or a.only_calibrate):
        # the smoother: eager forward, and its gradient (eager: jr.smooth is differentiated at
        # the eager answer, not under jit), the learned prior's response included
        def s_heave(XX):
            return jr.smooth(cam, XX, uv, fps=30.0).motion().values[-1, 2]

        rows.append(("smooth forward, eager", *timed(lambda: s_heave(X), a.repeats)))
        rows.append(("grad smooth heave, eager",
                     *timed(lambda: jax.grad(s_heave)(X), a.repeats)))
        if a.windows:
            def w_heave(XX):
                return jr.smooth(cam, XX, uv, fps=30.0,
                                 options=jr.SmoothOptions(chunk_frames=a.windows,
                                                          overlap=256)).motion().values[-1, 2]

            suffix = f", windows of {a.windows} + 256"
            rows.append(("smooth forward, eager" + suffix,
                         *timed(lambda: w_heave(X), a.repeats)))
            rows.append(("grad smooth heave, eager" + suffix,
                         *timed(lambda: jax.grad(w_heave)(X), a.repeats)))
    if not a.only_smooth:
        from jaxresect.budget import uncertainty_budget
        from jaxresect.calibration import calibrate
        from jaxresect.calibration.synthetic import synthetic_views

        if not a.only_calibrate:
            res = jr.resect(cam, X, uv)
            s0 = jnp.full((X.shape[0], 3), 0.002)

            def total(s):
                return uncertainty_budget(cam, X, uv, res, target_sigmas=s).sigma_total[-1, 2]

            rows.append(("budget forward, eager", *timed(lambda: total(s0), a.repeats)))
            rows.append(("grad budget sigma, eager", *timed(lambda: jax.grad(total)(s0),
                                                            a.repeats)))
        views = synthetic_views(np.random.default_rng(7), n_views=20, noise_px=0.3)
        objs, imgs = list(views.object_points), [jnp.asarray(i) for i in views.image_points]

        def fx(ii):
            return calibrate(objs, ii, views.image_size).camera.fx

        rows.append(("calibrate forward, eager", *timed(lambda: fx(imgs), a.repeats)))
        rows.append(("grad calibrate fx, eager", *timed(lambda: jax.grad(fx)(imgs),
                                                        a.repeats)))
    base = rows[0][2] if rows else None
    machine = _machine.machine()

    def ratio(name, warm):
        for key, what in (("smooth", "the smoother's"), ("budget", "the budget's"),
                          ("calibrate", "calibrate's")):
            if key in name:
                suffix = name[name.index(", windows"):] if ", windows" in name else ""
                fwd = next(w for n, _, w in rows if n == f"{key} forward, eager{suffix}")
                return f"{warm / fwd:5.2f}x {what} forward"
        return f"{warm / base:5.2f}x the eager forward"

    for name, cold, warm in rows:
        print(f"{name:26s} cold {cold:7.2f} s  warm {warm:7.3f} s  = {ratio(name, warm)}",
              flush=True)
    print(machine)
    if a.record:
        commit = _machine.commit()
        lines = [f"\n## {dt.date.today()}: {a.frames} frames x 9 targets, 0.3 px "
                 f"(code at {commit})\n", f"Machine: {machine}\n",
                 "| call | cold (s) | warm (s) | warm / its forward |", "|---|---|---|---|"]
        lines += [f"| {n} | {c:.2f} | {w:.3f} | {ratio(n, w).split('x')[0].strip()}x |"
                  for n, c, w in rows]
        with open(RESULTS, "a") as fh:
            fh.write("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
