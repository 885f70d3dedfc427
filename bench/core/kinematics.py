"""Finite-difference kinematics for datasets that give positions only (SPEC 2.2, 2.4).

Positions are metres, headings radians, times seconds. A stride of `s` frames at `hz` is a
difference over s / hz seconds (0.5 s: frames 19 / 14 / 9 on Argoverse 1.1).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from bench.core.geometry import wrap_angle
from bench.core.typing import NDArrayBool, NDArrayFloat, NDArrayInt

MIN_HEADING_DISPLACEMENT_M = 0.5


def headings_from_positions(
    xy: NDArrayFloat, valid: NDArrayBool, stride_steps: int, min_displacement_m: float = MIN_HEADING_DISPLACEMENT_M
) -> NDArrayFloat:
    """(H,) heading of each frame from the displacement over `stride_steps` frames.

    Where that displacement is shorter than `min_displacement_m` (or a frame is missing),
    the longest earlier stride inside the window with enough displacement is used; where
    none exists, the heading of the previous frame (0 for the first frame).

    Args:
        xy: (H, 2) positions, oldest first.
        valid: (H,) which positions were observed.
        stride_steps: preferred stride in frames.
        min_displacement_m: minimum displacement that defines a heading.
    """
    n = xy.shape[0]
    out = np.zeros(n, dtype=np.float64)
    # Pairwise displacements between every earlier frame j and frame t (H is small).
    diff = xy[:, None, :] - xy[None, :, :]  # [t, j] = p_t - p_j
    dist = np.hypot(diff[..., 0], diff[..., 1])
    ok = valid[:, None] & valid[None, :] & (dist >= min_displacement_m)
    ok &= np.tril(np.ones((n, n), dtype=bool), k=-1)
    for t in range(n):
        j = t - stride_steps
        if j >= 0 and ok[t, j]:
            out[t] = np.arctan2(diff[t, j, 1], diff[t, j, 0])
            continue
        earlier = np.flatnonzero(ok[t, :t])
        if earlier.size:
            j = int(earlier[0])  # the longest stride
            out[t] = np.arctan2(diff[t, j, 1], diff[t, j, 0])
        else:
            out[t] = out[t - 1] if t > 0 else 0.0
    return out


# Relative half-width of the band around min_displacement_m ** 2 in which `_reaches` computes
# the hypot itself: far wider than the rounding error of dx * dx + dy * dy (2.3e-16 relative) or
# of a computed hypot (1 ulp), so outside it the squares decide as the hypot would.
_SQUARES_BAND = 1e-9


def _reaches(dx: NDArrayFloat, dy: NDArrayFloat, min_displacement_m: float) -> NDArrayBool:
    """`np.hypot(dx, dy) >= min_displacement_m`, elementwise and exactly that, from the squared
    distance: a computed hypot costs ~10 ns an element, the squares ~1 ns. Only where
    dx * dx + dy * dy lies within `_SQUARES_BAND` of the threshold's square, or is NaN, is the
    hypot computed (overflow to inf decides correctly; a threshold whose square could underflow
    or overflow takes the hypot everywhere)."""
    m = float(min_displacement_m)
    if not 1e-100 < m < 1e100:
        return np.asarray(np.hypot(dx, dy) >= m)
    with np.errstate(over="ignore", invalid="ignore"):  # inf and NaN decide as above
        d2 = dx * dx
        d2 += dy * dy
        ok = d2 >= m * m * (1.0 + _SQUARES_BAND)
        unsure = ~(ok | (d2 < m * m * (1.0 - _SQUARES_BAND)))
    if unsure.any():
        ok[unsure] = np.hypot(dx[unsure], dy[unsure]) >= m
    return ok


def _spans_less(x: NDArrayFloat, y: NDArrayFloat, valid: NDArrayBool, min_displacement_m: float) -> NDArrayBool:
    """(N,) whether no two observed positions of a track can be `min_displacement_m` apart: the
    diagonal of their bounding box is shorter, by a margin (`_SQUARES_BAND`) far wider than
    the rounding of any difference or hypot. Each difference of two of its positions is at most
    the box's side in each axis (rounding is monotonic), so the rule's hypot test fails on every
    pair of such a track (a parked one, say). A NaN position never rules a track out."""
    with np.errstate(invalid="ignore"):
        span_x = np.where(valid, x, -np.inf).max(axis=1) - np.where(valid, x, np.inf).min(axis=1)
        span_y = np.where(valid, y, -np.inf).max(axis=1) - np.where(valid, y, np.inf).min(axis=1)
        return np.asarray(np.hypot(span_x, span_y) < min_displacement_m * (1.0 - _SQUARES_BAND))


@functools.lru_cache(maxsize=32)
def _frame_pairs(n: int) -> tuple[NDArrayBool, NDArrayInt]:
    """((n, n) [t, j] = j < t, (n,) 0..n-1), read-only, for `n` frames."""
    earlier, frames = np.tri(n, n, -1, dtype=bool), np.arange(n)
    earlier.setflags(write=False)
    frames.setflags(write=False)
    return earlier, frames


def headings_from_positions_batch(
    xy: NDArrayFloat, valid: NDArrayBool, stride_steps: int, min_displacement_m: float = MIN_HEADING_DISPLACEMENT_M
) -> NDArrayFloat:
    """(N, H) headings of N tracks at once, each exactly as `headings_from_positions` gives
    it, vectorised over tracks and frames. The floats are the rule's: the same differences and
    arctan2, and its hypot test decided as it decides (`_reaches`).

    Pairs are formed only where the rule looks at them: first the preferred stride of every
    frame, then, for the observed frames it does not define, every earlier frame (the first
    that reaches is the longest stride). Parked and partly seen tracks need the second step on
    many frames, moving ones on few; either way it is far fewer pairs than all (N, H, H).

    Args:
        xy: (N, H, 2) positions, oldest first, metres.
        valid: (N, H) which positions were observed.
        stride_steps: preferred stride in frames.
        min_displacement_m: minimum displacement that defines a heading.
    """
    n_tracks, n = valid.shape
    if n_tracks == 0 or n == 0:
        return np.zeros((n_tracks, n), dtype=np.float64)
    x, y = np.ascontiguousarray(xy[..., 0]), np.ascontiguousarray(xy[..., 1])
    angle = np.zeros((n_tracks, n), dtype=np.float64)
    defined = np.zeros((n_tracks, n), dtype=bool)
    s = stride_steps
    if 0 < s < n:
        dx, dy = x[:, s:] - x[:, :-s], y[:, s:] - y[:, :-s]  # [k, t - s] = p_t - p_{t-s}
        preferred = _reaches(dx, dy, min_displacement_m)
        preferred &= valid[:, s:]
        preferred &= valid[:, :-s]
        angle[:, s:] = np.arctan2(dy, dx)
        defined[:, s:] = preferred
    # the observed frames the preferred stride leaves: the earliest frame j < t that reaches,
    # looked for only in tracks that span enough (`_spans_less` rules the others out exactly)
    need = valid & ~defined
    need[:, 0] = False
    need &= ~_spans_less(x, y, valid, min_displacement_m)[:, None]
    k, t = need.nonzero()
    if k.size:
        xk, yk = x[k], y[k]  # (K, H) rows of the tracks, gathered whole (faster than a fancy slice)
        rows = np.arange(k.size)
        # [i, j] = p_t - p_j of track k_i, for every j < H - 1 (those not before t are masked)
        dx = xk[rows, t, None] - xk[:, : n - 1]
        dy = yk[rows, t, None] - yk[:, : n - 1]
        ok = _reaches(dx, dy, min_displacement_m)
        ok &= valid[k, : n - 1]
        ok &= _frame_pairs(n)[0][t, : n - 1]
        found = ok.any(axis=1).nonzero()[0]
        j = ok[found].argmax(axis=1)
        angle[k[found], t[found]] = np.arctan2(dy[found, j], dx[found, j])
        defined[k[found], t[found]] = True
    # where no stride defines a heading, the previous frame's (0 before the first defined one)
    frames = _frame_pairs(n)[1]
    last = np.where(defined, frames, -1)
    np.maximum.accumulate(last, axis=1, out=last)
    held = np.take_along_axis(angle, np.maximum(last, 0), axis=1)
    return np.where(last >= 0, held, 0.0)


@dataclass(frozen=True)
class KinematicState:
    """Present speed (m/s), longitudinal acceleration (m/s^2) and yaw rate (rad/s)."""

    speed_mps: float
    accel_mps2: float
    yaw_rate_radps: float


def finite_difference_state(
    xy: NDArrayFloat, heading: NDArrayFloat, valid: NDArrayBool, hz: float, stride_steps: int
) -> KinematicState:
    """State at the last frame from differences over `stride_steps` frames; missing -> 0.

    speed_t = |p_t - p_{t-s}| / (s dt); accel = (speed_t - speed_{t-s}) / (s dt);
    yaw rate = wrap(h_t - h_{t-s}) / (s dt). A quantity whose frames are not observed is 0,
    as nuscenes-devkit's physics models treat NaN.
    """
    dt = stride_steps / hz
    t = xy.shape[0] - 1
    pts, seen = xy.tolist(), valid.tolist()  # Python floats: the same doubles, cheaper to index

    def speed_at(i: int) -> float:
        j = i - stride_steps
        if j < 0 or not (seen[i] and seen[j]):
            return math.nan
        return float(np.hypot(pts[i][0] - pts[j][0], pts[i][1] - pts[j][1])) / dt

    v_now, v_prev = speed_at(t), speed_at(t - stride_steps)
    accel = (v_now - v_prev) / dt
    j = t - stride_steps
    yaw_rate = float(wrap_angle(heading[t] - heading[j])) / dt if j >= 0 and seen[t] and seen[j] else math.nan
    return KinematicState(*(0.0 if math.isnan(v) else float(v) for v in (v_now, accel, yaw_rate)))


# An agent whose window (history + future) spans less than this is treated as stationary
# and not predicted, as the nuScenes challenge drops stationary vehicles.
MOVING_DISPLACEMENT_M = 2.0
