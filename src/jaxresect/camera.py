"""The camera: pinhole intrinsics with OpenCV's Brown-Conrady distortion, in JAX.

Pixels follow OpenCV: x right, y down, origin at the *centre* of the top-left pixel.  The skew of
the camera matrix is zero (``K[0, 1] == 0``); a file or matrix with skew is refused.

Distortion is OpenCV's model in OpenCV's coefficient order
``(k1, k2, p1, p2[, k3[, k4, k5, k6[, s1, s2, s3, s4[, tau_x, tau_y]]]])``, applied to
normalised camera coordinates ``(x', y') = (X_c / Z_c, Y_c / Z_c)`` exactly as
``cv2.projectPoints`` does::

    r2 = x'^2 + y'^2
    x'' = x' (1 + k1 r2 + k2 r2^2 + k3 r2^3) / (1 + k4 r2 + k5 r2^2 + k6 r2^3)
          + 2 p1 x' y' + p2 (r2 + 2 x'^2) + s1 r2 + s2 r2^2
    y'' = y' (...) + p1 (r2 + 2 y'^2) + 2 p2 x' y' + s3 r2 + s4 r2^2
    u = fx x'' + cx,  v = fy y'' + cy

The tilted-sensor terms ``tau_x, tau_y`` are accepted only when zero.

The photogrammetric view of the same camera (the seeds' collinearity equations): principal
distance ``f = fx`` in pixels and image coordinates ``x_pg = u - cx``, ``y_pg = -(v - cy)``
(y up), so the principal point is ``x0 = y0 = 0`` relative to ``(cx, cy)``;
:meth:`Camera.photogrammetric` also reports it relative to the image centre.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import cv2
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ._runtime.decisions import all_known, values_of
from .io.fs import atomic_write
from .io.json import write_json
from .rotations import so3_exp

__all__ = ["Camera", "distort", "undistort"]

N_DIST = 12  # k1 k2 p1 p2 k3 k4 k5 k6 s1 s2 s3 s4
_VALID_N = (0, 4, 5, 8, 12, 14)
_DIST_NAMES = ("k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6", "s1", "s2", "s3", "s4",
               "tau_x", "tau_y")


def distort(dist: Float[Array, 12], xn: Float[Array, "*b 2"]) -> Float[Array, "*b 2"]:
    """Apply OpenCV distortion to normalised coordinates ``(x', y')`` -> ``(x'', y'')``."""
    k1, k2, p1, p2, k3, k4, k5, k6, s1, s2, s3, s4 = (dist[i] for i in range(N_DIST))
    x, y = xn[..., 0], xn[..., 1]
    r2 = x * x + y * y
    r4 = r2 * r2
    r6 = r4 * r2
    radial = (1 + k1 * r2 + k2 * r4 + k3 * r6) / (1 + k4 * r2 + k5 * r4 + k6 * r6)
    xy2 = 2 * x * y
    xd = x * radial + p1 * xy2 + p2 * (r2 + 2 * x * x) + s1 * r2 + s2 * r4
    yd = y * radial + p1 * (r2 + 2 * y * y) + p2 * xy2 + s3 * r2 + s4 * r4
    return jnp.stack([xd, yd], -1)


def _solve2(J, r):
    a, b, c, d = J[..., 0, 0], J[..., 0, 1], J[..., 1, 0], J[..., 1, 1]
    det = a * d - b * c
    det = jnp.where(jnp.abs(det) > 1e-300, det, 1e-300)
    return jnp.stack([(d * r[..., 0] - b * r[..., 1]) / det,
                      (a * r[..., 1] - c * r[..., 0]) / det], -1)


def _distort_jac(dist, x):
    f = lambda p: distort(dist, p)
    return jnp.vectorize(jax.jacfwd(f), signature="(2)->(2,2)")(x)


def undistort(dist: Float[Array, 12], xd: Float[Array, "*b 2"],
              iterations: int = 8) -> Float[Array, "*b 2"]:
    """Invert :func:`distort` by Newton's method: ``(x'', y'')`` -> ``(x', y')``.

    ``iterations`` Newton steps from ``x' = x''`` (quadratic convergence: 5 steps reach 1e-15 for
    random strong distortion, ``|k1| <= 0.45``, inside ``|x'| <= 0.45``; 8 by default).
    Derivatives are exact first-order ones by the
    implicit function theorem (one Newton step on a stopped-gradient solution), not
    differentiation through the iterations.
    """
    xd = jnp.asarray(xd)
    dist_c = jax.lax.stop_gradient(dist)
    xd_c = jax.lax.stop_gradient(xd)

    def body(_, x):
        r = distort(dist_c, x) - xd_c
        step = _solve2(_distort_jac(dist_c, x), r)
        # Newton with step halving when a step would increase the residual (robust far out).
        x_new = x - step
        worse = jnp.sum((distort(dist_c, x_new) - xd_c) ** 2, -1) > jnp.sum(r * r, -1)
        x_half = x - 0.5 * step
        return jnp.where(worse[..., None], x_half, x_new)

    x = jax.lax.fori_loop(0, iterations, body, xd_c)
    x = jax.lax.stop_gradient(x)
    J = jax.lax.stop_gradient(_distort_jac(dist_c, x))
    return x - _solve2(J, distort(dist, x) - xd)


class Camera(eqx.Module):
    """A pinhole camera with OpenCV distortion.

    Attributes:
        fx, fy: focal lengths in pixels.
        cx, cy: principal point in pixels (OpenCV pixel-centre convention).
        dist: ``(12,)`` distortion coefficients ``k1 k2 p1 p2 k3 k4 k5 k6 s1 s2 s3 s4``.
        width, height: image size in pixels, or ``None`` when unknown (static).
        n_dist: how many coefficients the camera was given with (static; for saving).

    A ``Camera`` is a JAX pytree: it can be passed through ``jit``/``vmap`` and differentiated
    with respect to its intrinsics.
    """

    fx: Float[Array, ""]
    fy: Float[Array, ""]
    cx: Float[Array, ""]
    cy: Float[Array, ""]
    dist: Float[Array, 12]
    width: int | None = eqx.field(static=True, default=None)
    height: int | None = eqx.field(static=True, default=None)
    n_dist: int = eqx.field(static=True, default=5)

    def __init__(self, fx, fy, cx, cy, dist=(), width=None, height=None, n_dist=None):
        self.fx = jnp.asarray(fx, dtype=float)
        self.fy = jnp.asarray(fy, dtype=float)
        self.cx = jnp.asarray(cx, dtype=float)
        self.cy = jnp.asarray(cy, dtype=float)
        d = _normalise_dist(dist)
        self.dist = d
        self.n_dist = int(n_dist) if n_dist is not None else int(np.size(dist))
        self.width = None if width is None else int(width)
        self.height = None if height is None else int(height)

    # ------------------------------------------------------------------ constructors and files
    @classmethod
    def from_opencv(cls, K, dist=None, image_size: tuple[int, int] | None = None) -> Camera:
        """From OpenCV's ``K`` (3x3, zero skew) and distortion vector; ``image_size = (w, h)``."""
        K = np.asarray(K, dtype=float)
        if K.shape != (3, 3):
            raise ValueError(f"argument 'K': expected a 3x3 camera matrix, got shape {K.shape}")
        if not np.all(np.isfinite(K)):
            raise ValueError("argument 'K': contains non-finite values")
        if abs(K[0, 1]) > 1e-12 * max(1.0, abs(K[0, 0])):
            raise ValueError("argument 'K': skew (K[0, 1] != 0) is not supported; "
                             "jaxresect's camera model has zero skew")
        if K[0, 0] <= 0 or K[1, 1] <= 0:
            raise ValueError("argument 'K': focal lengths K[0, 0] and K[1, 1] must be positive")
        if abs(K[2, 2] - 1) > 1e-12 or np.any(np.abs(K[2, :2]) > 1e-12) or abs(K[1, 0]) > 1e-12:
            raise ValueError(
                "argument 'K': expected the form [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]")
        dist = np.zeros(0) if dist is None else np.ravel(np.asarray(dist, dtype=float))
        w = h = None
        if image_size is not None:
            try:
                w, h = (float(v) for v in image_size)
            except (TypeError, ValueError):
                raise ValueError("argument 'image_size': expected (width, height)") from None
            if not all(v.is_integer() and 1 <= v <= MAX_IMAGE_SIDE for v in (w, h)):
                raise ValueError(f"argument 'image_size': expected whole numbers of pixels from 1 "
                                 f"to {MAX_IMAGE_SIDE}, got {tuple(image_size)!r}")
            w, h = int(w), int(h)
        return cls(K[0, 0], K[1, 1], K[0, 2], K[1, 2], dist, w, h)

    @classmethod
    def load(cls, path: str | os.PathLike) -> Camera:
        """Read a camera file: the project's JSON, or an OpenCV FileStorage YAML/XML file.

        JSON: ``{"fx", "fy", "cx", "cy", "dist": [...], "width", "height"}`` (``dist``, ``width``
        and ``height`` optional).  YAML/XML: ``camera_matrix`` and ``distortion_coefficients``
        (``image_width``/``image_height`` when present), as OpenCV's calibration samples write.
        Errors name the file and the field.
        """
        path = Path(path)
        if not path.exists():
            raise ValueError(f"{path}: camera file not found")
        suffix = path.suffix.lower()
        if suffix == ".json":
            return _load_json(path)
        if suffix in (".yml", ".yaml", ".xml"):
            return _load_filestorage(path)
        raise ValueError(f"{path}: unknown camera file type {suffix!r} "
                         "(expected .json, .yml, .yaml or .xml)")

    def save(self, path: str | os.PathLike) -> Path:
        """Write the camera (JSON, or OpenCV FileStorage for ``.yml/.yaml/.xml``), atomically."""
        path = Path(path)
        suffix = path.suffix.lower()
        dist = [float(v) for v in self.dist_opencv()]
        if suffix == ".json":
            doc = {"fx": float(self.fx), "fy": float(self.fy), "cx": float(self.cx),
                   "cy": float(self.cy), "dist": dist}
            if self.width is not None:
                doc["width"], doc["height"] = self.width, self.height
            return write_json(path, doc)
        if suffix in (".yml", ".yaml", ".xml"):
            def write(tmp: Path):
                fs = cv2.FileStorage(str(tmp), cv2.FILE_STORAGE_WRITE)
                if self.width is not None:
                    fs.write("image_width", int(self.width))
                    fs.write("image_height", int(self.height))
                fs.write("camera_matrix", np.asarray(self.K, dtype=np.float64))
                fs.write("distortion_coefficients",
                         np.asarray(dist, dtype=np.float64).reshape(-1, 1))
                fs.release()

            return atomic_write(path, write)
        raise ValueError(f"{path}: unknown camera file type {suffix!r} "
                         "(expected .json, .yml, .yaml or .xml)")

    # ------------------------------------------------------------------ views
    @property
    def K(self) -> Float[Array, "3 3"]:
        """OpenCV camera matrix ``[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]``."""
        z = jnp.zeros_like(self.fx)
        o = jnp.ones_like(self.fx)
        return jnp.stack([jnp.stack([self.fx, z, self.cx]), jnp.stack([z, self.fy, self.cy]),
                          jnp.stack([z, z, o])])

    @property
    def image_size(self) -> tuple[int, int] | None:
        """``(width, height)`` or ``None``."""
        return None if self.width is None else (self.width, self.height)

    def dist_opencv(self) -> np.ndarray:
        """Distortion coefficients as OpenCV takes them (as many as the camera was given)."""
        d = np.asarray(self.dist, dtype=np.float64)
        n = self.n_dist
        if n == 14:
            return np.concatenate([d, np.zeros(2)])
        return d[:n] if n else np.zeros(0)

    @property
    def has_distortion(self) -> bool:
        """Whether a projection must apply the distortion model: any coefficient non-zero,
        or the coefficients traced (under ``jit`` their value is not known; under ``grad`` or
        ``jacfwd`` with respect to them the model's derivative is not zero even at zero).
        The one rule of the resection, the smoother and the DLT."""
        dist = values_of(self.dist)
        return True if dist is None else bool(np.any(dist != 0))

    def photogrammetric(self, origin: str = "principal_point") -> dict[str, float]:
        """The seeds' interior orientation: principal distance ``f`` and principal point.

        ``origin="principal_point"`` (docs/conventions.md: ``x_pg = u - cx``, ``y_pg = -(v - cy)``)
        gives ``x0 = y0 = 0``; ``origin="image_centre"`` measures the principal point from the
        centre of the image (pixel ``((w - 1) / 2, (h - 1) / 2)``), y up, as a photogrammetrist's
        fiducial frame would.  ``aspect = fy / fx`` scales the y collinearity equation.
        """
        f = float(self.fx)
        aspect = float(self.fy) / f
        if origin == "principal_point":
            return {"f": f, "x0": 0.0, "y0": 0.0, "aspect": aspect}
        if origin == "image_centre":
            if self.width is None:
                raise ValueError("argument 'origin': 'image_centre' needs the camera's image size")
            return {"f": f, "x0": float(self.cx) - (self.width - 1) / 2,
                    "y0": (self.height - 1) / 2 - float(self.cy), "aspect": aspect}
        raise ValueError(f"argument 'origin': expected 'principal_point' or 'image_centre', "
                         f"got {origin!r}")

    def to_photo(self, uv: Float[Array, "*b 2"]) -> Float[Array, "*b 2"]:
        """Pixels -> photogrammetric image coordinates ``(u - cx, -(v - cy))``."""
        uv = jnp.asarray(uv)
        return jnp.stack([uv[..., 0] - self.cx, -(uv[..., 1] - self.cy)], -1)

    def from_photo(self, xy: Float[Array, "*b 2"]) -> Float[Array, "*b 2"]:
        """Photogrammetric image coordinates -> pixels."""
        xy = jnp.asarray(xy)
        return jnp.stack([xy[..., 0] + self.cx, self.cy - xy[..., 1]], -1)

    def with_interior(self, f, x0, y0) -> Camera:
        """The camera with interior orientation ``(f, x0, y0)`` (photogrammetric, relative to the
        current principal point): ``fx = f``, ``fy = f * fy/fx``, ``cx += x0``, ``cy -= y0``."""
        aspect = self.fy / self.fx
        return eqx.tree_at(lambda c: (c.fx, c.fy, c.cx, c.cy), self,
                           (jnp.asarray(f), jnp.asarray(f) * aspect, self.cx + x0, self.cy - y0))

    # ------------------------------------------------------------------ projection
    def normalised_to_pixels(self, xd: Float[Array, "*b 2"]) -> Float[Array, "*b 2"]:
        """Distorted normalised coordinates -> pixels: ``u = fx x'' + cx``, ``v = fy y'' + cy``."""
        return jnp.stack([self.fx * xd[..., 0] + self.cx, self.fy * xd[..., 1] + self.cy], -1)

    def pixels_to_normalised(self, uv: Float[Array, "*b 2"]) -> Float[Array, "*b 2"]:
        """Pixels -> distorted normalised coordinates (the inverse of the camera matrix)."""
        uv = jnp.asarray(uv)
        return jnp.stack([(uv[..., 0] - self.cx) / self.fx, (uv[..., 1] - self.cy) / self.fy], -1)

    def project_camera(self, points_cam: Float[Array, "*b 3"], distorted: bool = True
                       ) -> Float[Array, "*b 2"]:
        """Project points given in camera coordinates (OpenCV axes) to pixels;
        ``distorted=False`` skips the distortion model (for a camera without it,
        :attr:`has_distortion`)."""
        points_cam = jnp.asarray(points_cam)
        xn = points_cam[..., :2] / points_cam[..., 2:3]
        return self.normalised_to_pixels(distort(self.dist, xn) if distorted else xn)

    def project(self, points: Float[Array, "*b 3"], rvec: Float[Array, 3],
                tvec: Float[Array, 3]) -> Float[Array, "*b 2"]:
        """Project object points through the OpenCV pose ``X_cam = R(rvec) X + tvec``.

        Identical to ``cv2.projectPoints(points, rvec, tvec, K, dist)``.
        """
        R = so3_exp(jnp.asarray(rvec))
        Xc = jnp.einsum("ij,...j->...i", R, jnp.asarray(points)) + jnp.asarray(tvec)
        return self.project_camera(Xc)

    def undistort_points(self, uv: Float[Array, "*b 2"], iterations: int = 8
                         ) -> Float[Array, "*b 2"]:
        """Pixels -> undistorted normalised coordinates (``cv2.undistortPoints`` without R, P)."""
        return undistort(self.dist, self.pixels_to_normalised(uv), iterations)

    def undistort_pixels(self, uv: Float[Array, "*b 2"], iterations: int = 8
                         ) -> Float[Array, "*b 2"]:
        """Pixels -> the pixels an ideal (distortion-free) camera with the same K would see."""
        xn = self.undistort_points(uv, iterations)
        return jnp.stack([self.fx * xn[..., 0] + self.cx, self.fy * xn[..., 1] + self.cy], -1)

    def __repr__(self) -> str:  # concise, for logs and errors
        try:
            s = (f"Camera(fx={float(self.fx):.3f}, fy={float(self.fy):.3f}, "
                 f"cx={float(self.cx):.3f}, cy={float(self.cy):.3f}, "
                 f"dist={np.round(self.dist_opencv(), 6).tolist()}")
        except Exception:  # traced values
            return "Camera(<traced>)"
        if self.width is not None:
            s += f", size={self.width}x{self.height}"
        return s + ")"


