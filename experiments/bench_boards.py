"""Chessboards on real photographs and rendered boards (issue 15): numbering, corner accuracy,
blunders, poses and speed; ArUco markers and ChArUco boards on real photographs.

Real photographs: OpenCV's 26 calibration samples of a 9x6 board (tests/data/chessboard; two
cameras, 13 photos each; OpenCV's published calibration of the left camera).  Against:

* OpenCV's classic ``findChessboardCorners`` (its numbering is the physical one the published
  extrinsics use) refined by ``cornerSubPix`` with a 5 x 5 half window ("classic + c5"), and
  with OpenCV's sample's 11 x 11 ("classic + c11", what the published calibration used);
* the peer the tracker used before: raw ``findChessboardCornersSB`` with
  ``CALIB_CB_EXHAUSTIVE | CALIB_CB_ACCURACY``;
* the published extrinsics, and a calibration recomputed from the classic + c5 corners;
* self-consistency: ``cv2.calibrateCamera`` on each camera's 13 photos with each corner set
  (a lower RMS means corners that agree better with one camera model).

Rendered boards: the simulator's truth, 9x6 and 6x5 boards at five roll angles.

Usage::

    python experiments/bench_boards.py [--run] [--write experiments/results/tracking.md]

``--write`` puts the section "Boards on real photographs" into the results file (replacing the
one there).
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import sys
import time
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "experiments"))

from _machine import commit as _commit  # noqa: E402
from _machine import machine  # noqa: E402
from jaxresect.camera import Camera  # noqa: E402
from jaxresect.synthetic import (  # noqa: E402
    RegularWaves,
    RenderOptions,
    plane_scene,
    simulate,
    textures,
)
from jaxresect.tracking import board_targets, track  # noqa: E402
from jaxresect.tracking.chessboard import physical_order  # noqa: E402

DATA = ROOT / "tests" / "data" / "chessboard"
CAL = DATA / "left_intrinsics.yml"
CRIT = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 40, 1e-3)
HEADER = "## Boards on real photographs (issue 15)"
END = "<!-- end of bench_boards.py section -->"


def classic(gray, window):
    ok, c = cv2.findChessboardCorners(
        gray, (9, 6), flags=cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE)
    return cv2.cornerSubPix(gray, c, (window, window), (-1, -1), CRIT).reshape(-1, 2)


def angle(r1, r2):
    R = cv2.Rodrigues(np.asarray(r1, float))[0].T @ cv2.Rodrigues(np.asarray(r2, float))[0]
    return float(np.degrees(np.arccos(np.clip((np.trace(R) - 1) / 2, -1, 1))))


def calib_rms(sets, obj):
    rms, K, d, rv, tv = cv2.calibrateCamera(
        [obj] * len(sets), [s.reshape(-1, 1, 2).astype(np.float32) for s in sets], (640, 480),
        None, None, flags=cv2.CALIB_FIX_ASPECT_RATIO)
    return rms, K, d, rv


def photos(lines):
    ids = [f"c{k}" for k in range(54)]
    _, X = board_targets("chessboard:9x6", 0.025)
    obj = X.astype(np.float32)
    lines += ["| camera | photos | numbered like classic | corners missing | median distance to "
              "classic + c5, per photo | max | kept > 0.3 px from the detector's | dropped | "
              "peer (raw SB): found, from the wrong end, corners > 1 px / max |",
              "|---|---|---|---|---|---|---|---|---|"]
    calib = []
    timing = []
    for cam in ("left", "right"):
        files = sorted(DATA.glob(f"{cam}*.jpg"))
        grays = [cv2.imread(str(f), cv2.IMREAD_GRAYSCALE) for f in files]
        c5 = [classic(g, 5) for g in grays]
        c11 = [classic(g, 11) for g in grays]
        t0 = time.perf_counter()
        res = track(str(DATA / f"{cam}*.jpg"), pattern="chessboard:9x6")
        t_track = time.perf_counter() - t0
        t0 = time.perf_counter()
        for g in grays:
            cv2.findChessboardCorners(g, (9, 6), flags=cv2.CALIB_CB_ADAPTIVE_THRESH
                                      | cv2.CALIB_CB_NORMALIZE_IMAGE)
        t_classic = time.perf_counter() - t0
        t0 = time.perf_counter()
        sb_raw = [cv2.findChessboardCornersSB(
            g, (9, 6), flags=cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_ACCURACY) for g in grays]
        t_sb = time.perf_counter() - t0
        timing.append((cam, len(files), t_track, t_classic, t_sb))
        ours = [res.xy[i, [res.ids.index(t) for t in ids]] for i in range(len(files))]
        meds, maxs, like, missing = [], [], 0, 0
        for xy, ref in zip(ours, c5):
            d = np.linalg.norm(xy - ref, axis=1)
            missing += int(np.isnan(d).sum())
            like += int(np.nanmedian(d) < 1.0)
            meds.append(np.nanmedian(d))
            maxs.append(np.nanmax(d))
        found = [i for i, (ok, _) in enumerate(sb_raw) if ok]
        wrong, big, worst, sb_phys = 0, 0, 0.0, []
        for i in found:
            sb = sb_raw[i][1].reshape(-1, 2)
            d = np.linalg.norm(sb - c5[i], axis=1)
            if np.median(d) > 1.0:
                wrong += 1
            phys, _ = physical_order(grays[i], sb, 9, 6)
            e = np.linalg.norm(phys - c5[i], axis=1)
            big += int((e > 1.0).sum())
            worst = max(worst, float(e.max()))
            sb_phys.append(phys)
        lines.append(
            f"| {cam} | {len(files)} | {like} of {len(files)} | {missing} | "
            f"{min(meds):.3f}-{max(meds):.3f} px | {max(maxs):.2f} px | "
            f"{res.stats.get('repaired', 0)} | {res.stats['drops'] or 0} | "
            f"{len(found)} of {len(files)}, {wrong} of {len(found)}, {big} / {worst:.2f} px |")
        rms = {name: calib_rms(s, obj)[0] for name, s in
               (("tracker", ours), ("classic + c5", c5), ("classic + c11", c11))}
        rms["raw SB, physically renumbered"] = (calib_rms(sb_phys, obj)[0]
                                                if len(found) == len(files) else None)
        calib.append((cam, rms, ours, c5, c11))
    lines += ["", "Self-consistency: `cv2.calibrateCamera` (fixed aspect ratio) on each camera's "
              "13 photos, RMS reprojection error with each corner set:", "",
              "| camera | " + " | ".join(calib[0][1]) + " |",
              "|---|" + "---|" * len(calib[0][1])]
    for cam, rms, *_ in calib:
        lines.append(f"| {cam} | " + " | ".join("(not found in every photo)" if v is None
                                                 else f"{v:.3f} px" for v in rms.values()) + " |")

    # poses against the published calibration and a recomputed one
    _, ours, c5, c11 = calib[0][1:]
    fs = cv2.FileStorage(str(CAL), cv2.FILE_STORAGE_READ)
    E = fs.getNode("extrinsic_parameters").mat()
    per_view = fs.getNode("per_view_reprojection_errors").mat().ravel()
    fs.release()
    t_ids, X = board_targets("chessboard:9x6", 0.025)
    res = track(str(DATA / "left*.jpg"), pattern="chessboard:9x6", camera=str(CAL),
                targets=(t_ids, X))
    pub = [angle(res.rvec[i], E[i, :3]) for i in range(13)]
    _, K, d, rv = calib_rms(c5, obj)
    rec = []
    for i in range(13):
        _, r, _ = cv2.solvePnP(X, ours[i], K, d)
        rec.append(angle(r.ravel(), rv[i].ravel()))
    # the solver on the corners the published calibration was made from (classic + c11)
    import jaxresect as jr

    jr.configure()
    on_c11 = np.asarray(jr.resect(jr.Camera.load(str(CAL)), X, np.array(c11)).to_opencv()[0])
    same = [angle(on_c11[i], E[i, :3]) for i in range(13)]
    names = [f.name for f in sorted(DATA.glob("left*.jpg"))]
    lines += ["", "Poses of the left camera's 13 photos (`track --camera left_intrinsics.yml "
              "--targets` from `board_targets('chessboard:9x6', 0.025)`), rotation differences; "
              "last column: `jr.resect` with the published intrinsics on the corners the "
              "published calibration was made from (classic + c11), against its extrinsics:",
              "", "| photo | published per-view residual | classic + c11 vs classic + c5, max "
              "| vs published extrinsics | vs calibration from classic + c5 | `jr.resect` on "
              "classic + c11 vs published |", "|---|---|---|---|---|---|"]
    for i in range(13):
        gap = np.linalg.norm(c11[i] - c5[i], axis=1).max()
        lines.append(f"| {names[i]} | {per_view[i]:.2f} px | {gap:.2f} px | {pub[i]:.3f} deg | "
                     f"{rec[i]:.3f} deg | {same[i]:.4f} deg |")
    good = per_view <= 0.25
    lines += ["", f"Max vs published: {max(np.array(pub)[good]):.3f} deg on the {good.sum()} views "
              f"the published calibration fits to <= 0.25 px, {max(pub):.3f} deg on all; vs the "
              f"recomputed calibration: {max(rec):.3f} deg on all 13 (none turned: before, "
              "the issue found 7 of 13 at 179.9 deg). On the published calibration's own "
              f"corners the solver gives its extrinsics to {max(same):.3f} deg on all 13: "
              "the larger differences of the tracked corners on left02, left09 and left13 "
              "are those views' classic + c11 corners (up to "
              f"{max(np.linalg.norm(c11[i] - c5[i], axis=1).max() for i in range(13)):.2f} px "
              "from classic + c5, where the 11 x 11 window reaches other squares' edges)."]
    lines += ["", "Speed, same process (ms per photo, 640x480): "
              + "; ".join(f"{cam}: `track` {1e3 * tt / n:.0f} ms, classic detector alone "
                          f"{1e3 * tc / n:.0f} ms (ratio {tt / tc:.1f}), the peer's raw SB "
                          f"(EXHAUSTIVE, ACCURACY) {1e3 * ts / n:.0f} ms"
                          for cam, n, tt, tc, ts in timing) + "."]


def pipeline(lines):
    """``jaxresect run --smooth none`` on the left photos with the published calibration."""
    import csv
    import tempfile

    from jaxresect.cli import main as cli
    from jaxresect.io import write_targets

    fs = cv2.FileStorage(str(CAL), cv2.FILE_STORAGE_READ)
    E = fs.getNode("extrinsic_parameters").mat()
    per_view = fs.getNode("per_view_reprojection_errors").mat().ravel()
    fs.release()
    with tempfile.TemporaryDirectory() as tmp:
        ids, X = board_targets("chessboard:9x6", 0.025)
        write_targets(Path(tmp) / "targets.csv", ids, X)
        t0 = time.perf_counter()
        rc = cli(["run", str(DATA / "left*.jpg"), "--camera", str(CAL), "--targets",
                  str(Path(tmp) / "targets.csv"), "--pattern", "chessboard:9x6", "--out",
                  str(Path(tmp) / "run"), "--smooth", "none", "--fps", "1", "--no-report",
                  "--no-progress"])
        dt = time.perf_counter() - t0
        rows = list(csv.DictReader(open(Path(tmp) / "run" / "motion.csv")))
    assert rc == 0
    ang = np.array([angle([float(r[f"rvec_{a}"]) for a in "xyz"], E[i, :3])
                    for i, r in enumerate(rows)])
    good = per_view <= 0.25
    solved = sum(int(r["status"]) == 0 for r in rows)
    lines += ["", f"`jaxresect run --smooth none` on the 13 left photos with the published "
              f"calibration ({dt:.0f} s in this process, the solver already compiled above): "
              f"{solved} of {len(rows)} "
              f"frames solved, poses "
              f"within {ang[good].max():.3f} deg of the published extrinsics on the "
              f"{good.sum()} views it fits to <= 0.25 px, {ang.max():.3f} deg at worst "
              f"(per view: {', '.join(f'{a:.3f}' for a in ang)} deg)."]


def charuco(lines):
    """OpenCV's ChArUco tutorial photos: corners kept, and how well they fit one pose with the
    tutorial camera's calibration (the tracker's against OpenCV's ``CharucoDetector``)."""
    folder = ROOT / "tests" / "data" / "charuco"
    spec = "charuco:DICT_6X6_250:5x7:0.5"
    fs = cv2.FileStorage(str(folder / "tutorial_camera_charuco.yml"), cv2.FILE_STORAGE_READ)
    K, dist = fs.getNode("camera_matrix").mat(), fs.getNode("distortion_coefficients").mat()
    fs.release()
    board = cv2.aruco.CharucoBoard((5, 7), 0.04, 0.02,
                                   cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_6X6_250))
    t_ids, X = board_targets(spec, 0.04)
    lines += ["", "ChArUco (OpenCV's tutorial photos, tests/data/charuco, `" + spec + "`): "
              "residuals of one `solvePnP` pose with the tutorial camera's calibration:", "",
              "| photo | corners (OpenCV / kept) | tracker RMS / max | OpenCV's CharucoDetector "
              "RMS / max | largest move |", "|---|---|---|---|---|"]
    for name in ("choriginal.jpg", "chocclusion_original.jpg"):
        img = cv2.imread(str(folder / name))
        cc, cid, _, _ = cv2.aruco.CharucoDetector(board).detectBoard(img)
        raw = {f"c{int(i)}": p for i, p in zip(cid.ravel(), cc.reshape(-1, 2))}
        res = track([img], pattern=spec)
        seen = [t for j, t in enumerate(res.ids) if res.observed[0, j]]
        P = np.array([X[t_ids.index(t)] for t in seen])
        ours = np.array([res.xy[0, res.ids.index(t)] for t in seen])
        theirs = np.array([raw[t] for t in seen])
        cells = []
        for x in (ours, theirs):
            _, rv, tv = cv2.solvePnP(P, x, K, dist)
            r = np.linalg.norm(cv2.projectPoints(P, rv, tv, K, dist)[0].reshape(-1, 2) - x,
                               axis=1)
            cells.append(f"{np.sqrt(np.mean(r ** 2)):.3f} / {r.max():.3f} px")
        move = np.linalg.norm(ours - theirs, axis=1).max()
        lines.append(f"| {name} | {len(raw)} / {len(seen)} | {cells[0]} | {cells[1]} | "
                     f"{move:.2f} px |")


