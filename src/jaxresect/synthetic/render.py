"""Rendering a scene to a video frame with OpenCV: anti-aliased and sub-pixel exact.

Pixel convention (docs/conventions.md): pixel ``(row i, column j)`` is the unit square centred on
``(x, y) = (j, i)``, so the image spans ``[-0.5, w - 0.5] x [-0.5, h - 0.5]``.

* **Targets** are drawn from their *true* projected outline: a dense polygon of the 3D circle's
  boundary (and of its square plate) projected through :meth:`Camera.project` (distortion
  included).  Each pixel's value is the exact fraction of it the polygon covers, up to a
  ``supersample x supersample`` sampling of the pixel (``cv2.fillPoly`` on a canvas ``s`` times
  finer, whose sample ``k`` sits at ``(k + 0.5) / s - 0.5`` pixels, then an exact box average by
  ``cv2.resize(..., INTER_AREA)``).  The centroid of the coverage so drawn agrees with the
  polygon's area centroid to ~2e-3 px at ``s = 16``.
* **Faces** are textured by inverse mapping: every pixel centre is undistorted once
  (:meth:`Camera.undistort_points`, cached per scene), mapped through the face plane's
  homography to texture coordinates and sampled bilinearly (``cv2.remap``); the face outline is
  anti-aliased with ``cv2.fillPoly(..., LINE_AA)``.
* **Motion blur** averages the targets and passing objects over ``subframes`` poses spread
  over the exposure; faces and background are drawn at mid-exposure (the target plates cover
  what is near a target).
* **Rolling shutter** (``readout > 0``): row ``r`` is exposed ``readout * r / height`` seconds
  after row 0 (the frame's time).  The targets are drawn at a ladder of row times (every
  ``rs_rows`` rows) and each row blends the two ladder steps around it linearly, so a target is
  sheared as the rows see it; faces, background and passing objects are drawn at the time of
  the middle row.
* **Sync LED** (``led = (x, y, r)``): a disc whose every row integrates the LED's on/off state
  (toggled at ``led_switches`` seconds, off before the first) over that row's exposure window
  (``exposure`` of the frame interval, or an instant without motion blur).
* Then: a slow lighting change (global gain and a moving horizontal gradient), optical defocus
  (Gaussian PSF), sensor noise (read noise plus shot noise), rounding to 8 bits.  JPEG (MJPG)
  compression is the video writer's.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from .._rows import row_delay
from .._runtime import compile as _compile
from .geometry import SceneGeometry, rotation
from .scene import Scene
from .textures import smooth_noise

__all__ = ["RenderOptions", "Renderer", "led_on_fraction"]


@dataclass(frozen=True)
class RenderOptions:
    """How a frame is degraded on its way to the video file.

    Attributes
    ----------
    noise : read noise, standard deviation in 8-bit levels (DN).
    shot_noise : shot-noise variance per DN of signal (``var = noise^2 + shot_noise * I``).
    defocus : standard deviation of the Gaussian optical blur, pixels (0: off).
    exposure : fraction of the frame interval the shutter is open; > 0 turns on motion blur.
    subframes : poses averaged over the exposure when ``exposure > 0``.
    jpeg_quality : MJPG quality of the written video, 1..100.
    lighting : amplitude of the slow lighting change (relative gain, 0: constant).
    lighting_period : period of the lighting change, seconds.
    occlusion_rate : fraction of frames with a target hidden by a passing object (0: none).
    occlusion_frames : frames each passing object hides its target for.
    supersample : sub-samples per pixel and axis for the targets' coverage.
    water : animate the water (ripples drifting) in the ``"shore"`` background.
    readout : rolling-shutter readout time, seconds from the top row to the bottom (0: global;
        negative: from the bottom row to the top).
    rs_rows : rows between the steps of the rolling-shutter ladder of target poses.
    led : ``(x, y, radius)`` pixels of a sync LED (``None``: none).
    led_switches : times (s) at which the LED toggles; it is off before the first.
    led_levels : the LED's (off, on) level, 8-bit.
    """

    noise: float = 2.0
    shot_noise: float = 0.03
    defocus: float = 0.5
    exposure: float = 0.0
    subframes: int = 3
    jpeg_quality: int = 90
    lighting: float = 0.12
    lighting_period: float = 7.0
    occlusion_rate: float = 0.01
    occlusion_frames: int = 3
    supersample: int = 16
    water: bool = True
    readout: float = 0.0
    rs_rows: int = 48
    led: tuple | None = None
    led_switches: tuple = ()
    led_levels: tuple = (40.0, 250.0)

    def __post_init__(self):
        if not (np.isfinite(self.readout) and abs(self.readout) < 1):
            raise ValueError(f"argument 'readout': seconds in (-1, 1) (negative: rows read "
                             f"bottom to top), got {self.readout!r}")
        if int(self.rs_rows) < 1:
            raise ValueError("argument 'rs_rows': must be at least 1")
        if self.led is not None and (len(self.led) != 3 or not self.led[2] > 0):
            raise ValueError(f"argument 'led': (x, y, radius) pixels, got {self.led!r}")
        if list(self.led_switches) != sorted(self.led_switches):
            raise ValueError("argument 'led_switches': times must increase")
        for name in ("noise", "shot_noise", "defocus", "exposure", "lighting",
                     "occlusion_rate"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f"argument {name!r}: must be a non-negative number, got {v!r}")
        if self.occlusion_rate > 1:
            raise ValueError(f"argument 'occlusion_rate': a fraction of the frames in [0, 1], "
                             f"got {self.occlusion_rate}")
        if self.exposure > 1:
            raise ValueError(f"argument 'exposure': a fraction of the frame interval in [0, 1], "
                             f"got {self.exposure}")
        if not 1 <= int(self.jpeg_quality) <= 100:
            raise ValueError(f"argument 'jpeg_quality': 1..100, got {self.jpeg_quality}")
        if int(self.subframes) < 1 or int(self.supersample) < 1:
            raise ValueError("arguments 'subframes' and 'supersample' must be at least 1")
        if self.lighting_period <= 0:
            raise ValueError("argument 'lighting_period': must be positive (seconds)")
        if int(self.occlusion_frames) < 1:
            raise ValueError("argument 'occlusion_frames': must be at least 1")

    @property
    def n_sub(self) -> int:
        """Poses per frame: ``subframes`` with motion blur, else 1."""
        return int(self.subframes) if self.exposure > 0 else 1


def led_on_fraction(a, b, switches) -> np.ndarray:
    """Fraction of each window ``[a, b]`` (arrays, seconds) during which an LED toggled at
    ``switches`` (increasing; off before the first) is on; the state at ``a`` for ``a == b``."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    sw = np.asarray(switches, float)

    def on_time(t):  # integral of the on state from -inf to t
        starts = sw[0::2]
        ends = np.r_[sw[1::2], np.full(len(starts) - len(sw[1::2]), np.inf)]
        return np.sum(np.clip(t[..., None] - starts, 0, None)
                      - np.clip(t[..., None] - ends, 0, None), -1) if sw.size else 0 * t

    span = b - a
    state = (np.searchsorted(sw, a, side="right") % 2).astype(float)
    return np.where(span > 0, (on_time(b) - on_time(a)) / np.where(span > 0, span, 1), state)