def _normalise_dist(dist) -> jax.Array:
    if isinstance(dist, jax.Array) and dist.shape == (N_DIST,):
        return dist.astype(float)
    if not all_known(dist):                 # traced (differentiated): zero-padded in JAX
        d = jnp.ravel(dist).astype(float)
        if d.size not in _VALID_N or d.size == 14:
            raise ValueError(f"argument 'dist': expected 0, 4, 5, 8 or 12 distortion "
                             f"coefficients when traced, got {d.size}")
        return jnp.concatenate([d, jnp.zeros(N_DIST - d.size, d.dtype)])
    d = np.ravel(np.asarray(dist, dtype=float))
    if d.size not in _VALID_N:
        raise ValueError(f"argument 'dist': expected 0, 4, 5, 8, 12 or 14 distortion coefficients "
                         f"(OpenCV order k1 k2 p1 p2 k3 k4 k5 k6 s1 s2 s3 s4 tau_x tau_y), "
                         f"got {d.size}")
    if not np.all(np.isfinite(d)):
        raise ValueError("argument 'dist': contains non-finite values")
    if d.size == 14:
        if np.any(d[12:] != 0):
            raise ValueError("argument 'dist': the tilted-sensor terms tau_x, tau_y must be zero "
                             "(not supported)")
        d = d[:12]
    return jnp.asarray(np.concatenate([d, np.zeros(N_DIST - d.size)]))


