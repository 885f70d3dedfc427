"""The suite at scale, on a generated Argoverse 1.1 tree (`trajset-bench data generate
--dataset argoverse1`, 4,000 val sequences): CV eval end to end from a cold start (no
parsed-sample cache) beside a warm one (the cache present), and the split read by 1 and by 2
processes.

Run with `pytest tests/perf/test_scale_perf.py --benchmark-enable`; group `scale-eval` gives
the cold / warm ratio, `scale-read` the 2-worker speed-up (sequences/s = 4,000 / the round
time). With benchmarks disabled (the default suite) every test here skips: the tree takes
about 15 s to write. The README's 40,000 / 100,000-sequence figures come from the CLI on the
full-size tree (README, "Measured numbers").
"""

from __future__ import annotations

import itertools
import os

import pytest

from adapters.argoverse1 import Argoverse1Adapter
from adapters.synthetic.argoverse1_scale import generate_argoverse1
from bench.evaluation.harness import evaluate_method
from tests.perf.helpers import benchmarks_disabled

SEQUENCES = 4_000


@pytest.fixture(scope="module")
def tree(request, tmp_path_factory):
    if benchmarks_disabled(request.config):
        pytest.skip("writes a 4,000-sequence tree: run with --benchmark-enable")
    out = tmp_path_factory.mktemp("scale") / "argoverse1"
    generate_argoverse1(out, train=0, val=SEQUENCES, seed=0, workers=2)
    return out


@pytest.fixture
def fresh_cache(tmp_path, monkeypatch):
    """Each call points $TRAJSET_BENCH_CACHE at a new empty folder (a cold start)."""
    counter = itertools.count()

    def fresh() -> None:
        monkeypatch.setenv("TRAJSET_BENCH_CACHE", str(tmp_path / f"cache{next(counter)}"))

    fresh()
    return fresh


def _eval(tree, workers: int) -> int:
    result = evaluate_method(Argoverse1Adapter(tree, "val"), "cv", workers=workers)
    return int(result.samples)


@pytest.mark.benchmark(group="scale-eval")
def test_cv_eval_cold(benchmark, tree, fresh_cache):
    """No parsed-sample cache: the files are parsed by 2 processes and the cache is written."""
    n = benchmark.pedantic(_eval, args=(tree, 2), setup=fresh_cache, rounds=3, iterations=1)
    assert n == SEQUENCES


@pytest.mark.benchmark(group="scale-eval")
def test_cv_eval_warm(benchmark, tree, fresh_cache):
    """The parsed-sample cache is present (written by the first call)."""
    assert _eval(tree, 2) == SEQUENCES
    assert os.listdir(os.path.join(os.environ["TRAJSET_BENCH_CACHE"], "samples"))
    n = benchmark.pedantic(_eval, args=(tree, 2), rounds=5, iterations=1)
    assert n == SEQUENCES


def _read(tree, workers: int) -> int:
    return sum(1 for _ in Argoverse1Adapter(tree, "val").samples(workers, cache=False))


@pytest.mark.benchmark(group="scale-read")
@pytest.mark.parametrize("workers", [1, 2])
def test_read_split(benchmark, tree, workers):
    """Parsing the split's files, no cache, by `workers` processes."""
    assert benchmark.pedantic(_read, args=(tree, workers), rounds=3, iterations=1) == SEQUENCES


def measure(root: str, split: str, workers: list[int]) -> None:
    """The README's full-size figures: read `split` of the tree at `root` with no cache by each
    number of `workers`, then once writing the parsed-sample cache (a new cache needs a new
    `$TRAJSET_BENCH_CACHE`) and twice from it, printing wall time, samples/s, the CPU time of the parent and of the workers
    (getrusage) and the load average."""
    import resource
    import time

    def cpu(who: int) -> float:
        usage = resource.getrusage(who)
        return usage.ru_utime + usage.ru_stime

    runs = [(w, False, f"parsed by {w} worker(s), no cache") for w in workers]
    runs += [(max(workers), True, "parsed, the sample cache written")] + [(1, True, "from the sample cache")] * 2
    for w, cached, what in runs:
        load = os.getloadavg()[0]
        parent, children, start = cpu(resource.RUSAGE_SELF), cpu(resource.RUSAGE_CHILDREN), time.perf_counter()
        n = sum(1 for _ in Argoverse1Adapter(root, split).samples(w, cache=None if cached else False))
        wall = time.perf_counter() - start
        parent, children = cpu(resource.RUSAGE_SELF) - parent, cpu(resource.RUSAGE_CHILDREN) - children
        print(
            f"{n} samples {what}: {wall:.1f} s ({n / wall:,.0f}/s); CPU parent {parent:.1f} s, "
            f"workers {children:.1f} s; load {load:.2f} -> {os.getloadavg()[0]:.2f}",
            flush=True,
        )


if __name__ == "__main__":
    import sys

    if len(sys.argv) < 3:
        raise SystemExit("usage: python -m tests.perf.test_scale_perf ROOT SPLIT [WORKERS,...]")
    measure(sys.argv[1], sys.argv[2], [int(w) for w in (sys.argv[3] if len(sys.argv) > 3 else "1,2").split(",")])
