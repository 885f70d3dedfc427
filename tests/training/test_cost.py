"""The cost before the work: GPU-hours from a gpu_check record or the paper's 300 ms per
batch of 32 on 4 GPUs, the shared caches' disk from the raster geometry, hand-computed."""

from __future__ import annotations

import json
from dataclasses import replace

import pytest

from bench.core.errors import BenchError
from bench.training.cost import PAPER_STEP_S, estimate, format_estimate, step_rate
from bench.training.store import ensure_run
from methods.config import make_config

TINY = make_config("covernet", name="cost-test", raster="tiny", hidden=64, epochs=1, set_epsilon_m=3.0)


def test_the_paper_rate_is_300_ms_per_batch_of_32_on_4_gpus(tmp_path):
    rate = step_rate(None)
    assert PAPER_STEP_S == 0.3 and rate.gpu_s_per_sample == pytest.approx(0.3 * 4 / 32)
    assert "300 ms per batch of 32 on 4 GPUs" in rate.source


def test_a_gpu_check_record_gives_the_measured_rate(tmp_path):
    path = tmp_path / "gpu_check.json"
    path.write_text(json.dumps({"gpu": "NVIDIA H100", "train_step_s": {"fp32": 0.16, "bf16": 0.08}, "batch": 32}))
    rate = step_rate(path, "bf16")
    assert rate.gpu_s_per_sample == pytest.approx(0.08 / 32) and "NVIDIA H100" in rate.source
    with pytest.raises(BenchError, match="no such file"):
        step_rate(tmp_path / "missing.json")
    path.write_text("{}")
    with pytest.raises(BenchError, match="unreadable"):
        step_rate(path)


def test_paper_size_estimate_is_samples_times_epochs_times_rate(tmp_path):
    config = make_config("covernet", name="p", raster="paper", epochs=20, set_epsilon_m=3.0, inputs="streamed")
    rate = step_rate(None)
    est = estimate([(config, tmp_path / "av1"), (config, tmp_path / "av1")], store=tmp_path / "runs", rate=rate)
    (run,) = est.runs  # the same run twice is one run, one job
    assert run.train_samples == 205_942 and run.epochs == 20 and not run.stored and est.jobs == 1
    assert run.gpu_hours == pytest.approx(205_942 * 20 * 0.0375 / 3600)  # 42.9 GPU-h
    (cache,) = est.caches  # streamed: the val cache only, 400 x 400 x 3 bytes a sample
    assert (cache.split, cache.samples, cache.bytes) == ("val", 39_472, 39_472 * 480_000)
    cached = replace(config, inputs="cached", seed=1)
    both = estimate([(config, tmp_path / "av1"), (cached, tmp_path / "av1")], store=tmp_path / "runs", rate=rate)
    assert [c.split for c in both.caches] == ["val", "train"], "two runs share the val cache"


def test_stored_runs_cost_nothing_and_lend_their_sample_counts(embedded_root, tmp_path):
    store = tmp_path / "runs"
    ensure_run(TINY, store=store)
    other = replace(TINY, seed=1, epochs=3)
    est = estimate([(TINY, None), (other, None)], store=store, rate=step_rate(None))
    stored, todo = est.runs
    assert stored.stored and stored.gpu_hours == 0.0 and est.jobs == 1
    assert todo.train_samples == 200 and todo.gpu_hours == pytest.approx(200 * 3 * 0.0375 / 3600)
    text = format_estimate(est)
    assert "in the store" in text and "to train: 1 of 2 runs" in text and "jobs: 1" in text
