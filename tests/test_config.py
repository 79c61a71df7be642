"""Importing jaxresect changes nothing global; :func:`jaxresect.configure` does, when called.

Checked in a fresh interpreter (this process was configured by conftest.py), against JAX's own
view of its state: the config values, whether the backend has started, the device list.
"""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

SRC = str(Path(__file__).resolve().parents[1] / "src")

CHILD = r"""
import json, os, sys
out = {}
import jaxresect as jr
from jaxresect.cli import main
try:
    main(["--help"])
except SystemExit:
    pass
out["jax_after_help"] = "jax" in sys.modules
import jaxresect.resection, jaxresect.smoothing, jaxresect.design, jaxresect.synthetic
import jaxresect.camera, jaxresect.tracking, jaxresect.report
import jax
from jax._src import xla_bridge
out["backend_started_on_import"] = xla_bridge.backends_are_initialized()
out["x64_on_import"] = bool(jax.config.jax_enable_x64)
out["cache_on_import"] = jax.config.jax_compilation_cache_dir
out["cpu_devices_on_import"] = jax.config.jax_num_cpu_devices
try:
    jr._runtime.config.require_x64("jaxresect.resect")
except ValueError as e:
    out["error"] = str(e)
out["config"] = list(vars(jr.configure(cpu_devices=3, cache=sys.argv[1])).values())
out["xla_flags"] = os.environ.get("XLA_FLAGS", "")
jr._runtime.config.require_x64("jaxresect.resect")
out["devices"] = len(jax.devices("cpu"))
out["dtype"] = str(jax.numpy.asarray(1.0).dtype)
print(json.dumps(out))
"""


def _child(cache, **extra):
    env = {k: v for k, v in os.environ.items()
           if not k.startswith(("JAX_", "JAXRESECT_", "XLA_"))}
    env["PYTHONPATH"] = SRC + os.pathsep + env.get("PYTHONPATH", "")
    proc = subprocess.run([sys.executable, "-c", CHILD, str(cache)], env={**env, **extra},
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout.strip().splitlines()[-1])


@pytest.mark.slow
def test_import_is_inert_and_configure_sets_jax_up(tmp_path):
    cache = tmp_path / "cache"
    out = _child(cache)
    assert out["jax_after_help"] is False                       # --help loads no JAX
    assert out["backend_started_on_import"] is False            # no array made at import
    assert out["x64_on_import"] is False
    assert out["cache_on_import"] in (None, "")
    assert out["cpu_devices_on_import"] == -1                   # JAX's default left alone
    assert "jaxresect.resect needs float64" in out["error"]
    assert "jaxresect.configure()" in out["error"]
    assert out["config"] == [True, 3, str(cache), True]
    assert cache.is_dir()
    assert out["devices"] == 3
    assert out["dtype"] == "float64"
    # the quick-compile flag, tried once in a short-lived interpreter, its answer kept
    assert out["xla_flags"] == "--xla_cpu_use_fusion_emitters=false"
    (known,) = (tmp_path / "cache-flags").iterdir()
    assert known.read_text() == "1"
    # the answer kept is used (a "0" there: no flag), and the switch turns it off
    known.write_text("0")
    assert _child(cache)["config"][3] is False
    off = _child(tmp_path / "other", JAXRESECT_QUICK_COMPILE="0")
    assert off["config"][3] is False and off["xla_flags"] == ""
    no_cache = _child(tmp_path / "third", JAXRESECT_CACHE="0")   # no trial run at every start
    assert no_cache["config"][2:] == [None, False] and no_cache["xla_flags"] == ""
    # a flag the user chose is left as it is
    mine = _child(cache, XLA_FLAGS="--xla_cpu_use_fusion_emitters=true")
    assert mine["config"][3] is False
    assert mine["xla_flags"] == "--xla_cpu_use_fusion_emitters=true"


def test_a_flag_this_jaxlib_does_not_know_is_not_set(tmp_path):
    """XLA ends a process on an unknown ``XLA_FLAGS`` entry: the probe sees that in its own
    interpreter, and says so (and keeps the answer)."""
    from jaxresect._runtime.config import _flag_works

    known = tmp_path / "flags" / "bogus"
    assert _flag_works("--xla_no_such_flag_here=true", known) is False
    assert known.read_text() == "0"


def test_compile_options_reach_top_level_programs_only_and_fall_back(monkeypatch):
    """jaxresect's programs are compiled with XLA options (jaxresect._runtime.compile) where JAX
    accepts them, at the top level; nested in another trace, under ``grad``, or with a jaxlib
    that does not know the option, they are compiled as plain ``jit`` would, with the same
    answer."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    from jaxresect._runtime import compile as _compile

    fn = lambda x, n=2: jnp.sin(x) * n  # noqa: E731
    ref = jax.jit(fn)
    f = _compile.jit(fn)
    g = _compile.filter_jit(fn)
    x = jnp.linspace(0.1, 1.0, 3)
    monkeypatch.delenv("JAXRESECT_QUICK_COMPILE", raising=False)
    assert _compile.options() == {"xla_cpu_use_fusion_emitters": False}
    for h in (f, g):
        np.testing.assert_array_equal(h(x), ref(x))
        assert h._top is not h._nested                       # the options, at the top level
        np.testing.assert_array_equal(jax.grad(lambda y: h(y).sum())(x), jnp.cos(x) * 2)
        np.testing.assert_array_equal(jax.jvp(h, (x,), (x,))[1], jnp.cos(x) * 2 * x)
        np.testing.assert_array_equal(jax.jit(lambda y: h(y))(x), ref(x))
        np.testing.assert_array_equal(jax.jit(lambda y: y + h(x))(x), x + ref(x))
    monkeypatch.setenv("JAXRESECT_QUICK_COMPILE", "0")
    assert _compile.options() is None
    monkeypatch.delenv("JAXRESECT_QUICK_COMPILE")
    # a jaxlib without the option: one probe, then XLA's defaults
    monkeypatch.setattr(_compile, "QUICK", (("xla_no_such_option_here", False),))
    monkeypatch.setattr(_compile, "_probed", [])
    assert _compile.options() is None
    k = _compile.jit(fn)
    np.testing.assert_array_equal(k(x), ref(x))
    assert k._top is k._nested


def test_kept_programs_are_keyed_by_the_whole_package_source():
    """A changed solver anywhere in the package never reuses a program kept on disk (the key
    once hashed only ``_runtime/``: a changed ``smoothing/learning.py`` ran its old program)."""
    from pathlib import Path

    from jaxresect._runtime import exported

    root = Path(exported.__file__).parent.parent
    files = {p.relative_to(root).as_posix() for p in exported.source_files()}
    assert {"smoothing/learning.py", "resection/adjustment.py", "rig.py",
            "_runtime/exported.py"} <= files
    assert len(files) == len(list(root.rglob("*.py")))
