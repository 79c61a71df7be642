"""The solver's kernels (and the 6DOF call) kept on disk between processes
(jaxresect._runtime.exported, issue 14): a run that reads them back gives the answer of a run that
traces, bit for bit, and a corrupt file only means tracing again."""

import dataclasses

import cv2
import numpy as np
import pytest

import jaxresect as jr
from jaxresect._runtime import exported as _exported
from jaxresect.resection import AdjustmentOptions
from jaxresect.resection.frames import Frames

from conftest import in_fresh_process

pytestmark = pytest.mark.slow

CAM = jr.Camera(800.0, 800.0, 320.0, 240.0, np.array([-0.1, 0.02, 0, 0, 0]), width=640,
                height=480)


def _scene():
    rng = np.random.default_rng(4)
    X = rng.uniform(-1.0, 1.0, (9, 3))
    rv = np.c_[np.pi + rng.normal(0, 0.1, 6), rng.normal(0, 0.1, (6, 2))]
    tv = np.c_[rng.uniform(-0.2, 0.2, (6, 2)), rng.uniform(5, 6, 6)]
    uv = np.stack([cv2.projectPoints(X, r, t, np.asarray(CAM.K), np.asarray(CAM.dist))[0][:, 0]
                   for r, t in zip(rv, tv)])
    uv = uv + rng.normal(0, 0.5, uv.shape)
    uv[2, :6] = np.nan                  # a frame with too few points
    uv[4, 0] += 40.0                    # a blunder for the robust loss
    return X, uv


def _answer(res):
    m = res.motion()                       # the 6DOF call is kept too
    return [np.asarray(a) for a in (res.R, res.t, res.status, res.covariance, res.residuals,
                                    res.outliers, res.iterations, res.starts, m.values,
                                    m.covariance)]


def test_read_back_kernels_give_the_traced_answer(tmp_path, monkeypatch, request):
    if in_fresh_process(request):
        return
    X, uv = _scene()
    opts = AdjustmentOptions(chunk_size=8, robust="huber")
    kw = dict(options=opts)
    monkeypatch.setattr(_exported, "_memory", {})
    monkeypatch.setattr(_exported, "_folder", lambda: None)
    traced = _answer(jr.resect(CAM, X, uv, **kw))          # the jitted kernels, no export

    monkeypatch.setattr(_exported, "_folder", lambda: tmp_path)
    export = _exported._export
    exported = []
    monkeypatch.setattr(_exported, "_export", lambda *a: exported.append(a) or export(*a))
    ahead, prepared = _exported.ahead, []

    def counted(*a):
        ahead(*a)
        prepared.append(len(_exported._ahead))
    monkeypatch.setattr(_exported, "ahead", counted)
    written = _answer(jr.resect(CAM, X, uv, **kw))         # exported, saved, run
    files = sorted(tmp_path.glob("*.bin"))
    # candidates, Levenberg-Marquardt (robust, then plain), outliers, the report, the 6DOF
    assert len(files) >= 6, files
    # the candidates, the first round and the report were prepared ahead (traced then,
    # compiled in the background) and their calls found them: no kernel traced twice
    assert prepared == [1, 2, 3]
    assert len(exported) == len(files)
    assert not _exported._ahead                            # each one found by its call
    monkeypatch.setattr(_exported, "_memory", {})          # a new process: read back
    exported_again = []
    monkeypatch.setattr(_exported, "_export", lambda *a: exported_again.append(a) or export(*a))
    read = _answer(jr.resect(CAM, X, uv, **kw))
    assert not exported_again                              # every kernel read back
    assert sorted(tmp_path.glob("*.bin")) == files
    for a, b, c in zip(traced, written, read):
        np.testing.assert_array_equal(b, a)
        np.testing.assert_array_equal(c, a)

    # a torn or foreign file (here the smallest: one kernel compiled again): traced again,
    # the same answer
    min(files, key=lambda f: f.stat().st_size).write_bytes(b"not an export")
    monkeypatch.setattr(_exported, "_memory", {})
    again = _answer(jr.resect(CAM, X, uv, **kw))
    assert len(exported_again) == 1
    for a, b in zip(traced, again):
        np.testing.assert_array_equal(b, a)