def aruco(lines):
    """ArUco markers on real photos: OpenCV's single-marker tutorial photo (how well each
    marker's corners fit a square's pose) and the markers of the ChArUco photos, placed by the
    board's pose from its chessboard corners (the tracker's against OpenCV's refinements)."""
    dic = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_6X6_250)
    square = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], float)

    def cam(path):
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
        out = fs.getNode("camera_matrix").mat(), fs.getNode("distortion_coefficients").mat()
        fs.release()
        return out

    def sets(img):
        res = track([img], pattern="aruco:DICT_6X6_250")
        ours = {}
        for j, t in enumerate(res.ids):
            if res.observed[0, j]:
                m, k = t.split(":")
                ours.setdefault(int(m), np.zeros((4, 2)))[int(k)] = res.xy[0, j]
        out = {"tracker": ours}
        gray = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
        for name in ("SUBPIX", "CONTOUR"):
            params = cv2.aruco.DetectorParameters()
            params.cornerRefinementMethod = getattr(cv2.aruco, f"CORNER_REFINE_{name}")
            c, i, _ = cv2.aruco.ArucoDetector(dic, params).detectMarkers(gray)
            out[f"OpenCV {name}"] = {int(a): np.asarray(b, float).reshape(4, 2)
                                     for a, b in zip(i.ravel(), c)}
        return out

    K, dist = cam(ROOT / "tests" / "data" / "aruco" / "tutorial_camera_params.yml")
    found = sets(cv2.imread(str(ROOT / "tests" / "data" / "aruco" / "singlemarkersoriginal.jpg")))
    lines += ["", "ArUco markers (`aruco:DICT_6X6_250`). OpenCV's single-marker tutorial photo "
              "(tests/data/aruco, its camera's calibration): each marker's corners fitted by "
              "the pose of a square (IPPE + LM; 8 coordinates, 6 unknowns), residual RMS / "
              "max. A square fit does not see a marker shrunk by blur; the known board below "
              "does.", "", "| corners | markers | RMS / max |", "|---|---|---|"]
    for name, markers in found.items():
        r = []
        for x in markers.values():
            _, rv, tv = cv2.solvePnP(square, x, K, dist, flags=cv2.SOLVEPNP_IPPE)
            rv, tv = cv2.solvePnPRefineLM(square, x, K, dist, rv, tv)
            r.append(np.linalg.norm(cv2.projectPoints(square, rv, tv, K, dist)[0].reshape(4, 2)
                                    - x, axis=1))
        r = np.concatenate(r)
        lines.append(f"| {name} | {len(markers)} | {np.sqrt(np.mean(r ** 2)):.3f} / "
                     f"{r.max():.3f} px |")

    folder = ROOT / "tests" / "data" / "charuco"
    spec = "charuco:DICT_6X6_250:5x7:0.5"
    K, dist = cam(folder / "tutorial_camera_charuco.yml")
    board = cv2.aruco.CharucoBoard((5, 7), 0.04, 0.02, dic)
    places = {int(i): np.asarray(p, float).reshape(4, 3)
              for i, p in zip(board.getIds().ravel(), board.getObjPoints())}
    t_ids, X = board_targets(spec, 0.04)
    lines += ["", "The ChArUco photos' 20 mm markers as plain ArUco markers: the board's pose "
              "from the tracker's chessboard corners places every marker corner; the "
              "corners' distance to those places (the print's own placement error included), "
              "RMS / max, and the marker sides measured on the board plane:", "",
              "| photo | corners | markers | RMS / max | mean side (20 mm printed) |",
              "|---|---|---|---|---|"]
    for photo in ("choriginal.jpg", "chocclusion_original.jpg"):
        img = cv2.imread(str(folder / photo))
        res = track([img], pattern=spec)
        seen = [j for j in range(len(res.ids)) if res.observed[0, j]]
        P = np.array([X[t_ids.index(res.ids[j])] for j in seen])
        _, rv, tv = cv2.solvePnP(P, res.xy[0, seen], K, dist, flags=cv2.SOLVEPNP_IPPE)
        rv, tv = cv2.solvePnPRefineLM(P, res.xy[0, seen], K, dist, rv, tv)
        R = cv2.Rodrigues(rv)[0]
        for name, markers in sets(img).items():
            r, side = [], []
            for m, x in markers.items():
                r.append(np.linalg.norm(
                    cv2.projectPoints(places[m], rv, tv, K, dist)[0].reshape(4, 2) - x, axis=1))
                rays = np.c_[cv2.undistortPoints(x.reshape(-1, 1, 2), K, dist).reshape(-1, 2),
                             np.ones(4)]
                Y = (rays * ((R[:, 2] @ tv.ravel()) / (rays @ R[:, 2]))[:, None]
                     - tv.ravel()) @ R
                side.append(np.linalg.norm(np.roll(Y, -1, 0) - Y, axis=1).mean())
            r = np.concatenate(r)
            lines.append(f"| {photo} | {name} | {len(markers)} | "
                         f"{np.sqrt(np.mean(r ** 2)):.3f} / {r.max():.3f} px | "
                         f"{1000 * np.mean(side):.2f} mm |")


