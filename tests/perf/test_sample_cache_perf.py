"""Reading a split from the parsed-sample cache beside parsing its files, on the same split.

Run with `pytest tests/perf --benchmark-enable`; group `sample-cache` gives samples/s (200
samples per round / mean round time) and the ratio quoted in the README. The split is the
embedded Argoverse 1.1 train split (200 generated sequences, 10 Hz, 2 s + 3 s).
"""

from __future__ import annotations

import pytest

from bench.datasets import open_dataset


@pytest.fixture(scope="module")
def split(embedded_root):
    adapter = open_dataset("argoverse1", None, "train")
    assert sum(1 for _ in adapter.samples()) == 200  # writes the cache
    return adapter


def _cached(adapter) -> int:
    return sum(1 for _ in adapter.samples())


def _parsed(adapter) -> int:
    return sum(1 for _ in adapter.samples(cache=False))


@pytest.mark.benchmark(group="sample-cache")
def test_cached_read(benchmark, split):
    assert benchmark(_cached, split) == 200


@pytest.mark.benchmark(group="sample-cache")
def test_parse_reference(benchmark, split):
    assert benchmark(_parsed, split) == 200


WARM_SAMPLES = 40_000
WARM_FLOOR_PER_S = 20_000  # issue 19: verifying keeps the warm read of 40,000 samples at least this fast


@pytest.fixture(scope="module")
def warm_cache(request, split, tmp_path_factory):
    """A 40,000-sample cache: the embedded train split's 200 samples written 200 times (the
    sizes and neighbour counts of real Argoverse 1.1 windows, without generating 40,000
    sequences). With benchmarks disabled it is not written and the tests skip."""
    from bench.core import sample_cache as sc
    from tests.perf.helpers import benchmarks_disabled

    if benchmarks_disabled(request.config):
        pytest.skip("writes a 40,000-sample cache: run with --benchmark-enable")
    samples = list(split.samples())
    folder = tmp_path_factory.mktemp("warm") / "argoverse1-train-warm"
    writer = sc.SampleCacheWriter(folder, "warm")
    for _ in range(WARM_SAMPLES // len(samples)):
        for s in samples:
            writer.add(s)
    writer.finish({})
    return folder, sc.read_meta(folder, "warm")


def _warm_read(folder, meta, verify: bool) -> int:
    from bench.core import sample_cache as sc

    return sum(1 for _ in sc.read_samples(folder, meta, verify_digests=verify))


@pytest.mark.benchmark(group="sample-cache-warm-40k")
@pytest.mark.parametrize("verify", [True, False], ids=["verified", "unverified"])
def test_warm_read_of_40000_samples(benchmark, warm_cache, verify):
    """Samples/s = 40,000 / the mean round; the verified read (the default: content digests
    checked, `bench.core.digest`) beside the unverified reference of the same run."""
    n = benchmark.pedantic(_warm_read, args=(*warm_cache, verify), rounds=3, iterations=1, warmup_rounds=1)
    assert n == WARM_SAMPLES
    rate = WARM_SAMPLES / benchmark.stats.stats.mean
    benchmark.extra_info["samples_per_s"] = round(rate)
    if verify:
        assert rate >= WARM_FLOOR_PER_S, f"verified warm read: {rate:.0f} samples/s"
