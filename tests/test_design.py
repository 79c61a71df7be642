"""Design studies: predicted precision against the real adjustment and a Monte Carlo, gradients
against finite differences, the layout optimiser on a nearly collinear layout, the CLI.

One scene throughout (the demo pontoon's camera with distortion, a few poses of its expected
motion) so that the compiled functions are shared; the resection runs on one 1024-frame bucket.
"""

import json
import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxresect as jr
from jaxresect import design
from jaxresect.synthetic import default_scene

SIGMA = 0.5
N_MC = 1000
LAYOUT = dict(min_spacing=0.3, edge_margin=0.05, margin_px=20, steps=150, grid=8)
LAYOUT_OPTIONS = design.LayoutOptions(**LAYOUT)


@pytest.fixture(scope="module")
def scene():
    sc = default_scene()
    R0 = jr.rotations.so3_exp(jnp.asarray(sc.rvec))
    t0 = jnp.asarray(sc.tvec)
    offsets = design.motion_poses({"heave": 0.2, "roll": 5.0})
    R, t = design.pose_from_sixdof(offsets, R0, t0)
    return dict(scene=sc, camera=sc.camera, X=np.asarray(sc.targets), R=R, t=t, R0=R0, t0=t0,
                regions=design.regions_from_scene(sc))


@pytest.fixture(scope="module")
def monte(scene):
    sc = scene["scene"]
    return design.monte_carlo(scene["camera"], scene["X"], sc.rvec, sc.tvec, SIGMA, N_MC,
                              seed=3)


def test_prediction_equals_resect_covariance_at_the_truth(scene, monte):
    """On noise-free observations the adjustment's own covariance (with sigma_px) is the
    Fisher inverse: an independent implementation (photogrammetric unknowns, Cayley retraction,
    its own Jacobian) must agree to rounding."""
    sc, cam, X = scene["scene"], scene["camera"], scene["X"]
    uv = np.asarray(cam.project(X, sc.rvec, sc.tvec))
    obs = np.repeat(uv[None], N_MC, 0)           # the Monte Carlo's bucket: no new compile
    res = jr.resect(cam, X, obs, sigma_px=SIGMA)
    assert int(res.status[0]) == 0
    pred = design.predict(cam, X, sc.rvec, sc.tvec, SIGMA)
    for got, want in ((pred.pose_covariance, res.pose_covariance),
                      (pred.covariance, res.covariance)):
        want = np.asarray(want[0])
        np.testing.assert_allclose(np.asarray(got[0]), want, atol=1e-7 * np.abs(want).max())
    mot = res.motion(reference=(sc.rvec, sc.tvec))
    np.testing.assert_allclose(np.asarray(pred.sigmas[0]), np.asarray(mot.sigmas[1]),
                               rtol=1e-6)


def test_prediction_matches_monte_carlo(monte):
    """The spread of 1000 noisy frames through jr.resect matches the bound (standard error of a
    sample sigma 2.2 %; the test allows 10 %, i.e. 4.5 standard errors)."""
    assert monte.n_valid == N_MC
    np.testing.assert_allclose(monte.ratio, 1.0, atol=0.10)
    # the bias is small against the spread, and resect reports the same sigmas
    assert np.all(np.abs(np.asarray(monte.bias)) < 0.15 * np.asarray(monte.predicted))
    np.testing.assert_allclose(np.asarray(monte.reported), np.asarray(monte.predicted),
                               rtol=1e-3)
    # a mis-scaled prediction would fail: twice the noise is twice the sigma
    assert np.all(np.abs(monte.ratio - 2.0) > 0.5)


