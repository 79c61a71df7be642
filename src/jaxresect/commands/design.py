"""``jaxresect design``: predicted precision of a target layout, and a better layout.

``--pose`` (the structure's pose at rest as the camera sees it; the 6DOF reference) is one of

* ``RX,RY,RZ,TX,TY,TZ`` — the OpenCV object -> camera pose: Rodrigues vector (rad) and
  translation (m), as ``cv2.solvePnP`` returns it;
* ``eye=EX,EY,EZ,at=AX,AY,AZ`` — a camera at ``eye`` looking at ``at`` (structure axes, m),
  image up along +Z;
* a CSV file with columns ``rvec_x,rvec_y,rvec_z,tvec_x,tvec_y,tvec_z`` (e.g. the poses table of
  ``jaxresect resect`` or ``truth.csv`` of ``jaxresect simulate``): every row (with
  ``status`` 0, when there is a status column) is an expected pose; the first is the reference.

``--motion heave=0.2,roll=5,...`` adds the rest pose moved by ``+-`` each amplitude (m, deg),
one degree of freedom at a time, to the expected poses.  See :mod:`jaxresect.design.regions` for
REGIONS.json.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np


def register(sub):
    p = sub.add_parser(
        "design",
        help="predicted 6DOF precision of a target layout; optimise the layout",
        description="Predict the standard deviations of the 6DOF and of the exterior "
                    "orientation (the Cramér-Rao bound of the collinearity model) for a camera, "
                    "a target layout, the expected poses and a pixel noise; with --optimise, "
                    "place and move targets on the allowed regions to minimise the worst "
                    "predicted sigma.  Writes sigmas.csv, design.json, figures and (with "
                    "--optimise) targets_optimised.csv into DIR.")
    p.add_argument("--camera", metavar="CAM", help="camera file (.json/.yml/.xml)")
    p.add_argument("--rig", metavar="RIG.yml",
                   help="instead of --camera: a rig (jaxresect calibrate --rig); the joint "
                        "solve's predicted precision beside each camera's alone, --pose as camera "
                        "0 sees the structure (docs/rig.md)")
    p.add_argument("--place-camera", type=int, default=None, metavar="I",
                   help="with --rig: where camera I measures --dofs best, moved on the "
                        "horizontal circle about --centre (writes rig_placed.yml)")
    p.add_argument("--centre", default=None, metavar="X,Y,Z",
                   help="with --place-camera: the point the camera turns about and looks at "
                        "(structure axes, m; default the targets' centroid)")
    p.add_argument("--dofs", default="heave,roll", metavar="DOF,...",
                   help="with --place-camera: the DOF to measure best (default heave,roll)")
    p.add_argument("--targets", required=True, metavar="TARGETS.csv", help="targets id,X,Y,Z")
    p.add_argument("--pose", required=True, metavar="POSE",
                   help="the rest pose: RX,RY,RZ,TX,TY,TZ (OpenCV rvec rad, tvec m), or "
                        "eye=EX,EY,EZ,at=AX,AY,AZ (camera position and aim point, structure "
                        "axes, m), or a poses CSV with rvec_x..tvec_z columns")
    p.add_argument("--motion", metavar="DOF=A,...", default=None,
                   help="expected motion amplitudes about the rest pose, e.g. "
                        "heave=0.2,roll=5,pitch=3 (m, deg)")
    p.add_argument("--sigma-px", required=True, type=float, metavar="S",
                   help="pixel noise per image coordinate (px)")
    p.add_argument("--origin", metavar="X,Y,Z", default=None,
                   help="reference point of the 6DOF (structure axes, m; default the origin)")
    p.add_argument("--interior", choices=("fixed", "free"), default="fixed",
                   help="interior orientation known (default) or estimated per frame (f, x0, y0)")
    p.add_argument("--optimise", metavar="REGIONS.json", default=None,
                   help="optimise the layout on these regions (schema: docs/design.md)")
    p.add_argument("--monte-carlo", type=int, default=0, metavar="N",
                   help="check the prediction with N noisy frames through jaxresect.resect "
                        "(rest pose; given and optimised layouts)")
    p.add_argument("--out", required=True, metavar="DIR",
                   help="output folder (must be empty or new unless --force)")
    p.add_argument("--force", action="store_true", help="write into a non-empty DIR")
    p.set_defaults(func=run)


# ------------------------------------------------------------------ parsing
def _numbers(text: str, n: int, what: str) -> np.ndarray:
    try:
        v = np.array([float(x) for x in text.split(",")])
    except ValueError:
        v = np.zeros(0)
    if v.shape != (n,) or not np.all(np.isfinite(v)):
        raise ValueError(f"argument '{what}': expected {n} comma-separated numbers, got {text!r}")
    return v


def parse_pose(text: str):
    """``(R (P, 3, 3), t (P, 3))`` from a ``--pose`` value (see the module docstring)."""
    import jax.numpy as jnp

    from ..design import look_at
    from ..rotations import so3_exp

    text = text.strip()
    if text.startswith("eye="):
        body = text[4:]
        if ",at=" not in body:
            raise ValueError(f"argument '--pose': expected eye=EX,EY,EZ,at=AX,AY,AZ, got {text!r}")
        eye_s, at_s = body.split(",at=", 1)
        eye = _numbers(eye_s, 3, "--pose eye")
        at = _numbers(at_s, 3, "--pose at")
        if np.linalg.norm(at - eye) == 0:
            raise ValueError("argument '--pose': eye and at are the same point")
        if np.linalg.norm(np.cross(at - eye, [0, 0, 1])) < 1e-9 * np.linalg.norm(at - eye):
            raise ValueError("argument '--pose': the camera looks straight up or down (along "
                             "Z); give the pose as RX,RY,RZ,TX,TY,TZ instead")
        R, t = look_at(eye, at)
        return np.asarray(R)[None], np.asarray(t)[None]
    path = Path(text)
    if path.suffix.lower() == ".csv" or path.exists():
        from ..io import read_table

        if not path.exists():
            raise ValueError(f"{path}: poses file not found")
        cols = read_table(path)
        need = [f"{a}_{c}" for a in ("rvec", "tvec") for c in "xyz"]
        missing = [c for c in need if c not in cols]
        if missing:
            raise ValueError(f"{path}: missing column(s) {', '.join(missing)}")
        rv = np.stack([cols[f"rvec_{c}"] for c in "xyz"], -1).astype(float)
        tv = np.stack([cols[f"tvec_{c}"] for c in "xyz"], -1).astype(float)
        ok = np.all(np.isfinite(rv), 1) & np.all(np.isfinite(tv), 1)
        if "status" in cols:
            ok &= np.asarray(cols["status"], float) == 0
        if not ok.any():
            raise ValueError(f"{path}: no row with a valid pose")
        return np.asarray(so3_exp(jnp.asarray(rv[ok]))), tv[ok]
    v = _numbers(text, 6, "--pose")
    return np.asarray(so3_exp(jnp.asarray(v[:3])))[None], v[3:][None]


def parse_motion(text: str | None) -> dict[str, float]:
    from ..motion import DOF_NAMES

    if not text:
        return {}
    out = {}
    for item in text.split(","):
        name, _, val = item.partition("=")
        name = name.strip()
        if name not in DOF_NAMES:
            raise ValueError(f"argument '--motion': unknown degree of freedom {name!r} "
                             f"(expected {', '.join(DOF_NAMES)})")
        try:
            a = float(val)
        except ValueError:
            a = math.nan
        if not math.isfinite(a):
            raise ValueError(f"argument '--motion': expected {name}=NUMBER, got {item!r}")
        limit = 90.0 if name in ("roll", "pitch", "yaw") else 1000.0
        if abs(a) > limit:
            unit = "deg" if limit == 90.0 else "m"
            raise ValueError(f"argument '--motion': {name} amplitude {a:g} {unit} is beyond "
                             f"{limit:g} {unit}")
        out[name] = a
    return out


# ------------------------------------------------------------------ the command
MAX_MONTE_CARLO = 100_000
"""The most noisy frames ``--monte-carlo`` simulates (memory grows with the number)."""


def check_rest_pose(camera, X, R, t) -> None:
    """The rest pose must see the targets: in front of the camera (positive depth) and, with
    an image size, at least 4 of them inside the image."""
    import jax.numpy as jnp

    from ..design import visibility

    if not (np.all(np.isfinite(R)) and np.all(np.isfinite(t))):
        raise ValueError("argument '--pose': the rest pose is not finite (a rotation vector "
                         "of absurd size?)")
    depth = (np.asarray(X) @ np.asarray(R).T + np.asarray(t))[:, 2]
    if not np.any(depth > 0):
        raise ValueError(f"argument '--pose': every target is behind the camera at the rest "
                         f"pose (depths {depth.min():.3g} to {depth.max():.3g} m); the "
                         f"translation is object -> camera (OpenCV: tvec_z > 0 in front)")
    vis = np.asarray(visibility(camera, X, jnp.asarray(R)[None], jnp.asarray(t)[None]))[0]
    if vis.sum() < 4:
        raise ValueError(f"argument '--pose': only {int(vis.sum())} of {len(X)} targets are in "
                         f"front of the camera and inside the image at the rest pose (at "
                         f"least 4 needed)")


def _sigma_rows(layout_name, pred, offsets, n_visible, interior):
    from ..collinearity import PARAMETER_NAMES
    from ..motion import DOF_NAMES

    s6 = np.asarray(pred.sigmas)
    s9 = np.asarray(pred.parameter_sigmas)
    rows = []
    names = PARAMETER_NAMES if interior == "free" else PARAMETER_NAMES[:6]
    for k in range(s6.shape[0]):
        r = {"layout": layout_name, "pose": k}
        r.update({d: offsets[k, i] for i, d in enumerate(DOF_NAMES)})
        r["n_visible"] = int(n_visible[k])
        r.update({f"sigma_{d}": s6[k, i] for i, d in enumerate(DOF_NAMES)})
        for i, p in enumerate(names):
            r[f"sigma_{p}"] = math.degrees(s9[k, i]) if p in ("omega", "phi", "kappa") \
                else s9[k, i]
        rows.append(r)
    return rows


def run(args) -> int:
    import jax.numpy as jnp

    from .. import design
    from .._runtime.validate import check_camera, check_targets, positive
    from ..camera import Camera
    from ..design.figures import plot_layouts, plot_placement_map
    from ..io import read_targets, write_design_summary, write_sigmas, write_targets
    from ..io.fs import names, staged_dir
    from ..motion import DOF_NAMES
    from ..plots import save_png
    from ..rotations import so3_log

    sigma = positive("--sigma-px", args.sigma_px)
    if args.monte_carlo < 0 or args.monte_carlo == 1 or args.monte_carlo > MAX_MONTE_CARLO:
        raise ValueError(f"argument '--monte-carlo': expected 0 or 2 to {MAX_MONTE_CARLO} "
                         f"frames, got {args.monte_carlo}")
    if (args.camera is None) == (args.rig is None):
        raise ValueError("argument --camera: give --camera (one camera) or --rig (several)")
    if args.rig is not None:
        return _run_rig(args, sigma)
    for flag, value in (("--place-camera", args.place_camera), ("--centre", args.centre)):
        if value is not None:
            raise ValueError(f"argument {flag}: only with --rig")
    camera = Camera.load(args.camera)
    check_camera(camera, args.camera)
    ids, X = read_targets(args.targets)
    check_targets(X, args.targets, args.interior)
    R_rest, t_rest = parse_pose(args.pose)
    amplitudes = parse_motion(args.motion)
    origin = None if args.origin is None else _numbers(args.origin, 3, "--origin")
    regions, settings = (None, None)
    if args.optimise:
        regions, settings = design.read_regions(args.optimise)
        _movable(settings["move"], ids, args.optimise)      # unknown ids: fail before any work
    check_rest_pose(camera, X, R_rest[0], t_rest[0])
    owned = names("sigmas.csv", "design.json", "layout.png", "map.png", "targets_optimised.csv")
    with staged_dir(args.out, args.force, owned) as out:  # built aside: a failure leaves nothing

        R_ref, t_ref, R, t, offsets = _expected_poses(R_rest, t_rest, amplitudes, origin)
        estimation = design.Estimation(reference=(R_ref, t_ref), origin=origin,
                                       interior=args.interior)
        vis = np.asarray(design.visibility(camera, X, jnp.asarray(R), jnp.asarray(t)))
        hidden = int((~vis).sum())
        pred = design.predict(camera, X, R, t, sigma, estimation=estimation, visible=vis)
        regular = np.asarray(pred.regular)
        rows = _sigma_rows("given", pred, offsets, vis.sum(1), args.interior)
        summary = {"camera": str(args.camera), "targets": str(args.targets), "sigma_px": sigma,
                   "interior": args.interior, "poses": len(R),
                   "rest_pose": {"rvec": [float(v) for v in np.asarray(so3_log(R_ref))],
                                 "tvec": [float(v) for v in np.asarray(t_ref)]},
                   "motion_amplitudes": amplitudes,
                   "origin": None if origin is None else [float(v) for v in origin],
                   "units": "sigmas in m (surge, sway, heave, X0, Y0, Z0), deg (roll, pitch, yaw, "
                            "omega, phi, kappa), px (f, x0, y0)",
                   "hidden_target_poses": hidden}
        worst_given = np.where(regular.all(), np.asarray(pred.sigmas).max(0), np.inf)
        summary["given"] = {"n_targets": len(ids), "regular": bool(regular.all()),
                            "worst_sigmas": {d: float(worst_given[i])
                                             for i, d in enumerate(DOF_NAMES)}}
        print(f"{len(ids)} targets, {len(R)} expected pose(s), sigma {sigma:g} px"
              + (f"; {hidden} target-pose(s) outside the image or behind the camera are left out"
                 if hidden else ""))
        if not regular.all():
            print("the given layout is singular in some pose (too few or degenerate targets)")
        else:
            print("worst predicted sigmas (given): " + _fmt_sigmas(worst_given))
            extent = float(np.ptp(np.asarray(X), axis=0).max())
            if worst_given[3:].max() > 45 or worst_given[:3].max() > 10 * extent:
                print("warning: these sigmas are huge: the layout is nearly singular (targets "
                      "almost on one line, or too few seen); the prediction is meaningless",
                      file=sys.stderr)
                summary["given"]["nearly_singular"] = True

        layout = None
        if regions is not None:
            crit = settings["criterion"]
            opts = design.LayoutOptions(min_spacing=settings["min_spacing"],
                                        edge_margin=settings["edge_margin"],
                                        margin_px=settings["margin_px"],
                                        max_view_angle=settings["max_view_angle"],
                                        steps=settings["steps"], grid=settings["grid"])
            given = design.Targets(X, ids=ids,
                                   movable=_movable(settings["move"], ids, args.optimise))
            pmap = design.placement_map(camera, regions, R, t, sigma, targets=given,
                                        criterion=crit, options=opts, estimation=estimation)
            save_png(plot_placement_map(camera, R_ref, t_ref, pmap, X, regions), out / "map.png")
            layout = design.optimise_layout(camera, regions, R, t, sigma, targets=given,
                                            n_add=settings["add"], criterion=crit, options=opts,
                                            estimation=estimation)
            Xo = np.asarray(layout.points)
            write_targets(out / "targets_optimised.csv", layout.ids, Xo)
            pred_o = design.predict(camera, Xo, R, t, sigma, estimation=estimation)
            rows += _sigma_rows("optimised", pred_o, offsets,
                                np.full(len(R), len(Xo)), args.interior)
            worst_o = np.asarray(pred_o.sigmas).max(0)
            summary["optimised"] = {
                "n_targets": len(layout.ids), "criterion": {"kind": crit.kind,
                                                            "dofs": list(crit.dofs),
                                                            "units": crit.units},
                "before": _num(layout.before), "start": _num(layout.initial),
                "after": _num(layout.after), "improvement": _num(layout.improvement),
                "feasible": bool(layout.feasible), "violation": float(layout.violation),
                "worst_sigmas": {d: float(worst_o[i]) for i, d in enumerate(DOF_NAMES)},
                "settings": {k: v for k, v in settings.items() if k != "criterion"}}
            save_png(plot_layouts(camera, R_ref, t_ref, X, Xo, worst_given, worst_o, regions),
                     out / "layout.png")
            met = "met" if layout.feasible else f"NOT met (violation {layout.violation:.3g})"
            print(f"optimised {len(layout.ids)} targets: criterion ({crit.kind} of "
                  f"{', '.join(crit.dofs)}, {crit.units}) {layout.before:.4g} -> {layout.after:.4g}"
                  f" ({layout.improvement:.3g}x); constraints {met}")
            print("worst predicted sigmas (optimised): " + _fmt_sigmas(worst_o))
        else:
            save_png(plot_layouts(camera, R_ref, t_ref, X, None, worst_given, None, None,
                                  labels=("given", "")), out / "layout.png")

        if args.monte_carlo:
            rv, tv = np.asarray(so3_log(R_ref)), np.asarray(t_ref)
            checks = {"given": X}
            if layout is not None:
                checks["optimised"] = np.asarray(layout.points)
            summary["monte_carlo"] = {}
            for name, pts in checks.items():
                mc = design.monte_carlo(camera, pts, rv, tv, sigma, args.monte_carlo,
                                        estimation=design.Estimation(origin=origin,
                                                                     interior=args.interior))
                summary["monte_carlo"][name] = {
                    "n_trials": mc.n_trials, "n_valid": mc.n_valid,
                    "ratio_empirical_to_predicted": {d: float(mc.ratio[i])
                                                     for i, d in enumerate(DOF_NAMES)},
                    "standard_error": mc.standard_error}
                print(f"Monte Carlo ({name}, {mc.n_valid} of {mc.n_trials} frames): empirical / "
                      f"predicted sigma " + ", ".join(f"{d} {mc.ratio[i]:.3f}"
                                                      for i, d in enumerate(DOF_NAMES)))
        write_sigmas(out / "sigmas.csv", rows)
        write_design_summary(out / "design.json", summary)
    print(f"wrote {args.out}/sigmas.csv, design.json, layout.png"
          + (", map.png, targets_optimised.csv" if layout is not None else ""))
    return 0


def _expected_poses(R_rest, t_rest, amplitudes, origin):
    """``(R_ref, t_ref, R, t, offsets)``: the reference pose, the expected poses (the given
    ones, and the rest pose moved by the expected motion) and each one's 6DOF offset."""
    import jax.numpy as jnp

    from .. import design
    from ..motion import sixdof

    R_ref, t_ref = jnp.asarray(R_rest[0]), jnp.asarray(t_rest[0])
    offsets = design.motion_poses(amplitudes)
    Rm, tm = design.pose_from_sixdof(offsets[1:], R_ref, t_ref, origin)
    R = np.concatenate([R_rest, np.asarray(Rm)])
    t = np.concatenate([t_rest, np.asarray(tm)])
    if len(R_rest) > 1:
        extra = np.stack([np.asarray(sixdof(jnp.asarray(Ri), jnp.asarray(ti), R_ref, t_ref,
                                            jnp.zeros(3) if origin is None else
                                            jnp.asarray(origin)))
                          for Ri, ti in zip(R_rest[1:], t_rest[1:])])
        offsets = np.concatenate([offsets[:1], extra, offsets[1:]])
    return R_ref, t_ref, R, t, offsets