def test_a_second_device_joins_once_its_program_is_ready(tmp_path, monkeypatch, request):
    """With the devices left to jaxresect, a device after the first takes chunks of a long
    stage once the kernel's saved program is compiled for it (started in the background by
    that stage); until then the first device takes them.  The answer is one device's, bit for
    bit, before and after it joins."""
    if in_fresh_process(request):
        return
    import jax

    if len(jax.devices()) < 2:   # conftest.py asks for two CPU devices; one accelerator
        pytest.skip("one device")
    X, uv = _scene()
    uv = np.tile(uv, (30, 1, 1))             # 180 frames: 23 chunks of 8 (19 of them in the
    #                                          first round: one frame in six has too few points)
    opts = AdjustmentOptions(chunk_size=8)
    assert -(-len(uv) // 8) >= Frames.SPREAD
    for name in ("_memory", "_placed", "_exports"):
        monkeypatch.setattr(_exported, name, {})
    monkeypatch.setattr(_exported, "_folder", lambda: tmp_path)
    one = _answer(jr.resect(CAM, X, uv,
                            options=dataclasses.replace(opts, devices=jax.devices()[:1])))
    assert not _exported._placed                     # chosen devices: nothing prepared
    asked = []
    on_device = _exported._on_device

    def spy(*a):
        program = on_device(*a)
        asked.append(program is not None)
        return program
    monkeypatch.setattr(_exported, "_on_device", spy)
    first = _answer(jr.resect(CAM, X, uv, options=opts))
    jobs = list(_exported._placed.values())
    assert len(jobs) >= 3                            # candidates, a round, the report
    for job in jobs:
        job.result()                                 # compiled without error
    asked.clear()
    second = _answer(jr.resect(CAM, X, uv, options=opts))
    assert sum(asked) >= 3 * 8                       # the second device ran half the chunks
    for a, b, c in zip(one, first, second):
        np.testing.assert_array_equal(b, a)
        np.testing.assert_array_equal(c, a)

def _waves(frames=48, fps=25.0):
    rng = np.random.default_rng(9)
    X = rng.uniform(-1.0, 1.0, (9, 3))
    t = np.arange(frames) / fps
    rv = np.c_[np.pi + 0.05 * np.sin(2 * np.pi * 0.3 * t), 0.04 * np.sin(2 * np.pi * 0.2 * t),
               np.full(frames, 0.02)]
    tv = np.c_[0.1 * np.sin(2 * np.pi * 0.25 * t), np.zeros(frames),
               5.5 + 0.2 * np.sin(2 * np.pi * 0.2 * t)]
    uv = np.stack([cv2.projectPoints(X, r, tt, np.asarray(CAM.K), np.asarray(CAM.dist))[0][:, 0]
                   for r, tt in zip(rv, tv)])
    return X, uv + rng.normal(0, 0.3, uv.shape)


def _smoothed(sm):
    return [np.asarray(a) for a in (sm.R, sm.t, sm.status, sm.covariance, sm.state,
                                    sm.state_sigmas, sm.prior.sigma, sm.log_evidence_value)]


def test_read_back_smoother_gives_the_traced_answer(tmp_path, monkeypatch, request):
    """The smoother's programs (its linearisation, the prior's learning, the MAP solve's Kalman
    pass and its solution at the decided states; sharded over the frames when there are two
    devices) read back from disk give the traced answer bit for bit, and none is exported
    twice."""
    if in_fresh_process(request):
        return
    X, uv = _waves()
    monkeypatch.setattr(_exported, "_memory", {})
    monkeypatch.setattr(_exported, "_folder", lambda: None)
    res = jr.resect(CAM, X, uv)
    traced = _smoothed(jr.smooth(CAM, X, uv, fps=25.0, init=res))

    monkeypatch.setattr(_exported, "_folder", lambda: tmp_path)
    names = []
    export = _exported._export
    monkeypatch.setattr(_exported, "_export", lambda *a: names.append(a[0]) or export(*a))
    written = _smoothed(jr.smooth(CAM, X, uv, fps=25.0, init=res))
    # the four programs: the linearisation, Whittle's fit, the Kalman pass, the solution
    assert len(names) == 4 and len(list(tmp_path.glob("*.bin"))) == 4
    monkeypatch.setattr(_exported, "_memory", {})          # a new process: read back
    read = _smoothed(jr.smooth(CAM, X, uv, fps=25.0, init=res))
    assert len(names) == 4                                 # nothing exported again
    for a, b, c in zip(traced, written, read):
        np.testing.assert_array_equal(b, a)
        np.testing.assert_array_equal(c, a)