def _field(path: Path, doc: dict, name: str):
    if name not in doc:
        raise ValueError(f"{path}: missing field {name!r}")
    return doc[name]


MAX_IMAGE_SIDE = 100_000
"""The largest image width or height (pixels) a camera file may give."""


def _image_dimension(path: Path, name: str, value) -> int:
    """A width or height: a whole number of pixels from 1 to :data:`MAX_IMAGE_SIDE`."""
    v = _number(path, name, value)
    if not v.is_integer() or not 1 <= v <= MAX_IMAGE_SIDE:
        raise ValueError(f"{path}: field {name!r} must be a whole number of pixels from 1 to "
                         f"{MAX_IMAGE_SIDE}, got {value!r}")
    return int(v)


def _number(path: Path, name: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, str)):
        raise ValueError(f"{path}: field {name!r} must be a number, got {value!r}")
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{path}: field {name!r} must be a number, got {value!r}") from None
    if not math.isfinite(v):
        raise ValueError(f"{path}: field {name!r} must be finite, got {value!r}")
    return v


def _load_json(path: Path) -> Camera:
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: not valid JSON (line {exc.lineno}, column {exc.colno}: "
                         f"{exc.msg})") from None
    except RecursionError:
        raise ValueError(f"{path}: not a camera file: JSON nested too deeply") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ValueError(f"{path}: cannot be read ({exc})") from None
    if not isinstance(doc, dict):
        raise ValueError(f"{path}: expected a JSON object with fields fx, fy, cx, cy")
    vals = {k: _number(path, k, _field(path, doc, k)) for k in ("fx", "fy", "cx", "cy")}
    for k in ("fx", "fy"):        # named as the file names them, not as K[0, 0]
        if not vals[k] > 0:
            raise ValueError(f"{path}: field {k!r} (a focal length in pixels) must be positive, "
                             f"got {vals[k]:g}")
    dist = doc.get("dist", [])
    if not isinstance(dist, list):
        raise ValueError(f"{path}: field 'dist' must be a list of numbers")
    dist = [_number(path, f"dist[{i}]", v) for i, v in enumerate(dist)]
    w, h = doc.get("width"), doc.get("height")
    if (w is None) != (h is None):
        raise ValueError(f"{path}: give both 'width' and 'height' or neither")
    try:
        K = np.array([[vals["fx"], 0, vals["cx"]], [0, vals["fy"], vals["cy"]], [0, 0, 1]])
        size = None if w is None else (_image_dimension(path, "width", w),
                                       _image_dimension(path, "height", h))
        return Camera.from_opencv(K, dist, size)
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from None


