"""Reading a split with a pool of processes (`DatasetAdapter.samples(workers)`, `--workers`)
gives the same samples in the same order, the same neighbour-frame notes, and the same
one-line errors as reading it in one process."""

from __future__ import annotations

import json

import numpy as np
import pytest

from bench.cli.main import main
from bench.core.errors import DataFormatError
from bench.datasets import open_dataset
from tests.factories import copy_av1_val, drop_a_neighbour_x


@pytest.mark.parametrize(("dataset", "split"), [("argoverse1", "val"), ("nuscenes", "mini_val"), ("argoverse2", "val")])
def test_the_pool_reads_the_same_samples_in_the_same_order(dataset, split, embedded_root):
    adapter = open_dataset(dataset, None, split)
    one, two = list(adapter.samples(1)), list(adapter.samples(2))
    assert [s.key for s in one] == [s.key for s in two] and len(one) > 0
    for a, b in zip(one, two, strict=True):
        assert np.array_equal(a.history_xy, b.history_xy) and np.array_equal(a.neighbour_xy, b.neighbour_xy)
        assert a.neighbour_ids == b.neighbour_ids and a.map_ref == b.map_ref


def test_notes_and_errors_come_back_from_the_workers(embedded_root, tmp_path):
    root = copy_av1_val(embedded_root, tmp_path)
    path = root / "val" / "data" / "207.csv"
    drop_a_neighbour_x(path)  # one neighbour frame is dropped, and counted
    counts = []
    for workers in (1, 2):
        adapter = open_dataset("argoverse1", root, "val")
        assert len(list(adapter.samples(workers))) == 100
        counts.append(adapter.bad_neighbour_frames)
    assert counts == [1, 1]
    (root / "val" / "data" / "209.csv").write_text("TIMESTAMP,TRACK_ID\n1,a\n")
    messages = []
    for workers in (1, 2):
        with pytest.raises(DataFormatError, match="209.csv") as exc:
            list(open_dataset("argoverse1", root, "val").samples(workers))
        messages.append(str(exc.value))
    assert messages[0] == messages[1] and "209.csv" in messages[0] and "lacks column" in messages[0]


def test_eval_with_workers_gives_the_same_numbers(embedded_root, capsys):
    results = []
    for workers in ("1", "2"):
        assert main(["eval", "--dataset", "argoverse1", "--method", "cv", "--json", "--workers", workers]) == 0
        out = json.loads(capsys.readouterr().out)
        out.pop("wall_s")
        results.append(out)
    assert results[0] == results[1]


@pytest.mark.slow  # 17 s; test_eval_with_workers_gives_the_same_numbers covers the pool in CI
def test_an_av2_submission_scored_with_workers_gives_the_same_numbers(embedded_root, tmp_path, capsys):
    parquet = tmp_path / "cv.parquet"
    assert main(["eval", "--dataset", "argoverse2", "--method", "cv", "--write-submission", str(parquet)]) == 0
    capsys.readouterr()
    results = []
    for workers in ("1", "2"):
        args = ["eval", "--dataset", "argoverse2", "--submission", str(parquet), "--json", "--workers", workers]
        assert main(args) == 0
        out = json.loads(capsys.readouterr().out)
        out.pop("wall_s")
        results.append(out)
    assert results[0] == results[1] and results[0]["samples"] == 75
