"""Frames sharded over devices and long videos in blocks: the answer must not change."""

import jax
import numpy as np
import pytest

import jaxresect as jr
from test_resection import CAM, F, make_targets, project, random_poses


@pytest.fixture(scope="module")
def frames():
    rng = np.random.default_rng(23)
    X = make_targets(rng)
    rv, tv = random_poses(rng, F)
    uv = project(X, rv, tv) + rng.normal(0, 0.5, (F, 12, 2))
    uv[5, :8] = np.nan  # a frame with too few targets must not matter either
    return X, uv


def _same(a, b, atol=1e-8):
    for name in ("R", "t", "status", "rms_px", "sigma0", "parameters", "covariance",
                 "pose_covariance"):
        np.testing.assert_allclose(np.asarray(getattr(a, name)), np.asarray(getattr(b, name)),
                                   atol=atol, err_msg=name)


@pytest.mark.slow
def test_one_and_two_devices_agree(frames):
    X, uv = frames
    if len(jax.devices()) < 2:   # conftest.py asks for two CPU devices; one accelerator
        pytest.skip("one device: nothing to shard over")
    # the chunks in turn on each device
    two = jr.resect(CAM, X, uv, options=jr.AdjustmentOptions(devices=jax.devices()[:2]))
    one = jr.resect(CAM, X, uv, options=jr.AdjustmentOptions(devices=jax.devices()[:1]))
    _same(one, two)
    assert int(two.status[5]) == jr.Status.TOO_FEW_POINTS


@pytest.mark.slow
def test_chunks_agree_with_one_call(frames):
    """The answer does not depend on how the frames are chunked; progress counts the frames."""
    X, uv = frames
    whole = jr.resect(CAM, X, uv)
    done = []
    chunks = jr.resect(CAM, X, uv, options=jr.AdjustmentOptions(chunk_size=64),
                       progress=lambda stage, d, total: done.append((stage, d, total)))
    _same(whole, chunks)
    counts = [d for stage, d, total in done if stage == "resect"]
    assert counts == sorted(counts) and counts[-1] == F and len(counts) >= 2


def test_block_size_is_deprecated():
    with pytest.warns(DeprecationWarning, match="block_size"):
        jr.AdjustmentOptions(block_size=256)
