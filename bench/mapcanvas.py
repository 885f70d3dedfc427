"""A city's static map layers rendered once, as a tiled label image, and cropped per sample.

The canvas holds one uint8 label per pixel, north-up (row = +y), on a grid aligned to
multiples of the resolution in global metres; pixel (row, col) is centred at global
(x0 + col * res, y0 + row * res). Labels: 0 nothing, 1 drivable area, 2 pedestrian
crossing, and `LANE_LABEL0 + b` for a lane centreline whose direction falls in yaw bin b.
A sample's raster is one nearest-neighbour affine warp of the labels, then a colour lookup
that depends on the agent's yaw (lane hue = yaw difference), so nothing is redrawn per
sample. Tiles are rendered on first use and kept (least recently used first out).
"""

from __future__ import annotations

from collections import OrderedDict
from typing import Final

import numpy as np

from bench.drivable import paint_polygons
from bench.schema import MapGeometry
from bench.typing import NDArrayAny, NDArrayFloat

LABEL_DRIVABLE: Final = 1
LABEL_CROSSING: Final = 2
LANE_LABEL0: Final = 8
LANE_BINS: Final = 256 - LANE_LABEL0  # 248 direction bins, 1.45 degrees each


def lane_bin_yaws() -> NDArrayFloat:
    """(LANE_BINS,) the yaw at the centre of each lane-direction bin, radians in [-pi, pi)."""
    return np.asarray(-np.pi + (np.arange(LANE_BINS) + 0.5) * (2 * np.pi / LANE_BINS), dtype=np.float64)


def _bboxes(rings: tuple[NDArrayFloat, ...]) -> NDArrayFloat:
    if not rings:
        return np.zeros((0, 4))
    return np.array([[r[:, 0].min(), r[:, 1].min(), r[:, 0].max(), r[:, 1].max()] for r in rings])


class MapCanvas:
    """Tiled label image of one map (see the module docstring).

    Args:
        geometry: the map, global frame, metres.
        resolution_m: metres per pixel.
        lane_thickness_px: centreline line width, pixels.
        tile_px: tile side, pixels.
        max_tiles: tiles kept in memory (uint8, tile_px^2 bytes each).
    """

    def __init__(
        self,
        geometry: MapGeometry,
        resolution_m: float,
        *,
        lane_thickness_px: int = 2,
        tile_px: int = 512,
        max_tiles: int = 256,
    ) -> None:
        self.resolution_m = float(resolution_m)
        self.lane_thickness_px = int(lane_thickness_px)
        self.tile_px = int(tile_px)
        self.max_tiles = int(max_tiles)
        self.geometry = geometry
        self._tiles: OrderedDict[tuple[int, int], NDArrayAny] = OrderedDict()
        res = self.resolution_m
        self._shells_px = tuple(a / res for a in geometry.drivable_areas)
        self._holes_px = tuple(tuple(h / res for h in geometry.holes_of(i)) for i in range(len(geometry.drivable_areas)))
        self._shell_boxes = _bboxes(self._shells_px)
        self._crossings_px = tuple(c / res for c in geometry.crossings)
        self._crossing_boxes = _bboxes(self._crossings_px)
        segments = [np.stack([lane[:-1], lane[1:]], axis=1) for lane in geometry.lane_centerlines if len(lane) >= 2]
        seg = np.concatenate(segments) / res if segments else np.zeros((0, 2, 2))
        d = seg[:, 1] - seg[:, 0]
        keep = np.hypot(d[:, 0], d[:, 1]) > 0
        self._segments_px = seg[keep]
        yaw = np.arctan2(d[keep, 1], d[keep, 0])
        self._segment_bins = np.clip(((yaw + np.pi) / (2 * np.pi) * LANE_BINS).astype(np.int64), 0, LANE_BINS - 1)
        pad = self.lane_thickness_px
        self._segment_boxes = np.concatenate([self._segments_px.min(1) - pad, self._segments_px.max(1) + pad], axis=1)

    @property
    def tiles_rendered(self) -> int:
        """Tiles currently held."""
        return len(self._tiles)

    def _tile(self, ti: int, tj: int) -> NDArrayAny:
        key = (ti, tj)
        if key in self._tiles:
            self._tiles.move_to_end(key)
            return self._tiles[key]
        tile = self._render_tile(ti, tj)
        self._tiles[key] = tile
        if len(self._tiles) > self.max_tiles:
            self._tiles.popitem(last=False)
        return tile

    def _render_tile(self, ti: int, tj: int) -> NDArrayAny:
        import cv2

        t = self.tile_px
        x0, y0 = ti * t, tj * t  # global pixel coordinates of the tile's (0, 0) pixel centre
        tile = np.zeros((t, t), np.uint8)
        offset = np.array([x0, y0], dtype=np.float64)

        def hits(boxes: NDArrayFloat) -> NDArrayAny:
            return np.flatnonzero((boxes[:, 2] >= x0 - 1) & (boxes[:, 0] <= x0 + t) & (boxes[:, 3] >= y0 - 1) & (boxes[:, 1] <= y0 + t))

        shells = hits(self._shell_boxes)
        paint_polygons(tile, [self._shells_px[i] - offset for i in shells],
                       [[h - offset for h in self._holes_px[i]] for i in shells], LABEL_DRIVABLE)
        crossings = hits(self._crossing_boxes)
        paint_polygons(tile, [self._crossings_px[i] - offset for i in crossings], [], LABEL_CROSSING)
        segs = hits(self._segment_boxes)
        if segs.size:
            scale = 16.0  # 4 fractional bits, as in paint_polygons
            pts = np.round((self._segments_px[segs] - offset) * scale).astype(np.int32)
            bins = self._segment_bins[segs]
            for b in np.unique(bins):
                cv2.polylines(tile, list(pts[bins == b]), False, (int(LANE_LABEL0 + b),), thickness=self.lane_thickness_px,
                              lineType=cv2.LINE_8, shift=4)
        return tile

    def region(self, col0: int, row0: int, width: int, height: int) -> NDArrayAny:
        """(height, width) labels of the global pixel block starting at (col0, row0), where
        global pixel (c, r) is centred at (c * res, r * res) metres."""
        t = self.tile_px
        out = np.zeros((height, width), np.uint8)
        for tj in range(row0 // t, (row0 + height - 1) // t + 1):
            for ti in range(col0 // t, (col0 + width - 1) // t + 1):
                tile = self._tile(ti, tj)
                r_lo, r_hi = max(row0, tj * t), min(row0 + height, (tj + 1) * t)
                c_lo, c_hi = max(col0, ti * t), min(col0 + width, (ti + 1) * t)
                out[r_lo - row0 : r_hi - row0, c_lo - col0 : c_hi - col0] = tile[r_lo - tj * t : r_hi - tj * t, c_lo - ti * t : c_hi - ti * t]
        return out