def test_free_interior_matches_the_adjustment_linearisation(scene):
    """Self-calibrating mode: the 9x9 covariance against resect's own linearisation
    (``_adjustment.linearise`` / ``precision`` / ``parameters_jacobian``) at the truth."""
    from jaxresect.resection import adjustment as adj
    from jaxresect.rotations import FLIP_YZ

    sc, cam, X = scene["scene"], scene["camera"], scene["X"]
    R = np.asarray(scene["R0"])
    t = np.asarray(scene["t0"])
    uv = np.asarray(cam.project(X, sc.rvec, sc.tvec))
    obs = jnp.stack([uv[:, 0] - cam.cx, cam.cy - uv[:, 1]], -1)
    setup = adj.Setup(free=tuple(range(9)), distorted=True)
    k = adj.Constants(f0=cam.fx, aspect=cam.fy / cam.fx, dist=cam.dist)
    frame = adj.Frame(points=jnp.asarray(X), observed=obs, weights=jnp.ones(len(X)),
                      M0=FLIP_YZ @ R, X00=-R.T @ t, depth=jnp.asarray(8.0))

    @jax.jit
    def adjustment_covariance(frame, k):
        y = jnp.zeros(9)
        r, JT = adj.jacobian_t(setup, y, frame, k)
        cov_y, *_ = adj.precision(JT, r, frame.weights, SIGMA)
        _, G = adj.parameters_jacobian(setup, y, frame, k)
        return G @ cov_y @ G.T

    want = np.asarray(adjustment_covariance(frame, k))
    pred = design.predict(cam, X, sc.rvec, sc.tvec, SIGMA,
                          estimation=design.Estimation(interior="free"))
    np.testing.assert_allclose(np.asarray(pred.covariance[0]), want,
                               atol=1e-7 * np.abs(want).max())
    # freeing the interior can only lose precision
    fixed = design.predict(cam, X, sc.rvec, sc.tvec, SIGMA)
    assert np.all(np.asarray(pred.sigmas) >= np.asarray(fixed.sigmas) * (1 - 1e-9))


def _fd(f, x, h):
    x = np.asarray(x, float)
    g = np.zeros_like(x)
    for idx in np.ndindex(x.shape):
        e = np.zeros_like(x)
        e[idx] = h
        g[idx] = (f(x + e) - f(x - e)) / (2 * h)
    return g


def test_gradients_match_finite_differences(scene):
    """d criterion / d (targets, intrinsics, camera position, camera rotation) by autodiff
    through the Fisher information, against central differences of the prediction."""
    criterion = design.Criterion(kind="logdet", dofs=jr.DOF_NAMES)
    cam, X, R, t = scene["camera"], scene["X"], scene["R"], scene["t"]
    sens = design.sensitivity(cam, X, R, t, SIGMA, criterion)

    @jax.jit
    def _value(Xv, intr, Rv, tv, R_ref, t_ref):
        camera = eqx.tree_at(lambda k: (k.fx, k.fy, k.cx, k.cy), cam,
                             (intr[0], intr[1], intr[2], intr[3]))
        return criterion(design.predict(camera, Xv, Rv, tv, SIGMA,
                                        estimation=design.Estimation(reference=(R_ref, t_ref))))

    intr0 = np.array([float(cam.fx), float(cam.fy), float(cam.cx), float(cam.cy)])

    def value(Xv=X, intr=intr0, Rv=R, tv=t, ref=None):
        ref = (R[0], t[0]) if ref is None else ref
        return float(_value(jnp.asarray(Xv), jnp.asarray(intr), Rv, tv, ref[0], ref[1]))

    assert np.isclose(float(sens.value), value(), rtol=1e-12)
    rows = [0, 5, 12]
    g = _fd(lambda v: value(Xv=_replace_rows(X, rows, v)), X[rows], 1e-5)
    np.testing.assert_allclose(np.asarray(sens.points)[rows], g, rtol=2e-5,
                               atol=1e-6 * np.abs(g).max())

    g = _fd(lambda v: value(intr=v), intr0, 1e-3)
    np.testing.assert_allclose(np.asarray(sens.intrinsics), g, rtol=1e-4,
                               atol=1e-6 * np.abs(g).max())

    move = jax.jit(design.move_camera)

    def placed(position=np.zeros(3), rotation=np.zeros(3)):
        Rm, tm = move(R, t, R[0], position, rotation)
        Rr, tr = move(R[:1], t[:1], R[0], position, rotation)
        return value(Rv=Rm, tv=tm, ref=(Rr[0], tr[0]))

    g = _fd(lambda c: placed(position=c), np.zeros(3), 1e-5)
    np.testing.assert_allclose(np.asarray(sens.camera_position), g, rtol=2e-5,
                               atol=1e-6 * np.abs(g).max())
    g = _fd(lambda w: placed(rotation=w), np.zeros(3), 1e-6)
    np.testing.assert_allclose(np.asarray(sens.camera_rotation), g, rtol=2e-4,
                               atol=1e-5 * np.abs(g).max())


