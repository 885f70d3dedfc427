"""Reading at scale (`adapters.base`, `bench.evaluation.harness`): the pool hands samples back packed
(`PackedSamples`) and read-only, in the serial order up to an error; the cache key's file
listing (`_file_stats`) finds what `rglob` found; eval looks each map's raster up once."""

from __future__ import annotations

import os

import numpy as np
import pytest

from adapters.base import PackedSamples, _file_stats
from bench.core.errors import DataFormatError
from bench.core.schema import Sample
from bench.datasets import open_dataset
from bench.evaluation.harness import SplitRasters
from tests.factories import copy_av1_val


def _same(a, b):
    assert a.__dict__.keys() == b.__dict__.keys()
    for name, value in a.__dict__.items():
        other = b.__dict__[name]
        if isinstance(value, np.ndarray):
            assert value.dtype == other.dtype and value.shape == other.shape, name
            assert np.array_equal(value, other, equal_nan=True), name
            assert not other.flags.writeable, name
        else:
            assert value == other, name


def test_pool_samples_are_the_serial_ones_read_only(embedded_root):
    """Every field equal, of the same dtype and shape, and read-only (test_parallel_reading
    checks the order and values on the other datasets)."""
    adapter = open_dataset("argoverse1", None, "val")
    serial, pooled = list(adapter.samples(1, cache=False)), list(adapter.samples(2, cache=False))
    assert len(serial) == len(pooled) > 0
    for a, b in zip(serial, pooled, strict=True):
        _same(a, b)
    with pytest.raises(ValueError, match="read-only"):
        pooled[0].history_xy[0, 0] = 1.0


def test_an_error_mid_task_comes_after_the_samples_before_it(embedded_root, tmp_path):
    """A scene that fails inside a task of 32: the samples of the scenes before it come out
    first, as from a serial read, then the same one-line error."""
    root = copy_av1_val(embedded_root, tmp_path)
    (root / "val" / "data" / "240.csv").write_text("TIMESTAMP,TRACK_ID\n1,a\n")
    seen, errors = [], []
    for workers in (1, 2):
        keys: list[str] = []
        samples = open_dataset("argoverse1", root, "val").samples(workers, cache=False)
        with pytest.raises(DataFormatError, match="240.csv") as exc:
            keys.extend(s.key for s in samples)
        seen.append(keys)
        errors.append(str(exc.value))
    assert seen[0] == seen[1] and len(seen[0]) == 39 and errors[0] == errors[1]


def test_packing_round_trip_and_the_fallback(embedded_root):
    samples = list(open_dataset("argoverse1", None, "val").samples(1))[:5]
    for a, b in zip(samples, PackedSamples.pack(samples).unpack(), strict=True):
        _same(a, b)
    odd = object.__new__(Sample)  # a history of another length: the arrays do not stack
    odd.__dict__.update(samples[1].__dict__, neighbour_xy=samples[1].neighbour_xy[:, 1:])
    packed = PackedSamples.pack([samples[0], odd])
    assert not packed.arrays and [s.key for s in packed.unpack()] == [samples[0].key, odd.key]
    assert PackedSamples.pack([]).unpack() == []


def test_file_stats_list_what_rglob_lists(tmp_path):
    (tmp_path / "a" / "b").mkdir(parents=True)
    (tmp_path / "a" / "b" / "x.csv").write_text("1")
    (tmp_path / "y.csv").write_text("22")
    (tmp_path / "link.csv").symlink_to(tmp_path / "y.csv")
    (tmp_path / "dirlink").symlink_to(tmp_path / "a", target_is_directory=True)
    expected = sorted((str(p), p.stat().st_size, p.stat().st_mtime_ns) for p in tmp_path.rglob("*") if p.is_file())
    assert sorted(_file_stats(tmp_path)) == expected
    assert len(expected) == 3
    assert _file_stats(tmp_path / "absent") == []


def test_split_rasters_asks_the_adapter_once_per_map(embedded_root):
    adapter = open_dataset("argoverse1", None, "val")
    calls = []

    class Counting:
        name, dataroot = adapter.name, adapter.dataroot

        def drivable_raster(self, ref):
            calls.append(ref)
            return adapter.drivable_raster(ref)

    rasters = SplitRasters(Counting(), keep=1)
    refs = [s.map_ref for s in adapter.samples(1)]
    for ref in refs:
        assert rasters.drivable_raster(ref) is adapter.drivable_raster(ref)
    changes = 1 + sum(a != b for a, b in zip(refs, refs[1:], strict=False))
    assert len(calls) == changes  # one lookup per run of the same map (keep=1)
    assert rasters.name == "argoverse1" and os.fspath(rasters.dataroot) == os.fspath(adapter.dataroot)
