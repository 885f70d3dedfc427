"""Argoverse 1.1 reading throughput in one process (one core): the reader as a split is read
(batches of files parsed and gridded together, `adapters.argoverse1_batch`), the same reader
one file at a time (`iter_scene`, what a lone or malformed file takes), its pandas path
(`read_sequence_csv`, what a malformed file falls back to), and the reader as it was when issue
11 was filed (`reference_argoverse1_reader`, all pandas, frozen), on the same files in the same
run.

Run with `pytest tests/perf/test_argoverse1_reader_perf.py --benchmark-enable`. Two groups:

- `argoverse1-reader`: wall-clock rounds (pytest-benchmark's default timer);
- `argoverse1-reader-cpu`: the same rounds timed by the process's CPU time
  (`time.process_time`), so sequences per CPU-second: the per-core figure, and the one a
  machine shared with other jobs disturbs least (a descheduled process uses no CPU time).

sequences/s = files per round (`extra_info["sequences"]`) / round time. A round reads the
split as `DatasetAdapter.__iter__` does (what eval, sets build and the sample cache's first read
run). The splits: the embedded Argoverse 1.1 train split (200 generated sequences); the five
real sequences of the official forecasting sample, as they are (one batch of 5); and those five
copied 40 times under new names (`real-x40`, 200 files: a real split's batches are full, as in
the issue's 3,900 real CSVs). Every reader here is single-threaded (pyarrow's threads are off).
`test_reader_goal` checks issue 11's goal (at least 1,000 sequences per CPU-second and 10x the
issue-time reader) in CPU time over interleaved rounds. The slower readers take seconds a round
and skip themselves when benchmarks are disabled.
"""

from __future__ import annotations

import shutil
import time

import pytest

import adapters.argoverse1 as av1
from tests.perf.helpers import benchmarks_disabled
from tests.perf.reference_argoverse1_reader import IssueTimeArgoverse1Adapter

CLOCKS = [
    pytest.param("wall", marks=pytest.mark.benchmark(group="argoverse1-reader")),
    pytest.param("cpu", marks=pytest.mark.benchmark(group="argoverse1-reader-cpu", timer=time.process_time)),
]
GOAL_SEQUENCES_PER_CPU_S = 1000.0
GOAL_RATIO = 10.0


REAL_COPIES = 40


def _read_all(adapter) -> int:
    """Every sample of the split, read as a split is (in batches, for this reader)."""
    return sum(1 for _ in adapter)


def _read_file_by_file(adapter) -> int:
    return sum(1 for sid in adapter.scene_ids() for _ in adapter.iter_scene(sid))


@pytest.fixture(
    scope="module",
    params=[
        "embedded",
        pytest.param("real", marks=pytest.mark.realdata),
        pytest.param("real-x40", marks=pytest.mark.realdata),
    ],
)
def root(request, embedded_root, tmp_path_factory):
    if request.param == "embedded":
        return embedded_root / "argoverse1", "train"
    # Looked up for the real params only, so the embedded one runs without the shared data.
    real_sample = request.getfixturevalue("shared_sample")("argoverse1", "forecasting_sample")
    if request.param == "real":
        return real_sample, None
    copies = tmp_path_factory.mktemp("argoverse1-real-x40")
    (copies / "data").mkdir()
    for k in range(REAL_COPIES):
        for csv in sorted((real_sample / "data").glob("*.csv")):
            shutil.copyfile(csv, copies / "data" / f"{k}{csv.name}")
    return copies, None


def _run(benchmark, adapter, *, slow: bool = False, read=_read_all) -> None:
    """One round reads every file once; a slow reader gets 3 rounds (seconds each), not 5+."""
    n = len(adapter.scene_ids())
    benchmark.extra_info["sequences"] = n
    if slow:
        assert benchmark.pedantic(read, args=(adapter,), rounds=3, warmup_rounds=0) == n
    else:
        assert benchmark(read, adapter) == n


@pytest.mark.parametrize("clock", CLOCKS)
def test_reader(benchmark, root, clock):
    _run(benchmark, av1.Argoverse1Adapter(*root))


@pytest.mark.parametrize("clock", CLOCKS)
def test_reader_file_by_file(benchmark, root, clock):
    _run(benchmark, av1.Argoverse1Adapter(*root), read=_read_file_by_file)


@pytest.mark.parametrize("clock", CLOCKS)
def test_pandas_path_reference(benchmark, root, clock, monkeypatch, request):
    if benchmarks_disabled(request.config):
        pytest.skip("benchmarks disabled (seconds a round)")
    monkeypatch.setattr(av1, "_read_with_pyarrow", lambda path: None)
    _run(benchmark, av1.Argoverse1Adapter(*root), slow=True, read=_read_file_by_file)


@pytest.mark.parametrize("clock", CLOCKS)
def test_issue_time_reader_reference(benchmark, root, clock, request):
    if benchmarks_disabled(request.config):
        pytest.skip("benchmarks disabled (seconds a round)")
    _run(benchmark, IssueTimeArgoverse1Adapter(*root), slow=True)


def test_reader_goal(root, request):
    """At least 1,000 sequences per CPU-second and 10x the issue-time reader, from the fastest of
    interleaved rounds of both (CPU time, one process)."""
    if benchmarks_disabled(request.config):
        pytest.skip("benchmarks disabled (a goal check over timed rounds)")
    ours, ref = av1.Argoverse1Adapter(*root), IssueTimeArgoverse1Adapter(*root)
    n = len(ours.scene_ids())
    reps = max(3, 1000 // n)  # ~1,000 sequences a round
    best = {"ours": float("inf"), "reference": float("inf")}
    _read_all(ours)
    for _ in range(5):
        for name, adapter, k in (("ours", ours, reps), ("reference", ref, max(1, reps // 10))):
            start = time.process_time()
            for _ in range(k):
                _read_all(adapter)
            best[name] = min(best[name], (time.process_time() - start) / (k * n))
    rate, ratio = 1.0 / best["ours"], best["reference"] / best["ours"]
    print(
        f"\n{root[0]}: ours {rate:,.0f} sequences/CPU-s, issue-time reader {1.0 / best['reference']:,.0f}, {ratio:.1f}x"
    )
    assert rate >= GOAL_SEQUENCES_PER_CPU_S
    assert ratio >= GOAL_RATIO