@pytest.mark.parametrize("kind", ["max", "rms", "trace", "logdet"])
def test_criterion_gradients(kind):
    """Each criterion's gradient with respect to the covariance it reads (the chain through the
    prediction is checked above)."""
    rng = np.random.default_rng(4)
    A = rng.normal(size=(3, 6, 6)) * 1e-3
    C0 = A @ np.swapaxes(A, 1, 2) + 1e-6 * np.eye(6)
    crit = design.Criterion(kind=kind, dofs=("surge", "heave", "roll"),
                            power=8.0 if kind == "max" else math.inf)

    @jax.jit
    def value(C):
        z = jnp.zeros((3, 9, 9))
        pred = design.Prediction(pose_covariance=C, covariance=z, motion_covariance=C,
                                 information=z, regular=jnp.ones(3, bool), n_visible=jnp.ones(3))
        return crit(pred)

    g = np.asarray(jax.grad(value)(jnp.asarray(C0)))
    fd = _fd(lambda C: float(value(jnp.asarray(C))), C0, 1e-10)
    np.testing.assert_allclose(g, fd, rtol=1e-5, atol=1e-7 * np.abs(fd).max())


def _replace_rows(X, rows, v):
    Y = np.array(X, float)
    Y[rows] = v
    return Y


def test_criteria_and_their_checks(scene):
    cam, X, R, t = scene["camera"], scene["X"], scene["R"], scene["t"]
    pred = design.predict(cam, X, R, t, SIGMA)
    s = np.asarray(pred.sigmas)
    heave_mm, roll_mrad = s[:, 2] * 1e3, np.radians(s[:, 3]) * 1e3
    assert float(design.Criterion()(pred)) == pytest.approx(
        max(heave_mm.max(), roll_mrad.max()), rel=1e-12)
    smooth = design.Criterion().smooth(16.0)
    assert float(smooth(pred)) <= float(design.Criterion()(pred)) * (1 + 1e-12)
    C = np.asarray(design.normalised_covariance(pred, jr.DOF_NAMES))
    assert float(design.Criterion(kind="logdet", dofs=jr.DOF_NAMES)(pred)) == pytest.approx(
        np.mean(np.linalg.slogdet(C)[1]), rel=1e-10)
    assert float(design.Criterion(kind="trace", dofs=("X0", "Y0"))(pred)) == pytest.approx(
        np.mean(np.asarray(pred.covariance)[:, 0, 0] + np.asarray(pred.covariance)[:, 1, 1])
        * 1e6, rel=1e-10)
    # the noise scales every sigma; twice the noise, twice the sigma
    np.testing.assert_allclose(np.asarray(design.predict(cam, X, R, t, 2 * SIGMA).sigmas),
                               2 * s, rtol=1e-10)
    with pytest.raises(ValueError, match="'kind'"):
        design.Criterion(kind="worst")
    with pytest.raises(ValueError, match="'dofs'"):
        design.Criterion(dofs=("heave", "X0"))
    with pytest.raises(ValueError, match="'points'"):
        design.predict(cam, X[:, :2], R, t, SIGMA)
    with pytest.raises(ValueError, match="'sigma_px'"):
        design.predict(cam, X, R, t, -1.0)
    with pytest.raises(ValueError, match="'tvec'"):
        design.predict(cam, X, R, t[:2], SIGMA)


@pytest.mark.slow
def test_optimiser_rescues_a_nearly_collinear_layout(scene):
    """Six targets almost on a line along the hull: roll about that line is nearly unobservable.
    The optimiser (exchange over the faces, then Adam) must make the worst of heave and roll
    sigma at least 20x smaller and meet every constraint."""
    cam, R, t = scene["camera"], scene["R"], scene["t"]
    rng = np.random.default_rng(1)
    x = np.linspace(-2.0, 2.0, 6)
    bad = np.c_[x, np.full(6, 2.0), 0.2 + 0.01 * x + rng.normal(0, 0.003, 6)]
    lay = design.optimise_layout(cam, scene["regions"], R, t, SIGMA,
                                 targets=design.Targets(bad), options=LAYOUT_OPTIONS)
    opts = LAYOUT_OPTIONS
    assert lay.before > 50 * lay.after
    assert lay.improvement > 20
    assert lay.feasible
    assert lay.after <= lay.initial * (1 + 1e-9)       # the descent never returns worse
    P = np.asarray(lay.points)
    d = np.linalg.norm(P[:, None] - P[None], axis=-1) + np.eye(len(P)) * 1e9
    assert d.min() >= 0.3 * (1 - opts.tolerance)
    assert np.all(np.asarray(design.visibility(cam, P, R, t, margin_px=19.0)))
    # every target lies on its region, inside the edge margin
    for p, k in zip(P, np.asarray(lay.region)):
        reg = scene["regions"][k]
        ab = reg.project(p)
        assert np.allclose(np.asarray(reg.point(ab)), p, atol=1e-9)
        lu, lv = reg.size
        assert np.all(ab >= [0.05 / lu - 1e-9, 0.05 / lv - 1e-9])
        assert np.all(ab <= [1 - 0.05 / lu + 1e-9, 1 - 0.05 / lv + 1e-9])
    # the exact criterion of the returned layout is what it reports
    assert design.layout_criterion(cam, P, R, t, SIGMA) == pytest.approx(lay.after, rel=1e-6)


