"""Direct Linear Transformation: initial values for the space resection, without any guess.

The 11-parameter DLT of Abdel-Aziz and Karara (1971)::

    u = (L1 X + L2 Y + L3 Z + L4) / (L9 X + L10 Y + L11 Z + 1)
    v = (L5 X + L6 Y + L7 Z + L8) / (L9 X + L10 Y + L11 Z + 1)

is the 3x4 projection matrix ``P = [[L1..L4], [L5..L8], [L9, L10, L11, 1]]`` (up to scale).  It
is solved from >= 6 non-coplanar control points by SVD of the homogeneous system, with Hartley
normalisation of both point sets (Hartley & Zisserman, *Multiple View Geometry*, 4.4), and
decomposed (RQ) into interior orientation (f, principal point) and exterior orientation
(projection centre X0, rotation) with the sign fixed so that the points lie in front.

Coplanar control points make the 11-parameter DLT degenerate.  It is detected from the singular
values of the centred point cloud (``s3 / s1 < planar_tol``); such frames are initialised from a
plane homography with the camera's known interior orientation instead.  Collinear points or
too few points give :data:`~jaxresect.status.Status` codes in batched use and a ``ValueError``
naming the problem in single-frame use.

All kernels take a fixed number of points with a visibility mask so they can be ``vmap``-ed over
the frames of a video.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int

from ..._numerics import linalg as _la
from ..._runtime import compile as _compile
from ..._runtime.validate import as_float_array
from ...camera import Camera, undistort
from ...rotations import FLIP_YZ, matrix_to_opk, so3_log
from ...status import Status

__all__ = [
    "PLANAR_TOL",
    "DLTResult",
    "solve_dlt",
    "dlt_matrix",
    "dlt_parameters",
    "decompose_projection",
    "homography",
    "initial_pose",
    "initial_pose_kernel",
    "geometry_class",
]

PLANAR_TOL = 1e-3
"""Point clouds with ``s3 / s1`` below this (centred singular values) are treated as planar."""
COLLINEAR_TOL = 1e-6
"""Point clouds with ``s2 / s1`` below this are collinear: no pose can be resolved."""


# ----------------------------------------------------------------------------- kernels (1 frame)
def _similarity(points, w):
    """Hartley normalisation: centroid to origin, RMS distance to sqrt(d).

    Returns ``(T, T^-1, normalised points)`` with ``T = [[s I, -s c], [0, 1]]``.
    """
    d = points.shape[-1]
    wsum = jnp.maximum(jnp.sum(w), 1.0)
    c = jnp.sum(points * w[:, None], 0) / wsum
    r2 = jnp.sum(w * jnp.sum((points - c) ** 2, -1)) / wsum
    s = jnp.sqrt(d / jnp.where(r2 > 0, r2, 1.0))
    T = jnp.eye(d + 1).at[:d, :d].multiply(s).at[:d, d].set(-s * c)
    Ti = jnp.eye(d + 1).at[:d, :d].multiply(1.0 / s).at[:d, d].set(c)
    return T, Ti, (points - c) * s


def _design_matrix(Xh, xn, w):
    """Rows ``[X~, 0, -x X~]`` and ``[0, X~, -y X~]`` of the homogeneous DLT/homography system."""
    z = jnp.zeros_like(Xh)
    r1 = jnp.concatenate([Xh, z, -xn[:, :1] * Xh], -1)
    r2 = jnp.concatenate([z, Xh, -xn[:, 1:2] * Xh], -1)
    return jnp.concatenate([r1 * w[:, None], r2 * w[:, None]], 0)


def _normal_matrix(Xh, xn, w):
    """``A^T A`` of :func:`_design_matrix` assembled from four moment matrices of ``X~`` (weighted
    by 1, x, y and x^2 + y^2): 4 d^2 n products instead of 9 d^2 n.  The sums run over the
    points as the last (contiguous) axis: under ``vmap`` on a CPU that is several times faster
    than summing over a middle axis."""
    x, y = xn[:, 0], xn[:, 1]
    C = jnp.stack([w, w * x, w * y, w * (x * x + y * y)])
    XT = Xh.T
    S0, Sx, Sy, S2 = jnp.sum(C[:, None, None, :] * (XT[:, None, :] * XT[None, :, :])[None],
                             axis=-1)
    Z = jnp.zeros_like(S0)
    return jnp.block([[S0, Z, -Sx], [Z, S0, -Sy], [-Sx, -Sy, S2]])


def _solve_normal(N, d: int):
    """The coefficients ``p = (a, b, c, 1)`` (``a, b``: ``d``, ``c``: ``d - 1``) that solve the
    first ``3 d - 1`` rows of ``N p = 0``, ``N`` from :func:`_normal_matrix`, by its blocks.

    ``N = [[S0, 0, -Sx], [0, S0, -Sy], [-Sx, -Sy, S2]]``: the rows of ``a`` and ``b`` give
    ``a = S0^-1 Sx (c, 1)`` and ``b = S0^-1 Sy (c, 1)``, and the rest the Schur complement's
    system ``M (c, 1) = 0`` in its first ``d - 1`` rows, ``M = S2 - Sx S0^-1 Sx - Sy S0^-1 Sy``.
    That is the elimination a Cholesky factorisation of the whole ``(3 d - 1)``-square system
    performs, with its zero blocks skipped: one ``d x d`` factor (4x4 for the DLT) and one of
    ``d - 1``, unrolled, instead of an 11x11 one in a loop (256 narrow-field frames, best of
    300: the DLT 6.4 -> 3.2-3.7 us a frame, the homography 3.1 -> 1.9; the starts differ by
    ~1e-13).  The diagonal gets the same relative jitter as the whole system's factorisation
    had (``1e-12`` of its mean diagonal)."""
    S0, Sx, Sy, S2 = N[:d, :d], -N[:d, 2 * d:], -N[d:2 * d, 2 * d:], N[2 * d:, 2 * d:]
    m = d - 1
    jitter = 1e-12 * (2.0 * jnp.trace(S0) + jnp.trace(S2[:m, :m])) / (3 * d - 1)
    L0, _ = _la.cholesky(S0 + jitter * jnp.eye(d, dtype=N.dtype))
    Ax, Ay = _la.cho_solve(L0, Sx), _la.cho_solve(L0, Sy)
    M = S2 - Sx.T @ Ax - Sy.T @ Ay
    Lm, _ = _la.cholesky(M[:m, :m] + jitter * jnp.eye(m, dtype=N.dtype))
    c = jnp.concatenate([_la.cho_solve(Lm, -M[:m, m]), jnp.ones(1, N.dtype)])
    return jnp.concatenate([Ax @ c, Ay @ c, c])


def _solve_homogeneous(Xh, xn, w, method):
    """Minimise ``|A p|`` over the DLT/homography coefficients ``p``; returns ``p / |p|``.

    ``"svd"``: ``|p| = 1``, the smallest right singular vector of ``A``.  ``"normal"``: the
    classical normalisation ``p[-1] = 1`` (Abdel-Aziz and Karara's L12 = 1, here in Hartley's
    normalised coordinates, where it is the depth of the centroid and never 0 for points in
    front of the camera), solved from the normal equations by an unrolled Cholesky.
    """
    if method == "svd":
        _, _, Vt = jnp.linalg.svd(_design_matrix(Xh, xn, w), full_matrices=False)
        return Vt[-1]
    if method == "normal":
        p = _solve_normal(_normal_matrix(Xh, xn, w), Xh.shape[-1])
        return p / jnp.linalg.norm(p)
    raise ValueError(f"argument 'method': expected 'svd' or 'normal', got {method!r}")


def dlt_matrix(object_points: Float[Array, "n 3"], image_points: Float[Array, "n 2"],
               w: Float[Array, " n"], method: str = "svd") -> Float[Array, "3 4"]:
    """Normalised DLT of one frame: projection matrix ``P`` (3x4, ``||P|| = 1``,
    ``det P[:, :3] > 0``).

    ``w`` is 1 for points that take part and 0 for the others; ``method`` is ``"svd"`` or
    ``"normal"`` (see :func:`_solve_homogeneous`; ``"normal"`` is the fast path that seeds the
    whole-video solve).
    """
    T3, _, Xn = _similarity(object_points, w)
    _, T2i, xn = _similarity(image_points, w)
    Xh = jnp.concatenate([Xn, jnp.ones_like(Xn[:, :1])], -1)
    Pn = _solve_homogeneous(Xh, xn, w, method).reshape(3, 4)
    P = T2i @ Pn @ T3
    P = P / jnp.linalg.norm(P)
    return P * jnp.where(_la.det3(P[:, :3]) < 0, -1.0, 1.0)


def dlt_parameters(P: Float[Array, "3 4"]) -> Float[Array, 11]:
    """The eleven DLT coefficients ``L1..L11`` of a projection matrix (``P[2, 3]`` scaled to 1)."""
    L = P / P[2, 3]
    return jnp.concatenate([L[0], L[1], L[2, :3]])


def decompose_projection(P: Float[Array, "3 4"]):
    """Split ``P = lambda K [R | -R C]`` into interior and exterior orientation.

    Returns ``(K, R_cv, C)``: ``K`` upper triangular with ``K[2, 2] = 1`` and positive focal
    lengths (``K[0, 1]`` is the DLT's skew, ~0 for real cameras), ``R_cv`` the OpenCV rotation
    (object -> camera, re-orthogonalised), ``C`` the projection centre ``X0``.  The sign of ``P``
    is taken with ``det P[:, :3] > 0``, the convention under which points in front of the camera
    have positive third homogeneous coordinate.
    """
    P = P * jnp.where(_la.det3(P[:, :3]) < 0, -1.0, 1.0)
    M = P[:, :3]
    K, R = _la.rq3(M)
    K = K / K[2, 2]
    R, _ = _la.polar3(R)
    C = -_la.inv3(M) @ P[:, 3]
    return K, R, C


def homography(src: Float[Array, "n 2"], dst: Float[Array, "n 2"],
               w: Float[Array, " n"], method: str = "svd") -> Float[Array, "3 3"]:
    """Plane homography ``dst ~ H src`` by the normalised DLT (``||H|| = 1``); ``method`` as in
    :func:`dlt_matrix` (``"normal"`` fixes ``H[2, 2]`` of the normalised problem to 1)."""
    Ts, _, sn = _similarity(src, w)
    _, Tdi, dn = _similarity(dst, w)
    sh = jnp.concatenate([sn, jnp.ones_like(sn[:, :1])], -1)
    Hn = _solve_homogeneous(sh, dn, w, method).reshape(3, 3)
    H = Tdi @ Hn @ Ts
    return H / jnp.linalg.norm(H)


def _point_cloud_shape(points, w):
    """Centroid, centred singular values ``s1 >= s2 >= s3`` and right singular vectors (rows) of
    the visible points (from the eigen-decomposition of the 3x3 scatter matrix)."""
    wsum = jnp.maximum(jnp.sum(w), 1.0)
    c = jnp.sum(points * w[:, None], 0) / wsum
    A = (points - c) * w[:, None]
    evals, evecs = _la.eigh3(_la.gram(A))
    s = jnp.sqrt(jnp.maximum(evals[::-1], 0.0))
    return c, s, evecs[:, ::-1].T


def geometry_class(points: Float[Array, "n 3"], w: Float[Array, " n"],
                   planar_tol: float = PLANAR_TOL) -> Int[Array, ""]:
    """0: general (non-coplanar), 1: planar, 2: collinear or fewer than 3 distinct points."""
    _, s, _ = _point_cloud_shape(points, w)
    s1 = jnp.maximum(s[0], 1e-300)
    collinear = s[1] / s1 < COLLINEAR_TOL
    planar = s[2] / s1 < planar_tol
    return jnp.where(collinear, 2, jnp.where(planar, 1, 0))


def _pose_from_P_normalised(P):
    """OpenCV pose from a DLT in *normalised* image coordinates: ``P ~ [R | t]``."""
    P = P * jnp.where(_la.det3(P[:, :3]) < 0, -1.0, 1.0)
    R, scale = _la.polar3(P[:, :3])
    return R, P[:, 3] / scale


def _pose_from_homography(H, c, Vt):
    """OpenCV pose of a plane (basis rows ``Vt``, origin ``c``) from ``x_norm ~ H (a, b, 1)``."""
    h1, h2, h3 = H[:, 0], H[:, 1], H[:, 2]
    lam = 0.5 * (jnp.linalg.norm(h1) + jnp.linalg.norm(h2))
    lam = lam * jnp.where(h3[2] < 0, -1.0, 1.0)  # plane origin in front of the camera
    r1, r2 = h1 / lam, h2 / lam
    Rp, _ = _la.polar3(jnp.stack([r1, r2, jnp.cross(r1, r2)], -1))
    tp = h3 / lam
    e1, e2 = Vt[0], Vt[1]
    B = jnp.stack([e1, e2, jnp.cross(e1, e2)], 0)  # rows: plane axes in object coordinates
    R = Rp @ B
    t = tp - R @ c
    return R, t


def initial_pose_kernel(dist, K, points, uv, w, planar_tol=PLANAR_TOL, distorted=True,
                        method="normal", geometry=None, branches="both"):
    """One frame: ``(R, t, status, planar)`` from the visible points, interior orientation known.

    ``uv`` pixels, ``w`` 0/1 visibility.  ``distorted=False`` skips the undistortion (a camera
    without distortion); ``method`` is the DLT solve (see :func:`dlt_matrix`).  ``geometry``
    (0 general, 1 planar, 2 degenerate), when known beforehand, skips its computation, and
    ``branches`` (``"general"``, ``"planar"`` or ``"both"``) which initialisations are built:
    under ``vmap`` both branches cost time, so a caller that knows no frame is planar asks for
    ``"general"`` only.  Written for ``vmap`` over frames; never raises.
    """
    n_vis = jnp.sum(w)
    finite = jnp.all(jnp.isfinite(points)) & jnp.all(jnp.isfinite(jnp.where(w[:, None] > 0,
                                                                             uv, 0.0)))
    uv = jnp.where(w[:, None] > 0, uv, 0.0)
    points = jnp.where(jnp.isfinite(points), points, 0.0)
    xn = jnp.stack([(uv[:, 0] - K[0, 2]) / K[0, 0], (uv[:, 1] - K[1, 2]) / K[1, 1]], -1)
    if distorted:
        xn = undistort(dist, xn)
    if geometry is None or branches != "general":
        c, s, Vt = _point_cloud_shape(points, w)
        s1 = jnp.maximum(s[0], 1e-300)
        geo_here = jnp.where(s[1] / s1 < COLLINEAR_TOL, 2,
                             jnp.where(s[2] / s1 < planar_tol, 1, 0))
    geo = geo_here if geometry is None else geometry

    dummy = (jnp.eye(3, dtype=xn.dtype), jnp.array([0.0, 0.0, 1.0], xn.dtype))
    P = None
    if branches in ("general", "both"):
        # General case: DLT on undistorted normalised coordinates (interior orientation known).
        P = dlt_matrix(points, xn, w, method)
        R_g, t_g = _pose_from_P_normalised(P)
    else:
        R_g, t_g = dummy
    if branches in ("planar", "both"):
        # Planar case: homography from plane coordinates.
        ab = jnp.stack([(points - c) @ Vt[0], (points - c) @ Vt[1]], -1)
        if method == "svd" and P is not None:
            # Order the two batched SVDs (a data dependency): concurrent LAPACK kernels can
            # deadlock in jaxlib 0.10 (see jaxresect._numerics.linalg).
            ab = ab + 0.0 * P[0, 0]
        R_p, t_p = _pose_from_homography(homography(ab, xn, w, method), c, Vt)
    else:
        R_p, t_p = dummy

    planar = geo == 1
    R = jnp.where(planar, R_p, R_g)
    t = jnp.where(planar, t_p, t_g)
    need = jnp.where(planar, 4, 6)
    depth = (points @ R.T + t)[:, 2]
    in_front = jnp.sum(jnp.where(w > 0, depth > 0, False)) >= 0.5 * n_vis
    status = jnp.where(
        ~finite, Status.NONFINITE_INPUT,
        jnp.where(n_vis < jnp.where(geo == 2, 6, need), Status.TOO_FEW_POINTS,
                  jnp.where(geo == 2, Status.DEGENERATE_GEOMETRY,
                            jnp.where(~(jnp.all(jnp.isfinite(R)) & jnp.all(jnp.isfinite(t))),
                                      Status.DEGENERATE_GEOMETRY,
                                      jnp.where(in_front, Status.OK, Status.BEHIND_CAMERA)))))
    ok = jnp.all(jnp.isfinite(R)) & jnp.all(jnp.isfinite(t))
    R = jnp.where(ok, R, jnp.eye(3))
    t = jnp.where(ok, t, jnp.array([0.0, 0.0, 1.0]))
    return R, t, status.astype(jnp.int32), planar


@_compile.filter_jit
def _initial_pose_batch(dist, K, points, uv, w, planar_tol, distorted, method):
    R, t, status, planar = jax.vmap(initial_pose_kernel,
                                    in_axes=(None, None, 0, 0, 0, None, None, None))(
        dist, K, points, uv, w, planar_tol, distorted, method)
    return so3_log(R), t, status, planar


@_compile.filter_jit
def _dlt_batch(points, uv, w):
    def one(X, x, wi):
        P = dlt_matrix(X, x, wi)
        K, R, C = decompose_projection(P)
        return P, K, R, C, geometry_class(X, wi)

    return jax.vmap(one)(points, uv, w)


# ----------------------------------------------------------------------------- public functions
class DLTResult(eqx.Module):
    """The DLT of one or more frames (leading axis = frames when batched).

    Attributes:
        P: ``(..., 3, 4)`` projection matrices in pixels, ``||P|| = 1``.
        L: ``(..., 11)`` DLT coefficients ``L1..L11``.
        K: ``(..., 3, 3)`` interior orientation from the decomposition (``K[0, 1]`` = skew).
        R: ``(..., 3, 3)`` OpenCV rotation (object -> camera).
        X0: ``(..., 3)`` projection centre in object coordinates.
        opk: ``(..., 3)`` omega, phi, kappa (radians) of ``M = diag(1, -1, -1) @ R``.
        rvec, tvec: ``(..., 3)`` the exterior orientation in OpenCV form.
        status: ``(...,)`` :class:`~jaxresect.status.Status` codes.
    """

    P: Array
    L: Array
    K: Array
    R: Array
    X0: Array
    opk: Array
    rvec: Array
    tvec: Array
    status: Array

    def interior(self, camera: Camera | None = None):
        """``(f, x0, y0)`` in the seeds' convention, relative to ``camera``'s principal point
        (or to the pixel origin when no camera is given)."""
        cx = 0.0 if camera is None else camera.cx
        cy = 0.0 if camera is None else camera.cy
        return self.K[..., 0, 0], self.K[..., 0, 2] - cx, -(self.K[..., 1, 2] - cy)


def _masks(object_points, image_points, visible):
    """Validate and broadcast inputs to ``(F, n, 3)``, ``(F, n, 2)`` and a 0/1 weight ``(F, n)``."""
    X = as_float_array("object_points", object_points, ndim=(2, 3), last=3)
    x = as_float_array("image_points", image_points, ndim=(2, 3), last=2, allow_nan=True)
    single = x.ndim == 2
    if single:
        x = x[None]
    F, n = x.shape[:2]
    if X.ndim == 2:
        X = np.broadcast_to(X, (F,) + X.shape)
    if X.shape[:2] != (F, n):
        raise ValueError(f"argument 'object_points': shape {X.shape} does not match "
                         f"image_points {x.shape} (expected ({n}, 3) or ({F}, {n}, 3))")
    vis = np.isfinite(x).all(-1)
    if visible is not None:
        v = np.asarray(visible)
        if v.dtype != bool:
            raise ValueError("argument 'visible': expected a boolean array")
        if single and v.ndim == 1:
            v = v[None]
        if v.shape != (F, n):
            raise ValueError(f"argument 'visible': expected shape {(F, n)}, got {v.shape}")
        vis = vis & v
    x = np.where(vis[..., None], x, 0.0)
    return X, x, vis.astype(np.float64), single


def solve_dlt(object_points, image_points, visible=None) -> DLTResult:
    """The 11-parameter DLT of one frame (``(n, 3)``, ``(n, 2)``) or of many (``(F, n, 2)``).

    Needs >= 6 visible non-coplanar points per frame.  In single-frame use a degenerate input
    raises ``ValueError``; batched, each frame carries its own status code.
    """
    X, x, w, single = _masks(object_points, image_points, visible)
    P, K, R, C, geo = _dlt_batch(jnp.asarray(X), jnp.asarray(x), jnp.asarray(w))
    n_vis = w.sum(-1)
    status = np.where(n_vis < 6, Status.TOO_FEW_POINTS,
                      np.where(np.asarray(geo) != 0, Status.DEGENERATE_GEOMETRY, Status.OK))
    finite = np.isfinite(np.asarray(P)).all((-1, -2))
    status = np.where(finite, status, Status.DEGENERATE_GEOMETRY).astype(np.int32)
    if single:
        s = int(status[0])
        if s == Status.TOO_FEW_POINTS:
            raise ValueError(
                f"solve_dlt: needs at least 6 visible control points, got {int(n_vis[0])}")
        if s == Status.DEGENERATE_GEOMETRY:
            kind = "collinear" if int(geo[0]) == 2 else "coplanar"
            raise ValueError(f"solve_dlt: the control points are {kind}; the 11-parameter DLT "
                             "needs non-coplanar points (use initial_pose for planar targets)")
    M = FLIP_YZ @ R
    res = DLTResult(P=P, L=jax.vmap(dlt_parameters)(P), K=K, R=R, X0=C, opk=matrix_to_opk(M),
                    rvec=so3_log(R), tvec=-jnp.einsum("fij,fj->fi", R, C),
                    status=jnp.asarray(status))
    if single:
        res = jax.tree_util.tree_map(lambda a: a[0], res)
    return res


def initial_pose(camera: Camera, object_points, image_points, visible=None,
                 planar_tol: float = PLANAR_TOL, method: str = "normal"):
    """Initial exterior orientation with the camera's interior orientation known.

    Image points are undistorted with ``camera`` and normalised; non-coplanar frames use the
    DLT (its 3x3 part projected onto SO(3)), coplanar ones a plane homography.  ``method``:
    ``"svd"`` or ``"normal"`` (see :func:`dlt_matrix`).

    Returns:
        ``(rvec, tvec, status, planar)``, each with a leading frame axis when batched.
    """
    X, x, w, single = _masks(object_points, image_points, visible)
    rvec, tvec, status, planar = _initial_pose_batch(camera.dist, camera.K, jnp.asarray(X),
                                                     jnp.asarray(x), jnp.asarray(w),
                                                     float(planar_tol), camera.has_distortion,
                                                     method)
    if single:
        s = int(status[0])
        if s != Status.OK:
            raise ValueError(f"initial_pose: {Status(s).message}")
        return rvec[0], tvec[0], status[0], planar[0]
    return rvec, tvec, status, planar

