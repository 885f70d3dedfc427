"""The training input pipeline at the paper's geometry, streamed beside cached, same run.

The paper config's pipeline (`covernet_paper_argoverse_eps2`: the `paper` raster, 400 x 400
at 0.25 m/px, batch 32, off-road labels against its eps = 2 m set) over the embedded
Argoverse 1.1 train split (200 samples, the generated town's map), with 2 DataLoader
workers: items drawn on the fly from the parsed-sample cache (`StreamedFeatures`) and, as
the reference, the same items read from a raw feature cache (`CachedFeatures`); the workers
ship uint8 images and each collated batch is normalised in this process, as the training
loop does (`methods.data.model_batch`). Each round
is one loader over 24 batches drawn with replacement (768 samples), so the workers' start
and their first map tiles are in it, as at an epoch's start. The steady-state group is what
an epoch of a real-size split sees after its first batches: one loader over 120 batches,
timed from the end of batch 24 (the workers started and their canvases warm) to the last.

The memory group measures the pipeline's summed PSS and RSS (main process and workers) on
a 2,000-sample and a 200,000-sample parsed-sample cache: the 300 embedded Argoverse 1.1
samples (train and val, all labelled train) written over and over with new scene ids (the content does not
change what the pipeline holds, the count and layout do).

Run with `pytest tests/perf/test_streamed_perf.py --benchmark-enable`; everything here is
skipped without it.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import numpy as np
import pytest
import torch

from tests.perf.helpers import benchmarks_disabled

CONFIG = "covernet_paper_argoverse_eps2"
WORKERS = 2
BATCHES = 24
STEADY_BATCHES, STEADY_WARMUP = 120, 24
MEMORY_SIZES = (2_000, 200_000)
MEMORY_BATCHES = 60


@pytest.fixture(scope="module")
def paper(embedded_root, tmp_path_factory, request):
    """(config, adapter, set, streamed dataset, cached dataset) at the paper geometry."""
    if benchmarks_disabled(request.config):
        pytest.skip("the input-pipeline benchmarks run with --benchmark-enable")
    from bench.datasets import open_dataset
    from bench.inputs.feature_cache import build_feature_cache
    from bench.inputs.raster import Rasterizer, get_raster_config
    from bench.inputs.trajsets import build_trajectory_set
    from bench.training.configs import load_config
    from bench.training.pipeline_check import streamed_dataset
    from methods.data import CachedFeatures

    config = load_config(CONFIG)
    adapter = open_dataset("argoverse1", None, "train")
    ts = build_trajectory_set(adapter.samples(), adapter.protocol, dataset="argoverse1", **config.set_build_options())
    streamed = streamed_dataset(config, adapter, ts)
    folder = tmp_path_factory.mktemp("paper-features") / "train"
    build_feature_cache(
        adapter.samples(),
        folder,
        rasterizer=Rasterizer(get_raster_config(config.raster), adapter.load_map),
        drivable=adapter.drivable_raster,
        trajectory_set=ts,
        future_steps=adapter.protocol.future_steps,
    )
    return config, streamed, CachedFeatures(folder)


def _loader(dataset, batch_size: int, batches: int, seed: int = 0):
    """A WORKERS-worker loader over `batches` batches drawn with replacement."""
    from torch.utils.data import RandomSampler

    from methods.data import make_loader

    g = torch.Generator().manual_seed(seed)
    sampler = RandomSampler(dataset, replacement=True, num_samples=batch_size * batches, generator=g)
    return make_loader(
        dataset, batch_size=batch_size, shuffle=False, seed=seed, workers=WORKERS, sampler=sampler, drop_last=True
    )


def _draw(dataset, batch_size: int, batches: int, seed: int = 0) -> int:
    from methods.data import model_batch

    loader = _loader(dataset, batch_size, batches, seed)
    return sum(int(model_batch(b)["image"].shape[0]) for b in loader)  # normalised as the loop does


def _steady_rate(dataset, batch_size: int, seed: int = 0) -> float:
    """Samples/s of one loader from the end of batch STEADY_WARMUP to its last batch."""
    import time

    from methods.data import model_batch

    start, seen = 0.0, 0
    for i, batch in enumerate(_loader(dataset, batch_size, STEADY_BATCHES, seed)):
        n = int(model_batch(batch)["image"].shape[0])
        if i == STEADY_WARMUP - 1:
            start = time.perf_counter()
        elif i >= STEADY_WARMUP:
            seen += n
    return seen / (time.perf_counter() - start)


def _record_steady(benchmark, dataset, batch_size: int) -> None:
    rates = []
    benchmark.pedantic(lambda: rates.append(_steady_rate(dataset, batch_size)), rounds=3, iterations=1)
    benchmark.extra_info["steady_samples_per_s"] = [round(r, 1) for r in rates]
    benchmark.extra_info["steady_samples_per_s_best"] = round(max(rates), 1)
    benchmark.extra_info["load_average"] = [round(x, 2) for x in os.getloadavg()]


@pytest.mark.benchmark(group="input-pipeline-paper-steady")
def test_streamed_pipeline_steady_state(benchmark, paper):
    config, streamed, _ = paper
    _record_steady(benchmark, streamed, config.batch_size)


@pytest.mark.benchmark(group="input-pipeline-paper-steady")
def test_cached_pipeline_steady_state_reference(benchmark, paper):
    config, _, cached = paper
    _record_steady(benchmark, cached, config.batch_size)


def _record(benchmark, samples: int) -> None:
    benchmark.extra_info["samples_per_round"] = samples
    benchmark.extra_info["samples_per_s_best_round"] = round(samples / benchmark.stats.stats.min, 1)
    benchmark.extra_info["load_average"] = [round(x, 2) for x in os.getloadavg()]


@pytest.mark.benchmark(group="input-pipeline-paper")
def test_streamed_pipeline(benchmark, paper):
    config, streamed, _ = paper
    n = benchmark.pedantic(lambda: _draw(streamed, config.batch_size, BATCHES), rounds=3, iterations=1)
    assert n == config.batch_size * BATCHES
    _record(benchmark, n)


@pytest.mark.benchmark(group="input-pipeline-paper")
def test_cached_pipeline_reference(benchmark, paper):
    config, _, cached = paper
    n = benchmark.pedantic(lambda: _draw(cached, config.batch_size, BATCHES), rounds=3, iterations=1)
    assert n == config.batch_size * BATCHES
    _record(benchmark, n)


@pytest.mark.benchmark(group="input-item-paper")
def test_streamed_item_one_process(benchmark, paper):
    """One item drawn in this process (read, render, labels, the uint8 planes), for the profile."""
    _, streamed, _ = paper
    for i in range(len(streamed)):
        streamed[i]  # the canvas tiles are warm, as in a worker after its first batches
    benchmark.pedantic(lambda: [streamed[i] for i in range(len(streamed))], rounds=3, iterations=1)
    _record(benchmark, len(streamed))


def _cycled_cache(adapter_samples, count: int, folder: Path) -> Path:
    """A parsed-sample cache of `count` samples: the given ones over and over, new scene ids."""
    from bench.core.sample_cache import SampleCacheWriter

    writer = SampleCacheWriter(folder, "generated")
    for i in range(count):
        s = adapter_samples[i % len(adapter_samples)]
        writer.add(dataclasses.replace(s, split="train", scene_id=f"{i // len(adapter_samples)}-{s.scene_id}"))
    writer.finish({})
    return folder


@pytest.mark.benchmark(group="input-memory")
def test_pipeline_memory_does_not_grow_with_the_split(benchmark, paper, embedded_root, tmp_path_factory):
    """Peak summed PSS of the pipeline on 2,000 and 200,000 samples, the same number of batches."""
    from bench.datasets import open_dataset
    from bench.training.pipeline_check import run_pipeline
    from methods.data import StreamedFeatures

    config, streamed, _ = paper
    source = [*open_dataset("argoverse1", None, "train").samples(), *open_dataset("argoverse1", None, "val").samples()]
    inputs = streamed.inputs
    results = {}

    def measure():
        for n in MEMORY_SIZES:
            folder = _cycled_cache(source, n, tmp_path_factory.mktemp(f"samples-{n}") / "cache")
            ds = StreamedFeatures(inputs.over(folder))
            results[n] = run_pipeline(
                ds, batch_size=config.batch_size, workers=WORKERS, seed=0, steps=MEMORY_BATCHES, report_at=()
            )
            results[n]["cache_mb"] = round(sum(p.stat().st_size for p in folder.iterdir()) / 2**20, 1)
        return results

    benchmark.pedantic(measure, rounds=1, iterations=1)
    small, large = (results[n] for n in MEMORY_SIZES)
    for n in MEMORY_SIZES:
        benchmark.extra_info[f"n{n}"] = {
            k: results[n][k] for k in ("peak_pss_mb", "peak_rss_mb", "samples_per_s", "cache_mb")
        }
    benchmark.extra_info["load_average"] = [round(x, 2) for x in os.getloadavg()]
    # 100 x the samples: the offset tables (28 B a sample) and the sampler's index list (in
    # the main process) grow, a few tens of MB at most; a per-sample copy would be GBs
    assert large["peak_pss_mb"] - small["peak_pss_mb"] < 64, (small, large)
    assert np.isfinite(large["samples_per_s"])
