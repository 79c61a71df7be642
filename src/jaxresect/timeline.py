"""Several cameras' frames on one clock: camera 0's.

Each camera keeps its own frame times (its container's time stamps, ``--times``, or ``k /
fps``); a constant offset per camera (seconds, camera 0's is 0) turns them into camera 0's
time: camera ``i``'s frame at its own time ``tau`` was taken at ``tau + offsets[i]``.

Two ways to put them together, one per solve:

* :func:`merged`, for the smoother: every frame of every camera is a sample at its own time;
  frames of different cameras closer than ``tol`` of a frame interval are one sample (a
  synchronised rig's frames stay together, each sample holds every camera's targets).
* :func:`paired`, for the per-frame joint solve (no motion model between frames): each of
  camera 0's frames with every other camera's nearest frame in time, within half of that
  camera's frame interval; the time between the two is the pairing error
  (:attr:`Timeline.gap`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

__all__ = ["Timeline", "merged", "paired", "camera_times", "check_offsets"]


@dataclass(frozen=True, eq=False)
class Timeline:
    """Samples on camera 0's clock.

    Attributes:
        times: ``(S,)`` each sample's time (s, camera 0's clock), increasing.
        frames: ``(S, N)`` camera ``i``'s frame (row of its observations) in sample ``s``;
            -1 where it has none.
        gap: ``(S, N)`` that frame's time minus the sample's (s); NaN where none.
    """

    times: np.ndarray
    frames: np.ndarray
    gap: np.ndarray

    @property
    def samples(self) -> int:
        return int(self.times.shape[0])

    @property
    def cameras(self) -> int:
        return int(self.frames.shape[1])

    def pixels(self, image_points: Sequence) -> np.ndarray:
        """``(S, N, n, 2)``: each sample's pixels per camera (NaN where the camera has no frame
        in the sample), from one ``(F_i, n, 2)`` array per camera."""
        n = np.shape(image_points[0])[1]
        out = np.full((self.samples, self.cameras, n, 2), np.nan)
        for i, x in enumerate(image_points):
            rows = self.frames[:, i]
            have = rows >= 0
            out[have, i] = np.asarray(x, float)[rows[have]]
        return out

    def pairing_error(self) -> np.ndarray:
        """``(N,)`` the largest ``|gap|`` of each camera's paired frames (s; NaN where a
        camera has none)."""
        g = np.abs(self.gap)
        have = np.isfinite(g)
        return np.array([float(g[have[:, i], i].max()) if have[:, i].any() else np.nan
                         for i in range(self.cameras)])


def camera_times(frames: Sequence[int], times=None, fps=None) -> list[np.ndarray]:
    """Each camera's frame times on its own clock: ``times[i]`` when given (one sequence per
    camera, increasing), else ``k / fps[i]`` for its ``frames[i]`` frames (``fps`` one rate
    for all or one per camera)."""
    N = len(frames)
    if times is not None:
        if len(times) != N:
            raise ValueError(f"argument 'times': {len(times)} sequences for {N} cameras (one "
                             f"per camera)")
        out = []
        for i, (t, F) in enumerate(zip(times, frames)):
            t = np.asarray(t, float)
            if t.shape != (F,):
                raise ValueError(f"argument 'times': camera {i} has {F} frames, got times of "
                                 f"shape {t.shape}")
            if not np.all(np.isfinite(t)):
                raise ValueError(f"argument 'times': camera {i} has a time that is not finite")
            if F > 1 and not np.all(np.diff(t) > 0):
                k = int(np.flatnonzero(np.diff(t) <= 0)[0]) + 1
                raise ValueError(f"argument 'times': camera {i}'s times must increase; frame "
                                 f"{k} at {t[k]:.9g} s follows {t[k - 1]:.9g} s")
            out.append(t)
        return out
    rates = np.broadcast_to(np.asarray(fps, float), (N,)) if np.ndim(fps) == 0 else \
        np.asarray(fps, float)
    if rates.shape != (N,):
        raise ValueError(f"argument 'fps': {rates.size} rates for {N} cameras (one for all, or "
                         f"one per camera)")
    for i, r in enumerate(rates):
        if not (np.isfinite(r) and r > 1e-3):
            raise ValueError(f"argument 'fps': camera {i}'s rate must be finite and above "
                             f"1e-3, got {r!r}")
    return [np.arange(F) / r for F, r in zip(frames, rates)]


def check_offsets(offsets, N: int) -> np.ndarray:
    """``(N,)`` offsets (s) from a sequence of ``N`` numbers, camera 0's being 0."""
    try:
        d = np.asarray(offsets, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise ValueError(f"argument 'offsets': expected {N} numbers (s) or 'estimate', got "
                         f"{offsets!r}") from None
    if d.shape != (N,):
        raise ValueError(f"argument 'offsets': expected {N} numbers (one per camera, s), got "
                         f"{d.size}")
    if not np.all(np.isfinite(d)):
        raise ValueError("argument 'offsets': every offset must be finite")
    if d[0] != 0:
        raise ValueError(f"argument 'offsets': camera 0 is the clock, its offset must be 0, "
                         f"got {d[0]!r}")
    return d


def _interval(times: Sequence[np.ndarray]) -> float:
    """The shortest median frame interval of the cameras (s; 1 when no camera has two
    frames)."""
    steps = [float(np.median(np.diff(t))) for t in times if len(t) > 1]
    return min(steps) if steps else 1.0


def merged(times: Sequence[np.ndarray], offsets, tol: float = 1e-3) -> Timeline:
    """Every camera's every frame a sample at its time on camera 0's clock; frames of
    different cameras within ``tol`` of the shortest frame interval share one sample (at
    their mean time)."""
    d = np.asarray(offsets, float)
    N = len(times)
    t_all = np.concatenate([np.asarray(t, float) + d[i] for i, t in enumerate(times)])
    cam = np.concatenate([np.full(len(t), i) for i, t in enumerate(times)])
    row = np.concatenate([np.arange(len(t)) for t in times])
    order = np.lexsort((cam, t_all))
    eps = tol * _interval(times)
    groups: list[list[int]] = []
    for j in order:
        g = groups[-1] if groups else None
        if g is not None and t_all[j] - t_all[g[0]] <= eps and cam[j] not in cam[g]:
            g.append(j)
        else:
            groups.append([j])
    S = len(groups)
    st = np.array([t_all[g].mean() for g in groups])
    frames = np.full((S, N), -1, dtype=np.int64)
    gap = np.full((S, N), np.nan)
    for s, g in enumerate(groups):
        frames[s, cam[g]] = row[g]
        gap[s, cam[g]] = t_all[g] - st[s]
    return Timeline(times=st, frames=frames, gap=gap)


def paired(times: Sequence[np.ndarray], offsets) -> Timeline:
    """Camera 0's frames, each with every other camera's nearest frame in time (within half
    of that camera's median frame interval; none otherwise)."""
    d = np.asarray(offsets, float)
    t0 = np.asarray(times[0], float)
    N, S = len(times), len(t0)
    frames = np.full((S, N), -1, dtype=np.int64)
    gap = np.full((S, N), np.nan)
    frames[:, 0] = np.arange(S)
    gap[:, 0] = 0.0
    for i in range(1, N):
        ti = np.asarray(times[i], float) + d[i]
        if len(ti) == 0:
            continue
        half = 0.5 * (float(np.median(np.diff(ti))) if len(ti) > 1 else np.inf)
        k = np.searchsorted(ti, t0)
        lo, hi = np.clip(k - 1, 0, len(ti) - 1), np.clip(k, 0, len(ti) - 1)
        k = np.where(np.abs(ti[lo] - t0) <= np.abs(ti[hi] - t0), lo, hi)
        g = ti[k] - t0
        ok = np.abs(g) <= half * (1 + 1e-9)
        # a frame serves one of camera 0's frames at most: the nearest
        for kk in np.unique(k[ok]):
            rows = np.flatnonzero(ok & (k == kk))
            if rows.size > 1:
                ok[rows[np.argsort(np.abs(g[rows]))[1:]]] = False
        frames[ok, i] = k[ok]
        gap[ok, i] = g[ok]
    return Timeline(times=t0.copy(), frames=frames, gap=gap)