def _run_rig(args, sigma) -> int:
    """``design --rig``: the joint solve's predicted precision beside each camera's alone,
    optionally where to put one camera, checked by Monte Carlo through the joint solve."""
    import jax.numpy as jnp

    from .. import design
    from .._runtime.validate import check_camera, check_targets
    from ..design.figures import plot_camera_placement, plot_rig_sigmas
    from ..io import read_targets, write_design_summary, write_sigmas
    from ..io.fs import names, staged_dir
    from ..motion import DOF_NAMES
    from ..plots import save_png
    from ..rig import Rig

    for flag, value, default in (("--optimise", args.optimise, None),
                                 ("--interior", args.interior, "fixed")):
        if value != default:
            raise ValueError(f"argument {flag}: not with --rig (a single camera's layout study)")
    rig = Rig.load(args.rig)
    for i, cam in enumerate(rig.cameras):
        check_camera(cam, f"{args.rig} (camera {i})")
    ids, X = read_targets(args.targets)
    check_targets(X, args.targets, "fixed")
    R_rest, t_rest = parse_pose(args.pose)
    amplitudes = parse_motion(args.motion)
    origin = None if args.origin is None else _numbers(args.origin, 3, "--origin")
    check_rest_pose(rig.cameras[0], X, R_rest[0], t_rest[0])
    place = args.place_camera
    if place is not None and not 1 <= place < rig.n:
        raise ValueError(f"argument --place-camera: a camera of the rig other than 0 (1 to "
                         f"{rig.n - 1}), got {place}")
    dofs = tuple(d.strip() for d in args.dofs.split(",") if d.strip())
    bad = [d for d in dofs if d not in DOF_NAMES]
    if bad or not dofs:
        raise ValueError(f"argument --dofs: expected names of {', '.join(DOF_NAMES)}, got "
                         f"{args.dofs!r}")
    centre = (np.asarray(X).mean(0) if args.centre is None
              else _numbers(args.centre, 3, "--centre"))
    owned = names("sigmas.csv", "design.json", "sigmas.png", "placement.png", "rig_placed.yml")
    with staged_dir(args.out, args.force, owned) as out:
        R_ref, t_ref, R, t, offsets = _expected_poses(R_rest, t_rest, amplitudes, origin)
        joint = design.predict_rig(rig, X, R, t, sigma, reference=(R_ref, t_ref), origin=origin)
        solves = {"rig": (np.asarray(joint.sigmas), np.asarray(joint.n_visible).sum(1))}
        Ri, Ti = np.asarray(rig.R), np.asarray(rig.T)
        for i, cam in enumerate(rig.cameras):
            Rc = np.einsum("ij,pjk->pik", Ri[i], R)
            tc = np.einsum("ij,pj->pi", Ri[i], t) + Ti[i]
            vis = np.asarray(design.visibility(cam, X, jnp.asarray(Rc), jnp.asarray(tc)))
            est = design.Estimation(reference=(jnp.asarray(Rc[0]), jnp.asarray(tc[0])),
                                    origin=origin)
            pred = design.predict(cam, X, Rc, tc, sigma, estimation=est, visible=vis)
            s6 = np.where(np.asarray(pred.regular)[:, None], np.asarray(pred.sigmas), np.inf)
            solves[f"camera_{i}"] = (s6, vis.sum(1))
        rows = []
        for name, (s6, nv) in solves.items():
            for k in range(len(R)):
                r = {"layout": name, "pose": k}
                r.update({d: offsets[k, j] for j, d in enumerate(DOF_NAMES)})
                r["n_visible"] = int(nv[k])
                r.update({f"sigma_{d}": s6[k, j] for j, d in enumerate(DOF_NAMES)})
                rows.append(r)
        worst = {name: s6.max(0) for name, (s6, _) in solves.items()}
        summary = {"rig": str(args.rig), "targets": str(args.targets), "sigma_px": sigma,
                   "poses": len(R), "motion_amplitudes": amplitudes,
                   "origin": None if origin is None else [float(v) for v in origin],
                   "units": "sigmas in m (surge, sway, heave), deg (roll, pitch, yaw)",
                   "worst_sigmas": {name: {d: float(w[j]) for j, d in enumerate(DOF_NAMES)}
                                    for name, w in worst.items()}}
        print(f"{len(ids)} targets, {rig.n} cameras, {len(R)} expected pose(s), sigma "
              f"{sigma:g} px")
        for name, w in worst.items():
            print(f"worst predicted sigmas ({name.replace('_', ' ')}): " + _fmt_sigmas(w))
        save_png(plot_rig_sigmas(list(worst), list(worst.values())), out / "sigmas.png")
        checks = {"rig": rig}
        if place is not None:
            pl = design.place_camera(rig, place, X, R, t, sigma, centre=centre, dofs=dofs)
            pl.rig.save(out / "rig_placed.yml")
            save_png(plot_camera_placement(pl, place, dofs), out / "placement.png")
            summary["placement"] = {
                "camera": place, "dofs": list(dofs), "centre": [float(v) for v in centre],
                "azimuth_deg": pl.azimuth_deg,
                "mean_sigmas_before": {d: float(pl.sigmas_before[j])
                                       for j, d in enumerate(DOF_NAMES)},
                "mean_sigmas_after": {d: float(pl.sigmas[j]) for j, d in enumerate(DOF_NAMES)}}
            print(f"camera {place} placed {pl.azimuth_deg:+.1f} deg about the centre: "
                  + ", ".join(f"{d} {_fmt_one(pl.sigmas_before, d)} -> "
                              f"{_fmt_one(pl.sigmas, d)}" for d in dofs)
                  + " (mean predicted sigma)")
            checks["placed"] = pl.rig
        if args.monte_carlo:
            summary["monte_carlo"] = {}
            for name, r in checks.items():
                mc = design.monte_carlo_rig(r, X, R_ref, t_ref, sigma, args.monte_carlo,
                                            origin=origin)
                summary["monte_carlo"][name] = {
                    "n_trials": mc.n_trials, "n_valid": mc.n_valid,
                    "ratio_empirical_to_predicted": {d: float(mc.ratio[j])
                                                     for j, d in enumerate(DOF_NAMES)},
                    "standard_error": mc.standard_error}
                print(f"Monte Carlo through the joint solve ({name}, {mc.n_valid} of "
                      f"{mc.n_trials} frames): empirical / predicted sigma "
                      + ", ".join(f"{d} {mc.ratio[j]:.3f}" for j, d in enumerate(DOF_NAMES)))
        write_sigmas(out / "sigmas.csv", rows)
        write_design_summary(out / "design.json", summary)
    print(f"wrote {args.out}/sigmas.csv, design.json, sigmas.png"
          + (", placement.png, rig_placed.yml" if place is not None else ""))
    return 0


def _fmt_one(sig, dof: str) -> str:
    from ..motion import DOF_NAMES

    j = DOF_NAMES.index(dof)
    return f"{sig[j] * 1e3:.3g} mm" if j < 3 else f"{sig[j]:.3g} deg"


def _movable(move, ids, path) -> np.ndarray:
    if move == "all":
        return np.ones(len(ids), bool)
    if move == "none":
        return np.zeros(len(ids), bool)
    unknown = [m for m in move if m not in ids]
    if unknown:
        raise ValueError(f"{path}: key 'move': unknown target id(s) "
                         f"{', '.join(map(repr, unknown))}")
    return np.isin(ids, move)


def _num(x):
    return float(x) if math.isfinite(x) else None


def _fmt_sigmas(s):
    from ..motion import DOF_NAMES

    return ", ".join(f"{d} {s[i] * 1e3:.3g} mm" if i < 3 else f"{d} {s[i]:.3g} deg"
                     for i, d in enumerate(DOF_NAMES))
