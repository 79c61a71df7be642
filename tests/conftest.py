"""Shared fixtures and helpers.

The suite configures JAX once, before any test module runs: float64, and two CPU devices whatever
the number of cores (so the sharded paths are exercised, and compared with one device, on every
machine; a device count chosen through ``XLA_FLAGS`` is kept).

The suite is compile-bound, so it asks XLA's CPU compiler for quicker compiles (``XLA_FLAGS``,
see :data:`SUITE_XLA_FLAGS`): the classic emitters in every program (jaxresect's own programs
use them already, ``jaxresect._runtime.compile``; this extends them to the tests' ``jax.jit`` and
``jax.grad`` programs), and no LLVM optimisation in the fresh interpreters of the traced-gradient
checks, whose programs are compiled once and run on a few frames.  Both change how XLA compiles,
not what it computes: no fast-math either way, so the results agree with XLA's defaults to
rounding.  Without LLVM's optimisation the rounding differs a little more (see
:data:`FRESH_XLA_FLAGS`), so it stays on in the other tests, some of which compare two
derivative modes at 1e-12.  The benchmarks in experiments/ run as ``jaxresect.configure()``
sets XLA up (the classic emitters, LLVM's optimisation on) and check their answers there.
"""

import collections
import functools
import os
import subprocess
import sys

import numpy as np
import pytest

from jaxresect._runtime.config import QUICK_FLAG, _flag_works

SUITE_XLA_FLAGS = QUICK_FLAG
"""``XLA_FLAGS`` for every test process (``--xla_cpu_use_fusion_emitters=false``, what
``jaxresect.configure()`` sets).  Measured on the 2-core VM (2026-12-24, two checks
run side by side): test_grad_wrt_targets_any_length[1] took 62 s with XLA's defaults, 43 s
with this, 35 s with :data:`FRESH_XLA_FLAGS` added."""
FRESH_XLA_FLAGS = "--xla_backend_optimization_level=0"
"""... and for the fresh interpreters (:func:`in_fresh_process`): the smoother's gradient check
(test_grad_through_smooth_targets_focal_length_and_sigma) took 288 s with XLA's defaults and
157 s with both.  The whole suite took 20:22 with these, against 34:21 with XLA's defaults
(both runs on clean clones, 2-core VM).  Not for every test: without LLVM's optimisation the
suite took 16:44 but test_calibration_derivatives' jacfwd and jacrev differed by 2e-12 of the
largest element (its bound is 1e-12), and a narrow-field solve of 10,000 frames ran 2.7x
slower."""


def _missing(flags: str) -> str:
    """The entries of ``flags`` whose option ``XLA_FLAGS`` does not name yet (a choice made
    there is kept)."""
    current = os.environ.get("XLA_FLAGS", "")
    return " ".join(f for f in flags.split() if f.split("=")[0] not in current)


# XLA ends a process on a flag its jaxlib does not know: each addition is tried first in a
# short-lived interpreter (jaxresect._runtime.config's trial, which imports no JAX here), and a
# jaxlib
# that dropped one runs the suite with its defaults
_flags_work = functools.cache(lambda flags: _flag_works(flags, None))

if os.environ.get("JAXRESECT_SUITE_XLA_FLAGS") is None:  # once, in the first test process
    add = _missing(SUITE_XLA_FLAGS)
    ok = not add or _flags_work(add)
    os.environ["JAXRESECT_SUITE_XLA_FLAGS"] = "1" if ok else "0"
    if ok and add:
        os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " " + add).strip()

import jaxresect  # noqa: E402

# no persistent compilation cache in the suite: with it, XLA's CPU compiler crashed
# (segfault / abort in backend_compile_and_load) on the large traced-gradient programs of
# test_gradients after earlier compilations in the same process (jaxlib 0.10.2)
# (the CLI's configure() inside in-process command tests too: JAXRESECT_CACHE=0)
os.environ["JAXRESECT_CACHE"] = "0"
jaxresect.configure(x64=True, cpu_devices=2, cache=False)


ONE_BY_ONE = ("test_gradients.py", "test_derivatives.py")
"""Files whose checks are scheduled one by one (each compiles its own derivative programs, a
few minutes on one core): the slow tier spreads them over both workers."""