@_compile.jit
def _undistort(camera, uv):
    return camera.undistort_points(uv)


def _pixel_rays(camera) -> np.ndarray:
    """Undistorted normalised coordinates ``(h, w, 2)`` float32 of every pixel centre."""
    w, h = camera.width, camera.height
    out = np.empty((h, w, 2), np.float32)
    xs = np.arange(w, dtype=float)
    rows = max(1, 200_000 // w)
    for y0 in range(0, h, rows):
        y1 = min(h, y0 + rows)
        yy, xx = np.meshgrid(np.arange(y0, y1, dtype=float), xs, indexing="ij")
        uv = np.stack([xx, yy], -1).reshape(-1, 2)
        if (y1 - y0) != rows:  # keep one compiled shape: pad the last block
            pad = rows * w - uv.shape[0]
            uv = np.concatenate([uv, np.repeat(uv[-1:], pad, 0)])
        xn = np.asarray(_undistort(camera, uv))[: (y1 - y0) * w]
        out[y0:y1] = xn.reshape(y1 - y0, w, 2)
    return out


def _periodic_noise(rng: np.random.Generator, n: int, scale: float) -> np.ndarray:
    """Unit-std Gaussian-filtered noise ``(n, n)`` float32 that tiles seamlessly (FFT filter)."""
    f = np.fft.fftfreq(n)
    k2 = f[:, None] ** 2 + f[None, :] ** 2
    spec = np.fft.fft2(rng.standard_normal((n, n))) * np.exp(-2 * (np.pi * scale) ** 2 * k2)
    out = np.real(np.fft.ifft2(spec))
    return (out / out.std()).astype(np.float32)


def _coverage(poly: np.ndarray, x0: int, y0: int, w: int, h: int, s: int) -> np.ndarray:
    """Fraction ``(h, w)`` float32 of each pixel of the box at ``(x0, y0)`` covered by the
    polygon ``poly (k, 2)`` (image pixels), sampled ``s x s`` per pixel."""
    q = ((poly - (x0, y0) + 0.5) * s - 0.5) * 16.0
    canvas = np.zeros((h * s, w * s), np.float32)
    cv2.fillPoly(canvas, [np.round(q).astype(np.int32)], 1.0, cv2.LINE_8, 4)
    if s == 1:
        return canvas
    return cv2.resize(canvas, (w, h), interpolation=cv2.INTER_AREA)


def _bbox(pts: np.ndarray, w: int, h: int, pad: int = 2):
    x0 = max(0, int(np.floor(pts[..., 0].min())) - pad)
    y0 = max(0, int(np.floor(pts[..., 1].min())) - pad)
    x1 = min(w, int(np.ceil(pts[..., 0].max())) + pad + 1)
    y1 = min(h, int(np.ceil(pts[..., 1].max())) + pad + 1)
    return x0, y0, x1, y1


class Renderer:
    """Renders frames of a :class:`~.scene.Scene` (float work, uint8 BGR out).

    Construction precomputes the per-pixel rays (one undistortion of every pixel centre), the
    background and the textures; :meth:`render` then costs tens of milliseconds per 1280x720
    frame.
    """

    AMBIENT = 0.6
    DIFFUSE = 0.45

    def __init__(self, scene: Scene, options: RenderOptions = RenderOptions(),
                 geometry: SceneGeometry | None = None):
        self.scene = scene
        self.options = options
        self.geometry = geometry or SceneGeometry(scene)
        cam = scene.camera
        self.size = (cam.width, cam.height)
        self.rays = _pixel_rays(cam)
        self._textures = [f.texture.astype(np.float32) for f in scene.faces]
        self._prefiltered: dict[tuple[int, int], np.ndarray] = {}
        self._build_background()
        lo, hi = (30.0, 225.0)
        self.plate_level, self.disc_level = (lo, hi) if scene.polarity == "light" else (hi, lo)

    # ------------------------------------------------------------------ background
    def _build_background(self):
        w, h = self.size
        sc = self.scene
        rng = np.random.default_rng([7, 1])
        if sc.background == "grey":
            yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
            r2 = ((xx - w / 2) ** 2 + (yy - h / 2) ** 2) / (w * w / 4 + h * h / 4)
            v = 125.0 * (1 - 0.15 * r2)
            self.background = np.repeat(v[..., None], 3, -1).astype(np.float32)
            self._water = None
            return
        R = rotation(sc.rvec)
        up = R[:, 2]  # structure z (up) in camera axes
        ray = np.concatenate([self.rays, np.ones((h, w, 1), np.float32)], -1)
        ray /= np.linalg.norm(ray, axis=-1, keepdims=True)
        elev = np.arcsin(np.clip(ray @ up.astype(np.float32), -1, 1))  # (h, w) rad
        az = np.arctan2(ray @ R[:, 0].astype(np.float32), ray @ R[:, 1].astype(np.float32))
        # sky: gradient from a pale horizon to a deeper zenith
        t = np.clip(elev / 0.6, 0, 1)[..., None]
        horizon = np.array([225, 215, 200], np.float32)
        zenith = np.array([205, 160, 110], np.float32)
        img = horizon * (1 - t) + zenith * t
        # distant shore: a tree line whose top varies with azimuth
        prof = smooth_noise(rng, 1, 4096, 40)[0]
        k = ((az / np.pi + 1) * 2047).astype(int).clip(0, 4095)
        top = 0.018 + 0.009 * prof[k]
        shore = (elev >= 0) & (elev < top)
        tree = np.array([55, 80, 60], np.float32) * (
            1 + 0.15 * smooth_noise(rng, h, w, 1.5))[..., None]
        img = np.where(shore[..., None], tree, img)
        # water plane z = 0: ground distance along each downward ray.  The frame is
        # ``static + gain * ripples(t)`` with the ripples a remapped periodic noise texture.
        water = elev < 0
        C = -R.T @ np.asarray(sc.tvec, float)
        height = max(float(C[2]), 0.5)
        dep = np.maximum(-elev, 1e-3)
        dist = height / np.tan(dep)
        dir_w = ray @ R.astype(np.float32)  # ray direction in structure axes (h, w, 3)
        hn = np.linalg.norm(dir_w[..., :2], axis=-1) + 1e-9
        X = C[0] + dist * dir_w[..., 0] / hn
        Y = C[1] + dist * dir_w[..., 1] / hn
        colour = np.array([95, 85, 55], np.float32)
        fresnel = (np.clip(1 - dep / 0.25, 0, 1) ** 3 * 0.5)[..., None]
        base = colour * (1 - fresnel) + horizon * fresnel
        amp = (0.35 * np.exp(-dist / 25.0))[..., None] * colour * (1 - fresnel)
        img = np.where(water[..., None], base, img)
        rows = np.flatnonzero(water.any(1))
        if rows.size:
            r0, r1 = int(rows[0]), int(rows[-1]) + 1
            self._water = {
                "rows": (r0, r1),
                "map": np.mod(np.stack([X[r0:r1] * 60.0, Y[r0:r1] * 20.0], -1),
                              512).astype(np.float32),
                "gain": np.where(water[r0:r1, :, None], amp[r0:r1], 0).astype(np.float32),
                "tex": _periodic_noise(rng, 512, 4.0),
            }
        else:
            self._water = None
        self.background = np.ascontiguousarray(img, dtype=np.float32)

    def _start_frame(self, t: float) -> np.ndarray:
        """A fresh float32 copy of the background with the water's ripples at time ``t``."""
        img = self.background.copy()
        wt = self._water
        if wt is None:
            return img
        r0, r1 = wt["rows"]
        off = np.array([0.35 * t * 60.0, 0.12 * t * 20.0] if self.options.water else [0, 0],
                       np.float32) % 512
        n = cv2.remap(wt["tex"], wt["map"] + off, None, cv2.INTER_LINEAR,
                      borderMode=cv2.BORDER_WRAP)
        img[r0:r1] += wt["gain"] * n[..., None]
        return img

    # ------------------------------------------------------------------ faces
    def _texture(self, k: int, minify: float) -> np.ndarray:
        """Face ``k``'s texture prefiltered for ``minify`` texels per pixel: a Gaussian of half
        a pixel (``0.5 minify`` texels), standing in for each pixel's integration over its
        footprint (point-sampling a sharp texture would snap its edges to the pixel grid).
        Quarter-pixel steps of ``minify`` share a cached copy."""
        level = int(np.clip(np.round(minify * 4), 0, 64))
        if level < 2:
            return self._textures[k]
        key = (k, level)
        if key not in self._prefiltered:
            self._prefiltered[key] = cv2.GaussianBlur(self._textures[k], (0, 0), 0.5 * level / 4)
        return self._prefiltered[key]

    def _shade(self, normal_world: np.ndarray) -> float:
        sun = np.asarray(self.scene.sun, float)
        sun = sun / np.linalg.norm(sun)
        return self.AMBIENT + self.DIFFUSE * max(0.0, float(normal_world @ sun))

    def _draw_face(self, img: np.ndarray, k: int, rvec: np.ndarray, R: np.ndarray,
                   t: np.ndarray, shade: float):
        f = self.scene.faces[k]
        w, h = self.size
        uv = self.geometry.project(self.geometry.face3d[k], rvec, t)
        x0, y0, x1, y1 = _bbox(uv, w, h, pad=1)
        if x1 <= x0 or y1 <= y0:
            return
        # normalised image point ~ H (a, b, 1); texel-centre coordinates = S (a, b, 1)
        H = np.column_stack([R @ f.u, R @ f.v, R @ f.origin + t])
        th, tw = f.texture.shape[:2]
        S = np.array([[tw, 0, -0.5], [0, th, -0.5], [0, 0, 1.0]])
        tmap = cv2.perspectiveTransform(self.rays[y0:y1, x0:x1], S @ np.linalg.inv(H))
        span = max(np.ptp(uv[:, 0]), 1.0), max(np.ptp(uv[:, 1]), 1.0)
        minify = max(tw / span[0], th / span[1]) if span[0] > 4 and span[1] > 4 else 1.0
        tex = self._texture(k, minify)
        col = cv2.remap(tex, tmap, None, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        mask = np.zeros((y1 - y0, x1 - x0), np.uint8)
        q = np.round((uv - (x0, y0)) * 16).astype(np.int32)
        cv2.fillPoly(mask, [q], 255, cv2.LINE_AA, 4)
        a = (mask.astype(np.float32) * (1 / 255.0))[..., None]
        patch = img[y0:y1, x0:x1]
        patch += a * (col * np.float32(shade) - patch)

    # ------------------------------------------------------------------ targets
    def _draw_targets(self, img: np.ndarray, js, projs: list[dict], shades: np.ndarray,
                      ladder=None):
        """``ladder = (rows (L,), [projs at each row time])`` for a rolling shutter."""
        w, h = self.size
        s = int(self.options.supersample)
        for j in js:
            if ladder is None:
                steps, rows = [projs], None
            else:
                rows, lprojs = ladder
                yc = float(projs[len(projs) // 2]["centre"][j, 1])
                lo = int(np.clip(np.searchsorted(rows, yc) - 2, 0, len(rows) - 1))
                hi = int(np.clip(np.searchsorted(rows, yc) + 2, 0, len(rows) - 1))
                steps, rows = lprojs[lo:hi + 1], rows[lo:hi + 1]
            allp = [p for st in steps for p in st]
            plates = np.stack([p["plate"][j] for p in allp])
            if projs[len(projs) // 2]["cos"][j] <= 0 or projs[len(projs) // 2]["depth"][j] <= 0:
                continue
            x0, y0, x1, y1 = _bbox(plates, w, h, pad=1)
            if x1 <= x0 or y1 <= y0:
                continue
            bw, bh = x1 - x0, y1 - y0
            if bw * bh > 400_000:  # absurdly close: skip rather than stall
                continue
            patch = img[y0:y1, x0:x1]
            bg = patch.copy()
            plate_col = np.float32(self.plate_level * shades[j])
            disc_col = np.float32(self.disc_level * shades[j])
            out = np.zeros_like(patch)
            if rows is None or len(rows) == 1:
                weights = [np.ones(bh, np.float32)]
            else:  # linear interpolation between the ladder's row times, row by row
                yy = np.arange(y0, y1, dtype=float)
                eye = np.eye(len(rows))
                weights = [np.interp(yy, rows, eye[i]).astype(np.float32)
                           for i in range(len(rows))]
            for st, wt in zip(steps, weights):
                if not wt.any():
                    continue
                acc = np.zeros_like(patch)
                for p in st:
                    ap = _coverage(p["plate"][j], x0, y0, bw, bh, max(1, s // 4))[..., None]
                    ad = _coverage(p["outline"][j], x0, y0, bw, bh, s)[..., None]
                    c = bg + ap * (plate_col - bg)
                    acc += c + ad * (disc_col - c)
                out += acc * (wt / len(st))[:, None, None]
            patch[...] = out

    def _draw_led(self, img: np.ndarray, time: float, interval: float):
        """The sync LED: each row integrates the on/off state over its exposure window."""
        opt = self.options
        x, y, r = (float(v) for v in opt.led)
        w, h = self.size
        x0, y0, x1, y1 = _bbox(np.array([[x - r, y - r], [x + r, y + r]]), w, h, pad=1)
        th = np.linspace(0, 2 * np.pi, 96, endpoint=False)
        a = _coverage(np.c_[x + r * np.cos(th), y + r * np.sin(th)], x0, y0, x1 - x0, y1 - y0,
                      8)
        rows = np.arange(y0, y1, dtype=float)
        t_row = time + row_delay(rows, h, opt.readout)
        e = opt.exposure * interval
        frac = led_on_fraction(t_row - e / 2, t_row + e / 2, opt.led_switches)
        off, on = opt.led_levels
        level = (off + frac * (on - off)).astype(np.float32)[:, None, None]
        patch = img[y0:y1, x0:x1]
        patch += a[..., None] * (level - patch)

    def _draw_occluders(self, img: np.ndarray, occluders, frames: np.ndarray):
        w, h = self.size
        for oc in occluders:
            live = [f for f in frames if oc.active(f)]
            if not live:
                continue
            pos = np.stack([oc.position(f) for f in live])
            r = oc.radius
            x0, y0, x1, y1 = _bbox(np.concatenate([pos - r, pos + r]), w, h, pad=1)
            if x1 <= x0 or y1 <= y0:
                continue
            th = np.linspace(0, 2 * np.pi, 64, endpoint=False)
            ring = np.c_[np.cos(th), np.sin(th)] * r
            a = np.zeros((y1 - y0, x1 - x0), np.float32)
            for p in pos:
                a += _coverage(ring + p, x0, y0, x1 - x0, y1 - y0, 4)
            a = (a / len(frames))[..., None]
            yy = np.arange(y0, y1, dtype=np.float32)[:, None, None]
            grad = 1.0 + 0.15 * (yy - pos[:, 1].mean()) / max(r, 1.0)
            col = np.asarray(oc.colour, np.float32) * grad
            patch = img[y0:y1, x0:x1]
            patch += a * (col - patch)

    # ------------------------------------------------------------------ frame
    def render(self, frame: int, time: float, poses, occluders=(), *,
               noise_seed: int = 0, ladder=None, interval: float | None = None) -> np.ndarray:
        """One frame, uint8 BGR ``(h, w, 3)``, before compression.

        Parameters
        ----------
        frame : frame index (for the occluders' schedule and the noise seed).
        time : seconds (lighting, water).
        poses : ``[(rvec, tvec), ...]`` the camera's object -> camera pose at each sub-frame of
            the exposure, in time order (one pose without motion blur); the middle one is the
            frame's pose.
        occluders : :class:`~.occlusion.Occluder` s.
        noise_seed : seed of the sensor noise (frame ``k`` uses ``[noise_seed, k]``).
        ladder : rolling shutter: ``(rows (L,), [poses at row time rows[l]] per l)``, the
            targets' poses (sub-frames as ``poses``) at a ladder of rows; ``poses`` are then
            the middle row's, used for faces and passing objects.
        interval : the nominal frame interval, seconds (the LED's exposure window).
        """
        opt = self.options
        sc = self.scene
        img = self._start_frame(time)
        mid = len(poses) // 2
        rv, tv = (np.asarray(v, float) for v in poses[mid])
        R = rotation(rv)
        R_ref = rotation(sc.rvec)
        R_rel = R_ref.T @ R
        projs = [self.geometry.project_targets(r, t) for r, t in poses]
        lad = None
        if ladder is not None:
            lad = (np.asarray(ladder[0], float),
                   [[self.geometry.project_targets(r, t) for r, t in ps] for ps in ladder[1]])
        t_shade = np.array([self._shade(R_rel @ n) for n in np.asarray(sc.normals).reshape(-1, 3)])
        facing = self.geometry.face_facing(rv, tv)
        C = self.geometry.camera_centre(rv, tv)
        order = sorted((k for k in range(len(sc.faces)) if facing[k] > 1e-3),
                       key=lambda k: -np.linalg.norm(C - (sc.faces[k].origin
                                                          + 0.5 * (sc.faces[k].u + sc.faces[k].v))))
        tf = np.asarray(sc.target_face)
        for k in order:
            self._draw_face(img, k, rv, R, tv, self._shade(R_rel @ sc.faces[k].normal))
            self._draw_targets(img, np.flatnonzero(tf == k), projs, t_shade, lad)
        self._draw_targets(img, np.flatnonzero(tf < 0), projs, t_shade, lad)
        if occluders:
            n = len(poses)
            sub = frame + (np.arange(n) - (n - 1) / 2) / max(n - 1, 1) * opt.exposure \
                if n > 1 else np.array([float(frame)])
            self._draw_occluders(img, occluders, np.atleast_1d(sub))
        w, h = self.size
        if opt.lighting > 0:
            g = 1 + opt.lighting * np.sin(2 * np.pi * time / opt.lighting_period + 0.7)
            x = np.linspace(-0.5, 0.5, w, dtype=np.float32)
            grad = 1 + 0.5 * opt.lighting * x * np.sin(
                2 * np.pi * time / (1.9 * opt.lighting_period))
            img *= (np.float32(g) * grad)[None, :, None]
        if opt.led is not None:
            self._draw_led(img, time, interval if interval else 1.0 / 30)
        if opt.defocus > 0:
            img = cv2.GaussianBlur(img, (0, 0), opt.defocus)
        np.maximum(img, 0, out=img)
        if opt.noise > 0 or opt.shot_noise > 0:
            sd = cv2.sqrt(img * np.float32(opt.shot_noise) + np.float32(opt.noise) ** 2)
            z = np.empty_like(img)
            cv2.setRNGSeed((int(noise_seed) * 1_000_003 + int(frame) * 7919 + 99) & 0x7FFFFFFF)
            cv2.randn(z, 0.0, 1.0)
            img += z * sd
            np.maximum(img, 0, out=img)
        return cv2.convertScaleAbs(img)  # rounds to nearest and saturates at 255

