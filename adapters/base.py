"""The interface every dataset adapter implements."""

from __future__ import annotations

import abc
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from bench.drivable import DrivableRaster, rasterize_drivable
from bench.errors import MissingDataError, UnknownNameError
from bench.protocols import Protocol
from bench.schema import MapGeometry, MapRef, Sample

MAX_CACHED_RASTERS = 4


@dataclass(frozen=True)
class DatasetSummary:
    """Counts for `trajset-bench data summary`."""

    dataset: str
    split: str
    protocol: str
    scenes: int
    samples: int
    agents: int
    hz: float
    history_steps: int
    future_steps: int
    has_map: bool

    def as_dict(self) -> dict[str, object]:
        """JSON-ready mapping."""
        return dict(self.__dict__)


class DatasetAdapter(abc.ABC):
    """Reads one split of one dataset, lazily and in a deterministic order.

    Subclasses set `name`, `splits` and `protocol`, and implement `scene_ids`,
    `iter_scene` and `load_map`.
    """

    name: str = ""
    splits: tuple[str, ...] = ()

    def __init__(self, dataroot: Path | str, split: str | None = None) -> None:
        self.dataroot = Path(dataroot).expanduser()
        if not self.dataroot.exists():
            raise MissingDataError("dataroot does not exist", dataset=self.name, path=self.dataroot)
        if not self.dataroot.is_dir():
            raise MissingDataError("dataroot is not a folder", dataset=self.name, path=self.dataroot)
        self.split = self.default_split() if split is None else split
        if self.split not in self.available_splits():
            raise UnknownNameError(
                f"split {self.split!r} is not here; available: {', '.join(self.available_splits()) or 'none'}",
                dataset=self.name,
                path=self.dataroot,
            )

    @property
    @abc.abstractmethod
    def protocol(self) -> Protocol:
        """The protocol samples are cut with."""

    def available_splits(self) -> tuple[str, ...]:
        """The splits present under the dataroot."""
        return self.splits

    def default_split(self) -> str:
        """The split used when none is given: `val` when present, else the first."""
        available = self.available_splits()
        if not available:
            raise MissingDataError("no split of this dataset found under the dataroot", dataset=self.name, path=self.dataroot)
        return "val" if "val" in available else available[0]

    @abc.abstractmethod
    def scene_ids(self) -> list[str]:
        """Scene / sequence / scenario ids of the split, sorted."""

    @abc.abstractmethod
    def iter_scene(self, scene_id: str) -> Iterator[Sample]:
        """The samples of one scene, in a deterministic order."""

    @abc.abstractmethod
    def load_map(self, ref: MapRef) -> MapGeometry:
        """The vector map a sample refers to (raises `MissingMapError` when absent)."""

    def drivable_raster(self, ref: MapRef) -> DrivableRaster:
        """The drivable-area mask of a sample's map (global frame), for DAC and off-road labels.

        By default the map's polygons rasterised at 0.1 m/px (nuscenes-devkit's OffRoadRate
        resolution), kept for the last few maps; adapters whose dataset ships a raster return it.
        """
        cache: dict[MapRef, DrivableRaster] = self.__dict__.setdefault("_drivable_rasters", {})
        if ref not in cache:
            if len(cache) >= MAX_CACHED_RASTERS:
                cache.pop(next(iter(cache)))
            cache[ref] = rasterize_drivable(self.load_map(ref))
        return cache[ref]

    def __iter__(self) -> Iterator[Sample]:
        for scene_id in self.scene_ids():
            yield from self.iter_scene(scene_id)

    def summary(self) -> DatasetSummary:
        """Counts over the whole split (streams every sample once)."""
        scenes = self.scene_ids()
        samples = 0
        agents: set[tuple[str, str]] = set()
        has_map = False
        for scene_id in scenes:
            for sample in self.iter_scene(scene_id):
                samples += 1
                agents.add((scene_id, sample.agent_id))
                has_map = has_map or sample.map_ref is not None
        p = self.protocol
        return DatasetSummary(
            dataset=self.name,
            split=self.split,
            protocol=p.name,
            scenes=len(scenes),
            samples=samples,
            agents=len(agents),
            hz=p.hz,
            history_steps=p.history_steps,
            future_steps=p.future_steps,
            has_map=has_map,
        )
