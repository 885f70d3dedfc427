"""A compact on-disk cache of samples (one `.npz`), so later stages need not re-parse raw
files. Per-sample arrays are concatenated with offsets; strings are stored as arrays of
unicode. Written atomically; read back lazily in the original order."""

from __future__ import annotations

import json
import zipfile
from collections.abc import Iterable, Iterator
from dataclasses import fields
from pathlib import Path
from typing import Any, Final

import numpy as np

from bench.atomic import atomic_path
from bench.errors import DataFormatError, MissingDataError
from bench.schema import MapRef, Sample

CACHE_VERSION: Final = 1
_SCALARS: Final = ("dataset", "split", "protocol", "scene_id", "agent_id", "frame_id", "timestamp_s", "hz",
                   "agent_category", "speed_mps", "accel_mps2", "yaw_rate_radps")
_PER_SAMPLE: Final = ("agent_size_m", "history_xy", "history_heading", "history_velocity", "history_valid",
                      "future_xy", "future_valid")
_PER_NEIGHBOUR: Final = ("neighbour_xy", "neighbour_heading", "neighbour_valid", "neighbour_size_m")


def write_cache(samples: Iterable[Sample], path: Path) -> int:
    """Write `samples` to `path` (.npz); returns how many were written."""
    items = list(samples)
    arrays: dict[str, Any] = {"version": np.array(CACHE_VERSION)}
    for name in _SCALARS:
        arrays[name] = np.array([getattr(s, name) for s in items])
    for name in _PER_SAMPLE:
        arrays[name] = np.stack([getattr(s, name) for s in items]) if items else np.zeros((0,))
    counts = np.array([len(s.neighbour_ids) for s in items], dtype=np.int64)
    arrays["neighbour_offsets"] = np.r_[0, np.cumsum(counts)]
    for name in _PER_NEIGHBOUR:
        parts = [getattr(s, name) for s in items if len(s.neighbour_ids)]
        arrays[name] = np.concatenate(parts) if parts else np.zeros((0,))
    arrays["neighbour_ids"] = np.array([i for s in items for i in s.neighbour_ids], dtype=str)
    arrays["neighbour_categories"] = np.array([c for s in items for c in s.neighbour_categories], dtype=str)
    arrays["map_refs"] = np.array([json.dumps(None if s.map_ref is None else s.map_ref.__dict__) for s in items])
    with atomic_path(path, suffix=".tmp.npz") as tmp:
        np.savez_compressed(tmp, **arrays)
    return len(items)


def read_cache(path: Path) -> Iterator[Sample]:
    """The samples of a cache file, in the order they were written."""
    if not path.is_file():
        raise MissingDataError("sample cache does not exist", path=path)
    try:
        data = np.load(path, allow_pickle=False)
        if int(data["version"]) != CACHE_VERSION:
            raise DataFormatError(f"cache version {int(data['version'])}, expected {CACHE_VERSION}; rebuild it", path=path)
        arrays = {k: data[k] for k in data.files}
    except (ValueError, OSError, KeyError, EOFError, zipfile.BadZipFile) as exc:
        raise DataFormatError(f"not a readable sample cache ({exc})", path=path) from None
    offsets = arrays["neighbour_offsets"]
    names = {f.name for f in fields(Sample)}
    for i in range(arrays["dataset"].shape[0]):
        lo, hi = int(offsets[i]), int(offsets[i + 1])
        kw: dict[str, Any] = {n: arrays[n][i].item() for n in _SCALARS}
        kw.update({n: arrays[n][i] for n in _PER_SAMPLE})
        if hi > lo:
            kw.update({n: arrays[n][lo:hi] for n in _PER_NEIGHBOUR})
        kw["neighbour_ids"] = tuple(str(x) for x in arrays["neighbour_ids"][lo:hi])
        kw["neighbour_categories"] = tuple(str(x) for x in arrays["neighbour_categories"][lo:hi])
        ref = json.loads(str(arrays["map_refs"][i]))
        kw["map_ref"] = None if ref is None else MapRef(**ref)
        yield Sample(**{k: v for k, v in kw.items() if k in names})