def rendered(lines):
    lines += ["", "Rendered boards (480x360, f = 520 px, noise 1.5 DN, defocus 0.5, JPEG q95, "
              "2 frames each; the camera rolled about its axis), corner error against the "
              "simulator's truth, RMS / max (px):", "",
              "| board | " + " | ".join(f"roll {r} deg" for r in (0, 60, 135, 180, 250)) + " |",
              "|---|---|---|---|---|---|"]
    for cols, rows in ((9, 6), (6, 5)):
        cells = []
        for roll in (0, 60, 135, 180, 250):
            tex, corners = textures.chessboard_texture(cols, rows, 24)
            ids = [f"c{k}" for k in range(cols * rows)]
            cam = Camera(520.0, 520.0, 236.8, 182.1, [-0.12, 0.03, 0, 0, 0], 480, 360)
            sc = plane_scene(tex, (0.5, 0.5 * tex.shape[0] / tex.shape[1]), cam, distance=1.3,
                             tilt_deg=(15.0, -12.0), point_ids=ids, points_texel=corners)
            th = np.deg2rad(roll)
            Rz = np.array([[np.cos(th), -np.sin(th), 0], [np.sin(th), np.cos(th), 0],
                           [0, 0, 1.0]])
            sc = dataclasses.replace(
                sc, rvec=cv2.Rodrigues(Rz @ cv2.Rodrigues(sc.rvec)[0])[0].ravel(),
                tvec=Rz @ sc.tvec)
            sim = simulate(sc, RegularWaves(amplitude=(0.03, 0.02, 0.03, 3.0, 3.0, 4.0)),
                           seconds=2 / 30, fps=30,
                           options=RenderOptions(noise=1.5, defocus=0.5, jpeg_quality=95,
                                                 occlusion_rate=0, lighting=0.05))
            res = track([sim.render(k) for k in range(sim.n_frames)],
                        pattern=f"chessboard:{cols}x{rows}")
            xy = res.xy[:, [res.ids.index(t) for t in ids]]
            e = np.linalg.norm(xy - sim.xy[:, :len(ids)], axis=-1)
            turned = np.nanmedian(e) > 1.0
            cells.append(("TURNED " if turned else "")
                         + f"{np.sqrt(np.nanmean(e ** 2)):.3f} / {np.nanmax(e):.3f}")
        lines.append(f"| {cols}x{rows} | " + " | ".join(cells) + " |")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--write", type=Path, default=None)
    ap.add_argument("--run", action="store_true",
                    help="also run `jaxresect run --smooth none` on the photos (minutes)")
    args = ap.parse_args()
    commit = _commit()
    lines = [HEADER, "",
             f"Generated by `python experiments/bench_boards.py {' '.join(sys.argv[1:])}` on "
             f"{datetime.date.today()} at commit {commit}.",
             f"Machine: {machine()}.", "",
             "OpenCV's 26 calibration photographs of a 9x6 board (tests/data/chessboard). "
             "'classic + c5': `findChessboardCorners` + `cornerSubPix` with a 5 x 5 half "
             "window, the reference; 'raw SB': `findChessboardCornersSB` with "
             "`EXHAUSTIVE | ACCURACY` and no check, as the tracker used before.", ""]
    photos(lines)
    if args.run:
        pipeline(lines)
    charuco(lines)
    aruco(lines)
    rendered(lines)
    lines += ["", END]
    text = "\n".join(lines) + "\n"
    print(text)
    if args.write:
        old = args.write.read_text() if args.write.exists() else ""
        if HEADER in old:
            head, _, rest = old.partition(HEADER)
            _, _, tail = rest.partition(END)
            new = head + text.rstrip("\n") + tail
        else:
            new = old.rstrip("\n") + "\n\n" + text
        args.write.write_text(new)


if __name__ == "__main__":
    main()