@pytest.mark.slow
def test_design_command(scene, tmp_path, capsys):
    from jaxresect import io
    from jaxresect.cli import main

    sc, cam = scene["scene"], scene["camera"]
    cam.save(tmp_path / "camera.json")
    # six targets and the optimiser test's settings: the compiled functions are shared
    X6 = scene["X"][[0, 2, 4, 5, 8, 12]]
    io.write_targets(tmp_path / "targets.csv", [f"T{i}" for i in range(6)], X6)
    regions = [{"name": r.name, "origin": np.asarray(r.origin).tolist(),
                "u": np.asarray(r.u).tolist(), "v": np.asarray(r.v).tolist(),
                "normal": np.asarray(r.normal).tolist()} for r in scene["regions"]]
    (tmp_path / "regions.json").write_text(json.dumps(
        {"regions": regions, "move": "all", **LAYOUT}))
    pose = ",".join(f"{v:.9f}" for v in np.r_[sc.rvec, sc.tvec])
    args = ["design", "--camera", str(tmp_path / "camera.json"), "--targets",
            str(tmp_path / "targets.csv"), "--pose", pose, "--motion", "heave=0.2,roll=5",
            "--sigma-px", str(SIGMA), "--optimise", str(tmp_path / "regions.json"),
            "--out", str(tmp_path / "out")]
    assert main(args) == 0
    out = tmp_path / "out"
    for name in ("sigmas.csv", "design.json", "map.png", "layout.png", "targets_optimised.csv"):
        assert (out / name).stat().st_size > 0
    ids, P = io.read_targets(out / "targets_optimised.csv")
    assert ids == [f"T{i}" for i in range(6)]
    summary = json.loads((out / "design.json").read_text())
    assert summary["optimised"]["after"] < summary["optimised"]["before"]
    assert summary["optimised"]["feasible"]
    rows = [line.split(",") for line in (out / "sigmas.csv").read_text().splitlines()]
    col = rows[0].index("sigma_heave")
    given = np.array([float(r[col]) for r in rows[1:] if r[0] == "given"])
    want = np.asarray(design.predict(cam, X6, scene["R"], scene["t"], SIGMA).sigmas)[:, 2]
    np.testing.assert_allclose(given, want, rtol=1e-5)
    # one-line errors naming the argument or the file
    capsys.readouterr()
    for bad, pattern in (
            (["--pose", "1,2,3"], "'--pose'"),
            (["--motion", "bob=1"], "'--motion'"),
            (["--sigma-px", "0"], "'--sigma-px'"),
            (["--optimise", str(tmp_path / "nope.json")], "nope.json"),
    ):
        a = list(args)
        a[a.index(bad[0]) + 1] = bad[1]
        a[a.index("--out") + 1] = str(tmp_path / "out2")
        assert main(a) == 2
        err = capsys.readouterr().err.strip()
        assert err.count("\n") == 0 and pattern in err, err
    for doc, pattern in (({"regions": regions, "min_spacnig": 1}, "min_spacnig"),
                         ({"regions": regions, "move": ["T9"]}, "'T9'"),
                         ({"regions": [{"origin": [0, 0, 0], "u": [1, 0, 0]}]}, "'v'")):
        (tmp_path / "bad.json").write_text(json.dumps(doc))
        a = list(args)
        a[a.index("--optimise") + 1] = str(tmp_path / "bad.json")
        a[a.index("--out") + 1] = str(tmp_path / "out3")
        assert main(a) == 2
        err = capsys.readouterr().err.strip()
        assert err.count("\n") == 0 and pattern in err, err
    assert math.isfinite(summary["given"]["worst_sigmas"]["heave"])
