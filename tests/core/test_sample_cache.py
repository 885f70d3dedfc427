"""The parsed-sample cache: the first full read of a split writes it, a second read gives the
very samples the adapter makes (values, dtypes, shapes, read-only flags, notes), and any
change to the files, a partial or failed read, or a damaged cache never gives stale or
partial samples."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from bench.core import sample_cache
from bench.datasets import open_dataset
from tests.factories import copy_av1_val, drop_a_neighbour_x


def _same(a, b) -> None:
    for f in dataclasses.fields(a):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, np.ndarray):
            assert x.dtype == y.dtype and x.shape == y.shape and np.array_equal(x, y), f.name
            assert not x.flags.writeable and x.flags.c_contiguous, f.name
        else:
            assert type(x) is type(y) and x == y, f.name


def _folders():
    root = sample_cache.cache_root()
    return sorted(p.name for p in root.iterdir()) if root.is_dir() else []


@pytest.mark.parametrize(("dataset", "split"), [("argoverse1", "val"), ("nuscenes", "mini_val"), ("argoverse2", "val")])
def test_a_second_read_gives_the_adapters_samples_from_the_cache(dataset, split, embedded_root, monkeypatch):
    parsed = list(open_dataset(dataset, None, split))
    list(open_dataset(dataset, None, split).samples())  # writes the cache (if an earlier test has not)
    adapter = open_dataset(dataset, None, split)
    monkeypatch.setattr(type(adapter), "iter_scene", lambda self, scene_id: pytest.fail("parsed, not cached"))
    cached = list(adapter.samples())
    assert len(cached) == len(parsed) > 0
    for a, b in zip(cached, parsed, strict=True):
        _same(a, b)


def test_changed_files_are_read_again_and_notes_come_back(embedded_root, tmp_path):
    root = copy_av1_val(embedded_root, tmp_path)
    first = list(open_dataset("argoverse1", root, "val").samples())
    path = root / "val" / "data" / "201.csv"
    drop_a_neighbour_x(path)  # one neighbour frame is dropped, and counted
    again = open_dataset("argoverse1", root, "val")
    second = list(again.samples())
    assert again.bad_neighbour_frames == 1 and len(second) == len(first)
    assert not np.array_equal(first[0].neighbour_valid, second[0].neighbour_valid)
    third = open_dataset("argoverse1", root, "val")  # from the new cache: the note is restored
    assert [s.key for s in third.samples()] == [s.key for s in second] and third.bad_neighbour_frames == 1


def test_a_partial_or_failed_read_writes_no_cache(embedded_root, tmp_path):
    root = copy_av1_val(embedded_root, tmp_path)
    before = _folders()
    next(open_dataset("argoverse1", root, "val").samples())  # the reader stops after one sample
    assert _folders() == before
    (root / "val" / "data" / "250.csv").write_text("TIMESTAMP,TRACK_ID\n1,a\n")
    with pytest.raises(Exception, match="250.csv"):
        list(open_dataset("argoverse1", root, "val").samples())
    assert _folders() == before


def test_a_damaged_cache_is_read_again_and_replaced(embedded_root, tmp_path):
    root = copy_av1_val(embedded_root, tmp_path)
    before = set(_folders())
    reference = list(open_dataset("argoverse1", root, "val").samples())
    (name,) = set(_folders()) - before
    column = sample_cache.cache_root() / name / "history_xy"
    column.write_bytes(column.read_bytes()[:-8])  # truncated
    again = list(open_dataset("argoverse1", root, "val").samples())
    for a, b in zip(again, reference, strict=True):
        _same(a, b)
    assert (sample_cache.cache_root() / name / "history_xy").stat().st_size == column.stat().st_size


def test_the_cache_can_be_turned_off(embedded_root, tmp_path, monkeypatch):
    root = copy_av1_val(embedded_root, tmp_path)
    monkeypatch.setenv("TRAJSET_BENCH_SAMPLE_CACHE", "0")
    before = _folders()
    assert len(list(open_dataset("argoverse1", root, "val").samples())) == 100
    assert _folders() == before


def test_a_folder_it_did_not_make_is_left_alone(embedded_root, tmp_path, monkeypatch):
    monkeypatch.setenv("TRAJSET_BENCH_CACHE", str(tmp_path / "cache"))
    root = copy_av1_val(embedded_root, tmp_path)
    adapter = open_dataset("argoverse1", root, "val")
    from adapters.base import _cache_key

    key = _cache_key(adapter.cache_identity())
    mine = sample_cache.cache_root() / f"argoverse1-val-{key}"
    mine.mkdir(parents=True)
    (mine / "notes.txt").write_text("mine")
    assert len(list(adapter.samples())) == 100  # read from the files, no cache written there
    assert [p.name for p in mine.iterdir()] == ["notes.txt"]


@pytest.mark.parametrize(("dataset", "split"), [("argoverse1", "val"), ("nuscenes", "mini_val")])
def test_the_random_access_reader_gives_the_same_samples_by_index(dataset, split, embedded_root):
    import pickle

    adapter = open_dataset(dataset, None, split)
    parsed = list(open_dataset(dataset, None, split))
    reader = sample_cache.SampleCacheReader(adapter.sample_cache_folder())
    assert len(reader) == len(parsed) > 0
    order = np.random.default_rng(0).permutation(len(parsed))  # any order: each read stands alone
    for i in order:
        _same(reader[int(i)], parsed[i])
    _same(reader[-1], parsed[-1])
    with pytest.raises(IndexError):
        reader[len(parsed)]
    reader[0]  # file handles are open now; a pickled copy carries none, nor any sample data
    blob = pickle.dumps(reader)
    assert len(blob) < 64 * len(parsed) + 4096
    _same(pickle.loads(blob)[3], parsed[3])


def test_the_reader_refuses_a_truncated_column_naming_the_folder(embedded_root, tmp_path):
    import shutil

    from bench.core.errors import DataFormatError

    folder = open_dataset("argoverse1", None, "val").sample_cache_folder()
    copy = tmp_path / "copy"
    shutil.copytree(folder, copy)
    column = copy / "neighbour_xy"
    column.write_bytes(column.read_bytes()[:-8])
    with pytest.raises(DataFormatError, match="neighbour_xy") as info:
        sample_cache.SampleCacheReader(copy)
    assert str(copy) in str(info.value)