def _fs_seq(path: Path, name: str, node) -> list:
    """A FileStorage sequence of numbers (or of sequences of numbers) as nested lists."""
    out = []
    for k in range(node.size()):
        item = node.at(k)
        if item.isSeq():
            out.append(_fs_seq(path, name, item))
        elif item.isInt() or item.isReal():
            out.append(float(item.real()))
        else:
            raise ValueError(f"{path}: field {name!r}: element {k} is not a number")
    return out


def _fs_matrix(path: Path, name: str, node) -> np.ndarray:
    """A matrix field of an OpenCV FileStorage file: an ``!!opencv-matrix``, or plain YAML (a
    mapping ``rows, cols, data`` without the tag, a list of numbers, or a list of rows)."""
    if node.empty() or node.isNone():
        raise ValueError(f"{path}: missing field {name!r}")
    if node.isSeq():
        try:
            return np.asarray(_fs_seq(path, name, node), dtype=float)
        except ValueError as exc:
            if str(exc).startswith(str(path)):
                raise
            raise ValueError(f"{path}: field {name!r}: rows of different lengths") from None
    if not node.isMap():
        raise ValueError(f"{path}: field {name!r} must be a matrix (rows, cols, data) or a list "
                         f"of numbers")
    try:
        mat = node.mat()
    except cv2.error:
        mat = None
    if mat is not None:
        return np.asarray(mat, dtype=float)
    rows, cols, data = node.getNode("rows"), node.getNode("cols"), node.getNode("data")
    if data.empty() or not data.isSeq():
        raise ValueError(f"{path}: field {name!r}: no 'data' list (truncated file?)")
    values = np.asarray(_fs_seq(path, name, data), dtype=float).ravel()
    r = int(rows.real()) if (rows.isInt() or rows.isReal()) else None
    c = int(cols.real()) if (cols.isInt() or cols.isReal()) else None
    if r is None or c is None or r * c != values.size:
        raise ValueError(f"{path}: field {name!r}: {values.size} data values do not fill "
                         f"rows x cols = {r} x {c} (truncated file?)")
    return values.reshape(r, c)


