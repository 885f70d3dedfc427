"""Reading at scale (`adapters.base`, `bench.evaluation.harness`): the pool hands samples back packed
(`PackedSamples`) and read-only, in the serial order up to an error; the cache key's file
listing (`_file_stats`) finds what `rglob` found; eval looks each map's raster up once."""

from __future__ import annotations

import math
import os
import pickle

import numpy as np
import pytest

from adapters.argoverse1 import Argoverse1Adapter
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


def test_packing_by_field_keeps_every_value_and_type(embedded_root):
    """Shared values sent once, tuple items flattened, arrays of one length stacked and of
    varying lengths cut back: every field comes back equal, of the same type, and a float's
    sign of zero kept (equality alone would merge -0.0 with 0.0)."""
    samples = list(open_dataset("argoverse1", None, "val").samples(1))[:20]
    assert len({len(s.neighbour_ids) for s in samples}) > 1  # neighbours of varying counts
    zero = 0.0
    for sample in samples:
        sample.__dict__["accel_mps2"] = zero  # one object: shared, but for the -0.0 below
    no_map, minus_zero = object.__new__(Sample), object.__new__(Sample)
    no_map.__dict__.update(samples[0].__dict__, map_ref=None)
    minus_zero.__dict__.update(samples[1].__dict__, accel_mps2=-zero)
    samples += [no_map, minus_zero]
    packed = PackedSamples.pack(samples)
    assert {"dataset", "split", "agent_category"} <= packed.shared.keys()
    assert {"neighbour_ids", "neighbour_categories"} <= packed.tuples.keys()
    assert packed.arrays["history_xy"][1] is None and packed.arrays["neighbour_xy"][1] is not None
    assert {"map_ref", "accel_mps2"} <= packed.columns.keys()  # None beside a MapRef, -0.0 beside 0.0
    back = pickle.loads(pickle.dumps(packed))  # as the pool sends it
    for a, b in zip(samples, back.unpack(), strict=True):
        _same(a, b)
        assert list(a.__dict__) == list(b.__dict__)
        for name, value in a.__dict__.items():
            assert type(b.__dict__[name]) is type(value), name
            if isinstance(value, float):
                assert math.copysign(1.0, value) == math.copysign(1.0, b.__dict__[name]), name
    renamed = object.__new__(Sample)  # a field fewer: packed whole
    renamed.__dict__.update({k: v for k, v in samples[2].__dict__.items() if k != "map_ref"})
    assert PackedSamples.pack([samples[0], renamed]).samples == [samples[0], renamed]


def test_av1_scene_ids_are_the_csv_stems_glob_finds(tmp_path):
    data = tmp_path / "val" / "data"
    data.mkdir(parents=True)
    for name in ("10.csv", "2.csv", "a.b.csv", ".csv", "..csv", "x.CSV", "y.csv.bak", "notes.txt"):
        (data / name).write_text("")
    (data / "folder.csv").mkdir()
    expected = sorted((p.stem for p in data.glob("*.csv")), key=lambda s: (0, int(s), s) if s.isdigit() else (1, 0, s))
    assert Argoverse1Adapter(tmp_path, "val").scene_ids() == expected
    assert expected[:2] == ["2", "10"] and len(expected) == 6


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
