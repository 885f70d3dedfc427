"""Model inputs drawn on the fly from a split's parsed-sample cache, instead of a raster cache.

A feature cache stores 480 KB of raw raster a sample at the paper's 400 x 400 x 3 (about
99 GB for Argoverse train). `StreamedInputs` gives, by index, the very `SampleFeatures` a
feature cache built from the same samples holds (`bench.inputs.feature_cache.sample_features`
computes both): the sample is read from the parsed-sample cache
(`bench.core.sample_cache.SampleCacheReader`), its raster drawn by a `Rasterizer` whose map
canvases are built lazily in each process (a DataLoader worker builds its own), and its
off-road labels computed against the drivable raster when a trajectory set is given.

Pickling (a DataLoader worker under the `spawn` start method) carries the cache folder, the
offset tables, the raster config and the callables, never sample data, file handles or canvases.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from bench.core.drivable import DrivableRaster
from bench.core.sample_cache import SampleCacheReader
from bench.core.schema import MapGeometry, MapRef, Sample
from bench.core.typing import NDArrayAny
from bench.inputs.feature_cache import SampleFeatures, sample_features
from bench.inputs.raster import RasterConfig, Rasterizer


class StreamedInputs:
    """The features of a split's samples, drawn when asked for (see the module docstring).

    Args:
        sample_cache: a complete parsed-sample cache folder (`DatasetAdapter.sample_cache_folder`).
        raster: the raster geometry and style.
        load_map: the adapter's `load_map` (needed when `raster.draw_map`).
        future_steps: the protocol's future length (a sample of another length is refused).
        drivable: the adapter's `drivable_raster`, for off-road labels.
        set_xy: (K, T, 2) agent-frame trajectory-set members, metres, for off-road labels
            (as stored in the run's set.npz); None for none.
    """

    def __init__(
        self,
        sample_cache: Path | str,
        raster: RasterConfig,
        load_map: Callable[[MapRef], MapGeometry] | None,
        *,
        future_steps: int,
        drivable: Callable[[MapRef], DrivableRaster] | None = None,
        set_xy: NDArrayAny | None = None,
    ) -> None:
        if set_xy is not None and drivable is None:
            raise ValueError("off-road labels need the adapter's drivable rasters")
        self.samples = SampleCacheReader(sample_cache)
        self.raster_config = raster
        self.future_steps = int(future_steps)
        self.set_xy = None if set_xy is None else np.ascontiguousarray(set_xy)
        self._load_map = load_map
        self._drivable = drivable
        self._rasterizer: Rasterizer | None = None
        self._pid = -1

    @property
    def onroad_size(self) -> int | None:
        """K, the number of on-road labels an item has, or None without a set."""
        return None if self.set_xy is None else int(self.set_xy.shape[0])

    def rasterizer(self) -> Rasterizer:
        """This process's rasterizer (built on first use, so each worker keeps its own canvases)."""
        if self._rasterizer is None or self._pid != os.getpid():
            self._rasterizer, self._pid = Rasterizer(self.raster_config, self._load_map), os.getpid()
        return self._rasterizer

    def __getstate__(self) -> dict[str, Any]:
        state = dict(self.__dict__)
        state["_rasterizer"], state["_pid"] = None, -1  # canvases are rebuilt where they are used
        return state

    def __len__(self) -> int:
        return len(self.samples)

    def over(self, sample_cache: Path | str) -> StreamedInputs:
        """The same inputs (raster, maps, set) over another parsed-sample cache."""
        return StreamedInputs(
            sample_cache,
            self.raster_config,
            self._load_map,
            future_steps=self.future_steps,
            drivable=self._drivable,
            set_xy=self.set_xy,
        )

    def sample(self, index: int) -> Sample:
        """The `index`-th sample of the split."""
        return self.samples[index]

    def features(self, index: int) -> SampleFeatures:
        """The `index`-th sample's features, equal to a feature cache's entry `index`."""
        return sample_features(self.samples[index], self.rasterizer(), self._drivable, self.set_xy, self.future_steps)