def _fs_size(path: Path, fs):
    """``(image_width, image_height)`` when both are present (positive whole numbers)."""
    wn, hn = fs.getNode("image_width"), fs.getNode("image_height")
    if wn.empty() and hn.empty():
        return None
    if wn.empty() != hn.empty():
        raise ValueError(f"{path}: give both 'image_width' and 'image_height' or neither")
    size = []
    for label, node in (("image_width", wn), ("image_height", hn)):
        if not (node.isInt() or node.isReal()):
            raise ValueError(f"{path}: field {label!r} must be a number, got "
                             f"{node.string()!r}" if node.isString() else
                             f"{path}: field {label!r} must be a number")
        size.append(_image_dimension(path, label, node.real()))
    return tuple(size)


def _load_filestorage(path: Path) -> Camera:
    try:
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    except (cv2.error, SystemError) as exc:
        text = str(getattr(exc, "__cause__", None) or exc).strip()
        msg = text.splitlines()[-1] if text else "parse error"
        raise ValueError(f"{path}: not a readable OpenCV FileStorage file ({msg})") from None
    if not fs.isOpened():
        raise ValueError(f"{path}: not a readable OpenCV FileStorage file")
    try:
        if not fs.root().isMap():
            raise ValueError(f"{path}: expected a mapping with camera_matrix and "
                             f"distortion_coefficients")
        K = _fs_matrix(path, "camera_matrix", fs.getNode("camera_matrix"))
        if K.shape != (3, 3) and K.size == 9:
            K = K.reshape(3, 3)
        if K.shape != (3, 3):
            raise ValueError(f"{path}: field 'camera_matrix' must be a 3x3 matrix, got shape "
                             f"{K.shape}")
        dist = _fs_matrix(path, "distortion_coefficients",
                          fs.getNode("distortion_coefficients"))
        size = _fs_size(path, fs)
    except cv2.error as exc:
        msg = str(exc).strip().splitlines()[-1] if str(exc).strip() else "parse error"
        raise ValueError(f"{path}: not a readable camera file ({msg})") from None
    finally:
        fs.release()
    try:
        return Camera.from_opencv(K, dist.ravel(), size)
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from None
