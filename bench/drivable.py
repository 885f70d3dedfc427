"""Drivable-area rasters and point lookup (global frame, metres)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bench.typing import NDArrayBool, NDArrayFloat


@dataclass(frozen=True)
class DrivableRaster:
    """A binary drivable-area mask with its global->pixel transform.

    Attributes:
        mask: (H, W) uint8, 1 = drivable; indexed [row, col].
        city_to_pixel: (3, 3) homogeneous transform taking global (x, y) to (col, row).
        round_to_metre: round global points to whole metres before the transform, as the
            Argoverse 1 API and its DAC metric do.
    """

    mask: NDArrayFloat
    city_to_pixel: NDArrayFloat
    round_to_metre: bool = False

    def contains(self, points_xy: NDArrayFloat) -> NDArrayBool:
        """(...,) whether each (..., 2) global point is drivable; outside the raster is not."""
        pts = np.asarray(points_xy, dtype=np.float64)
        if self.round_to_metre:
            pts = np.round(pts)
        homo = pts @ self.city_to_pixel[:2, :2].T + self.city_to_pixel[:2, 2]
        col = np.floor(homo[..., 0]).astype(np.int64)
        row = np.floor(homo[..., 1]).astype(np.int64)
        h, w = self.mask.shape
        inside = (col >= 0) & (col < w) & (row >= 0) & (row < h)
        out = np.zeros(pts.shape[:-1], dtype=bool)
        out[inside] = self.mask[row[inside], col[inside]] > 0
        return out


def densify(trajectories_xy: NDArrayFloat, max_spacing_m: float) -> NDArrayFloat:
    """(..., T', 2) trajectories linearly resampled so no two consecutive points are further
    apart than `max_spacing_m` (the same number of inserted points on every segment)."""
    traj = np.asarray(trajectories_xy, dtype=np.float64)
    seg = np.diff(traj, axis=-2)
    longest = float(np.max(np.hypot(seg[..., 0], seg[..., 1]), initial=0.0))
    n = max(1, int(np.ceil(longest / max_spacing_m)))
    frac = np.arange(n, dtype=np.float64) / n
    start = traj[..., :-1, None, :]
    inner = start + seg[..., :, None, :] * frac[:, None]
    inner = inner.reshape(*traj.shape[:-2], -1, 2)
    return np.concatenate([inner, traj[..., -1:, :]], axis=-2)
