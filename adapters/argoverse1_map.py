"""Argoverse 1.1 city maps as the dataset ships them (FORMATS.md 1.2-1.4).

Files per city (PIT = 10314, MIA = 10316) in `map_files/`:
`pruned_argoverse_{CITY}_{ID}_vector_map.xml` (lane centrelines, driving direction),
`{CITY}_{ID}_driveable_area_mat_2019_05_28.npy` (uint8 raster, 1 m/px, [row, col] = [y, x]) and
`{CITY}_{ID}_npyimage_to_city_se2_2019_05_28.npy` (3x3; despite its name it maps city to
image coordinates, as the Argoverse API applies it).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Final

import numpy as np

from bench.drivable import DrivableRaster
from bench.errors import DataFormatError, MissingMapError
from bench.schema import MapGeometry
from bench.typing import NDArrayAny, NDArrayFloat

CITY_IDS: Final = {"PIT": 10314, "MIA": 10316}
RASTER_DATE: Final = "2019_05_28"


def vector_map_path(map_dir: Path, city: str) -> Path:
    """The lane-graph XML of `city`."""
    return map_dir / f"pruned_argoverse_{city}_{CITY_IDS[city]}_vector_map.xml"


def drivable_raster_path(map_dir: Path, city: str) -> Path:
    """The drivable-area raster of `city`."""
    return map_dir / f"{city}_{CITY_IDS[city]}_driveable_area_mat_{RASTER_DATE}.npy"


def se2_path(map_dir: Path, city: str) -> Path:
    """The city-to-image SE(2) matrix of `city`'s rasters."""
    return map_dir / f"{city}_{CITY_IDS[city]}_npyimage_to_city_se2_{RASTER_DATE}.npy"


@dataclass(frozen=True)
class LaneSegment:
    """One lane of the vector map; centreline (N, 2) city metres in driving direction."""

    lane_id: int
    centerline: NDArrayFloat
    turn_direction: str
    is_intersection: bool
    predecessors: tuple[int, ...]
    successors: tuple[int, ...]


@dataclass(frozen=True)
class CityMap:
    """A loaded city: lanes, the drivable raster and the polygon form of the map."""

    city: str
    lanes: dict[int, LaneSegment]
    drivable: DrivableRaster
    geometry: MapGeometry


def _require(path: Path, city: str) -> Path:
    if not path.is_file():
        raise MissingMapError(f"map file for {city} is missing", dataset="argoverse1", path=path)
    return path


def _load_npy(path: Path, city: str) -> NDArrayAny:
    try:
        return np.asarray(np.load(_require(path, city), allow_pickle=False))
    except (ValueError, OSError, EOFError) as exc:
        raise DataFormatError(f"not a readable .npy array ({exc})", dataset="argoverse1", path=path) from None


def parse_vector_map(path: Path) -> dict[int, LaneSegment]:
    """Parse the OSM-like lane XML (nodes before the ways that use them)."""
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise DataFormatError(f"malformed vector-map XML ({exc})", dataset="argoverse1", path=path) from None
    nodes: dict[str, tuple[float, float]] = {}
    lanes: dict[int, LaneSegment] = {}
    try:
        for item in root:
            if item.tag == "node":
                nodes[item.attrib["id"]] = (float(item.attrib["x"]), float(item.attrib["y"]))
            elif item.tag == "way":
                tags = {t.attrib["k"]: t.attrib["v"] for t in item.findall("tag") if t.attrib["k"] not in ("predecessor", "successor")}
                lane_id = int(item.attrib["lane_id"])
                refs = [nd.attrib["ref"] for nd in item.findall("nd")]
                lanes[lane_id] = LaneSegment(
                    lane_id=lane_id,
                    centerline=np.array([nodes[r] for r in refs], dtype=np.float64).reshape(-1, 2),
                    turn_direction=tags["turn_direction"],
                    is_intersection=tags["is_intersection"] == "True",
                    predecessors=tuple(int(t.attrib["v"]) for t in item.findall("tag") if t.attrib["k"] == "predecessor"),
                    successors=tuple(int(t.attrib["v"]) for t in item.findall("tag") if t.attrib["k"] == "successor"),
                )
            else:
                raise DataFormatError(f"unknown XML element <{item.tag}>", dataset="argoverse1", path=path)
    except (KeyError, ValueError) as exc:
        raise DataFormatError(f"vector map has a bad or missing field ({exc})", dataset="argoverse1", path=path) from None
    return lanes


def _raster_polygons(drivable: DrivableRaster) -> tuple[NDArrayFloat, ...]:
    import cv2

    contours, _ = cv2.findContours(drivable.mask.astype(np.uint8), cv2.RETR_LIST, cv2.CHAIN_APPROX_SIMPLE)
    inv = np.linalg.inv(drivable.city_to_pixel)
    polys = []
    for c in contours:
        px = c[:, 0, :].astype(np.float64)
        if px.shape[0] >= 3:
            polys.append(px @ inv[:2, :2].T + inv[:2, 2])
    return tuple(polys)


@lru_cache(maxsize=4)
def load_city_map(map_dir: Path, city: str) -> CityMap:
    """Load one city's lanes and drivable raster (cached per process)."""
    if city not in CITY_IDS:
        raise DataFormatError(f"unknown city {city!r}; expected PIT or MIA", dataset="argoverse1", path=map_dir)
    lanes = parse_vector_map(_require(vector_map_path(map_dir, city), city))
    mask = _load_npy(drivable_raster_path(map_dir, city), city)
    se2 = _load_npy(se2_path(map_dir, city), city)
    if mask.ndim != 2 or se2.shape != (3, 3):
        raise DataFormatError(
            f"expected a 2-D raster and a 3x3 SE(2), got {mask.shape} and {se2.shape}", dataset="argoverse1", path=map_dir
        )
    drivable = DrivableRaster(mask=mask.astype(np.uint8), city_to_pixel=se2.astype(np.float64), round_to_metre=True)
    geometry = MapGeometry(
        drivable_areas=_raster_polygons(drivable),
        lane_centerlines=tuple(lane.centerline for _, lane in sorted(lanes.items())),
    )
    return CityMap(city=city, lanes=lanes, drivable=drivable, geometry=geometry)
