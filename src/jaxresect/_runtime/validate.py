"""Checks made once, at the public boundary, with errors that name the argument.

Inside jitted code nothing raises; data-dependent problems become per-frame status codes
(see :mod:`jaxresect.status`).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..camera import Camera
from ..status import Status
from .decisions import all_known, values_of


def as_float_array(name: str, value, *, ndim: Sequence[int] | int | None = None,
                   last: int | None = None, allow_nan: bool = False) -> np.ndarray:
    """Convert ``value`` to a float64 NumPy array, checking shape and finiteness.

    Raises ``ValueError`` naming ``name`` on any problem.
    """
    kind = getattr(value, "dtype", None)
    try:
        kind = (kind if kind is not None else np.asarray(value).dtype).kind
    except (TypeError, ValueError):
        kind = "O"
    if kind in "OUSVMm":     # objects (None), text, bytes, records, dates: not numbers
        what = {"U": "text", "S": "bytes", "O": "Python objects"}.get(kind, f"dtype kind {kind!r}")
        raise ValueError(f"argument {name!r}: holds {what}, not numbers; give a float array "
                         f"(NaN where a value is missing)")
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(
            f"argument {name!r}: cannot be read as an array of numbers ({exc})") from None
    if ndim is not None:
        allowed = (ndim,) if isinstance(ndim, int) else tuple(ndim)
        if arr.ndim not in allowed:
            want = " or ".join(f"{d}-D" for d in allowed)
            raise ValueError(f"argument {name!r}: expected a {want} array, got shape {arr.shape}")
    if last is not None and (arr.ndim == 0 or arr.shape[-1] != last):
        raise ValueError(
            f"argument {name!r}: last axis must have length {last}, got shape {arr.shape}")
    if not allow_nan and not np.all(np.isfinite(arr)):
        bad = np.argwhere(~np.isfinite(arr))[0]
        raise ValueError(
            f"argument {name!r}: non-finite value at index {tuple(int(i) for i in bad)}")
    if allow_nan and np.any(np.isinf(arr)):
        bad = np.argwhere(np.isinf(arr))[0]
        raise ValueError(f"argument {name!r}: infinite value at index {tuple(int(i) for i in bad)}")
    return arr


def positive(name: str, value: float) -> float:
    """A strictly positive finite float, or ``ValueError`` naming ``name``."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"argument {name!r}: expected a number, got {value!r}") from None
    if not np.isfinite(v) or v <= 0:
        raise ValueError(f"argument {name!r}: must be a positive number, got {value!r}")
    return v


def check_targets(X, name: str = "targets", interior: str = "fixed") -> None:
    """Up-front sanity of the control points (``(n, 3)`` metres): at least 4 (5 with
    ``interior="free"``: nine unknowns), finite, not absurdly far (|X| < 1e8 m), not coincident
    and not all on one line.  ``ValueError`` says which, naming ``name`` (the file)."""
    X = np.asarray(X, float)
    n = X.shape[0] if X.ndim == 2 else 0
    if X.ndim != 2 or X.shape[1] != 3:
        raise ValueError(f"{name}: expected (n, 3) target coordinates, got shape {X.shape}")
    if n < 4:
        raise ValueError(f"{name}: {n} target(s); a space resection needs at least 4 (6 or more "
                         f"recommended)")
    if interior == "free" and n < 5:
        raise ValueError(f"{name}: {n} targets; --interior free adjusts 9 parameters and needs "
                         f"at least 5 targets (more than 9 / 2)")
    if not np.all(np.isfinite(X)):
        raise ValueError(f"{name}: non-finite target coordinates")
    big = np.abs(X).max()
    if big > 1e8:  # beyond the Earth (national grid coordinates, ~1e7 m, are fine)
        raise ValueError(f"{name}: target coordinates up to {big:.3g} m; expected metres "
                         f"(|X| < 1e8 m)")
    centred = X - X.mean(0)
    sv = np.linalg.svd(centred, compute_uv=False)
    scale = max(float(sv[0]), 1e-300)
    if sv[0] <= 1e-9 * max(1.0, big):
        raise ValueError(f"{name}: all {n} targets are at the same point")
    if sv[1] <= 1e-6 * scale:
        raise ValueError(f"{name}: all {n} targets lie on one line; the pose is not determined "
                         f"(spread them over a plane or a volume)")


def check_camera(camera, name: str = "camera") -> None:
    """Up-front sanity of the interior orientation: focal lengths of at least 1 px and at most
    1e7 px, and (with an image size) the principal point within one image size of the image."""
    fx, fy = float(camera.fx), float(camera.fy)
    for label, f in (("fx", fx), ("fy", fy)):
        if not (1.0 <= f <= 1e7):
            raise ValueError(f"{name}: {label} = {f:g} px is not a plausible focal length "
                             f"(expected 1 to 1e7 pixels)")
    size = camera.image_size
    if size is not None:
        w, h = size
        cx, cy = float(camera.cx), float(camera.cy)
        if not (-w <= cx <= 2 * w) or not (-h <= cy <= 2 * h):
            raise ValueError(f"{name}: principal point ({cx:g}, {cy:g}) px is far outside the "
                             f"{w}x{h} image")
        _check_radial_distortion(camera, name)