def pytest_collection_modifyitems(config, items):
    """Scheduling over the two xdist workers (``--dist loadgroup``): a test file is one group
    (its module fixtures and compiled solvers stay shared), except the :data:`ONE_BY_ONE`
    files, whose checks spread over both workers one by one."""
    for item in items:
        name = item.path.name
        group = item.nodeid if name in ONE_BY_ONE else name
        item.add_marker(pytest.mark.xdist_group(group))
    size = collections.Counter(item.path.name for item in items)
    # the longest first, so that the suite does not end with one worker waiting on the other:
    # the smoother's derivative checks, then the other derivative checks, test_exported.py
    # (three fresh interpreters), then the files, most tests first; xdist keeps this order
    # (``--no-loadscope-reorder``; its own order, by tests per group, put the one-test groups
    # last)
    first = {"test_derivatives.py": 0, "test_gradients.py": 0, "test_exported.py": 1}

    def order(it):
        name = it.path.name
        smooth = name in ONE_BY_ONE and ("smooth" in it.name or "budget" in it.name)
        return first.get(name, 2), not smooth, -size[name], name
    items.sort(key=order)


class compiles:
    """Counts XLA compilations inside a ``with`` block (JAX's backend-compile events)."""

    def __enter__(self):
        import jax.monitoring

        self.count = 0

        def listen(event, duration, **kwargs):
            if event == "/jax/core/compile/backend_compile_duration":
                self.count += 1

        self._listen = listen
        jax.monitoring.register_event_duration_secs_listener(listen)
        return self

    def __exit__(self, *exc):
        import jax.monitoring

        jax.monitoring.unregister_event_duration_listener(self._listen)
        return False


def in_fresh_process(request) -> bool:
    """Run this test in a fresh interpreter (and return True there was one to run it).

    jaxlib 0.10.2's CPU compiler crashed (segfault or abort in ``backend_compile_and_load``)
    when one process compiled several large programs after many others (the traced-gradient
    checks, and once test_exported's read-back kernels in a worker that had run other files),
    never in a fresh process; such checks therefore get their own."""
    if os.environ.get("JAXRESECT_FRESH_PROCESS") == "1":
        return False
    env = dict(os.environ, JAXRESECT_FRESH_PROCESS="1")
    add = _missing(FRESH_XLA_FLAGS)
    if os.environ.get("JAXRESECT_SUITE_XLA_FLAGS") == "1" and add and _flags_work(add):
        env["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " " + add).strip()
    # -m "": whatever its tier (the default options deselect the slow one)
    proc = subprocess.run([sys.executable, "-m", "pytest", "-q", "-n", "0", "-m", "", "-p",
                           "no:cacheprovider", request.node.nodeid],
                          cwd=str(request.config.rootpath), env=env, capture_output=True,
                          text=True, timeout=900)
    assert proc.returncode == 0, (proc.stdout + proc.stderr)[-4000:]
    return True


def central_difference(f, x, h=1e-6):
    """Jacobian of ``f`` at ``x`` by central differences (NumPy, float64); ``h`` is one step
    or one per element of ``x``."""
    x = np.asarray(x, dtype=float)
    h = np.broadcast_to(np.asarray(h, dtype=float), x.shape)
    f0 = np.asarray(f(x))
    J = np.zeros(f0.shape + x.shape)
    for idx in np.ndindex(x.shape):
        e = np.zeros_like(x)
        e[idx] = h[idx]
        J[(...,) + idx] = (np.asarray(f(x + e)) - np.asarray(f(x - e))) / (2 * h[idx])
    return J


def random_rotation(rng):
    """Uniformly distributed rotation matrix (from a random unit quaternion)."""
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    w, x, y, z = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def random_frame(rng, n=12, box=((-2, -2, 4), (2, 2, 8)), planar=False):
    """Object points and an OpenCV pose ``(rvec, tvec)``.

    Non-planar: camera-frame points uniform in ``box``, expressed in a random object frame.
    Planar: points on the object plane ``Z = 0`` (``X, Y`` in [-2, 2]), seen from 4-8 m with the
    plane tilted by up to 60 degrees.
    """
    import cv2

    if planar:
        X = np.c_[rng.uniform(-2, 2, (n, 2)), np.zeros(n)]
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        R = cv2.Rodrigues(axis * rng.uniform(0, np.deg2rad(60)))[0]
        t = np.array([rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5), rng.uniform(5, 7)])
        return X, cv2.Rodrigues(R)[0].ravel(), t
    Xc = rng.uniform(box[0], box[1], (n, 3))
    R = random_rotation(rng)
    t = rng.normal(size=3)
    X = (Xc - t) @ R  # R X + t = Xc
    return X, cv2.Rodrigues(R)[0].ravel(), t


@pytest.fixture
def rng():
    return np.random.default_rng(12345)