def _check_radial_distortion(camera, name: str) -> None:
    """Within the image (normalised radius up to the farthest corner) the radial distortion
    factor ``(1 + k1 r^2 + k2 r^4 + k3 r^6) / (1 + k4 r^2 + k5 r^4 + k6 r^6)`` must stay within
    1/20 to 20 and, over the inner 70 % of that radius, the distorted radius must grow with the
    radius: otherwise the coefficients are not a lens (e.g. k1 = 1e6) and every fit would be
    garbage."""
    d = np.zeros(8)
    dist = np.asarray(camera.dist_opencv(), float)[:8]
    d[:dist.size] = dist
    if not np.any(d):
        return
    k1, k2, _, _, k3, k4, k5, k6 = d
    w, h = camera.image_size
    fx, fy, cx, cy = (float(v) for v in (camera.fx, camera.fy, camera.cx, camera.cy))
    corners = np.array([[-0.5, -0.5], [w - 0.5, -0.5], [-0.5, h - 0.5], [w - 0.5, h - 0.5]])
    r_max = float(np.max(np.hypot((corners[:, 0] - cx) / fx, (corners[:, 1] - cy) / fy)))
    r = np.linspace(0.0, r_max, 257)[1:]
    r2 = r * r
    with np.errstate(all="ignore"):
        factor = (1 + r2 * (k1 + r2 * (k2 + r2 * k3))) / (1 + r2 * (k4 + r2 * (k5 + r2 * k6)))
        rd = r * factor
    ok = np.isfinite(factor) & (factor > 1 / 20) & (factor < 20)
    # a fold near the corners is common in real calibrations (high-order terms poorly
    # constrained where the chart never was); only a fold in the inner 70 % is refused
    step = np.diff(np.r_[0.0, rd])
    inner = r <= 0.7 * r_max
    grows = np.all(step[inner] > 0)
    if not ok.all() or not grows:
        bad = r[~ok][0] if not ok.all() else r[inner][np.argmax(step[inner] <= 0)]
        raise ValueError(f"{name}: the distortion coefficients {dist.tolist()} are not a lens "
                         f"inside the image (at normalised radius {bad:.3g} the radial factor "
                         f"is {factor[r == bad][0]:.3g} and the distorted radius must grow with "
                         f"the radius)")


def check_resect_inputs(camera, object_points, image_points, *, sigma_px=None) -> None:
    """The checks :func:`jaxresect.resect` should make before solving, with ``ValueError``
    naming the argument and the expected shape or range.

    ``object_points`` ``(n, 3)`` or ``(F, n, 3)`` finite metres, ``n >= 4``; ``image_points``
    ``(F, n, 2)`` or ``(n, 2)`` real pixels with ``F >= 1``, NaN where a target is not seen
    (never inf); ``sigma_px`` ``None`` or a positive finite number.  Values that are traced
    (inside ``jit``/``vmap``) are checked for shape only."""
    if not isinstance(camera, Camera):
        raise ValueError(f"argument 'camera': expected a jaxresect.Camera, got "
                         f"{type(camera).__name__}")
    shapes = {}
    for name, value, ndims, last, nan in (("object_points", object_points, (2, 3), 3, False),
                                          ("image_points", image_points, (2, 3), 2, True)):
        if np.iscomplexobj(value):
            raise ValueError(f"argument {name!r}: complex values; expected real numbers")
        known = values_of(value) if hasattr(value, "shape") else value
        if known is None:  # traced: the shape is all there is
            shape = tuple(value.shape)
            if len(shape) not in ndims or shape[-1] != last:
                raise ValueError(f"argument {name!r}: expected shape (..., {last}) with "
                                 f"{' or '.join(map(str, ndims))} axes, got {shape}")
        else:
            shape = as_float_array(name, known, ndim=ndims, last=last, allow_nan=nan).shape
        shapes[name] = shape
    n = shapes["object_points"][-2]
    if n < 4:
        raise ValueError(f"argument 'object_points': {n} point(s); a space resection "
                         f"needs at least 4, shape (n >= 4, 3)")
    uv = shapes["image_points"]
    if len(uv) == 3 and uv[0] == 0:
        raise ValueError("argument 'image_points': no frames (shape (0, n, 2)); expected "
                         "(F >= 1, n, 2)")
    if uv[-2] != n:
        raise ValueError(f"argument 'image_points': {uv[-2]} points per frame but "
                         f"'object_points' has {n}; expected shape (F, {n}, 2)")
    if sigma_px is not None and all_known(sigma_px):
        sigma = values_of(sigma_px)
        positive("sigma_px", sigma.item() if sigma.size == 1 else sigma)


def status_breakdown(status) -> str:
    """``"30 frames: 24 x too_few_points, 6 x no_convergence; mostly too few visible ..."``:
    why frames have no valid pose, from their status codes."""
    status = np.asarray(status)
    codes, counts = np.unique(status, return_counts=True)
    parts = []
    for c, n in zip(codes, counts):
        try:
            name = Status(int(c)).name.lower()
        except ValueError:
            name = f"status {int(c)}"
        parts.append(f"{n} x {name}")
    common = int(codes[np.argmax(counts)])
    known = {int(s) for s in Status}
    why = f"; mostly {Status(common).message}" if common in known and common != 0 else ""
    return f"{len(status)} frames: " + ", ".join(parts) + why
