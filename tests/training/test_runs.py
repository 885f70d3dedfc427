"""The run store: a run is trained once per (config, data, code), found again, resumed
when interrupted, and records its provenance; a table row built from a run carries it."""

from __future__ import annotations

import json
from dataclasses import replace

import pytest

from bench.training.store import config_hash, data_identity, ensure_run, is_complete, run_dir_for, run_key
from methods.config import make_config

TINY = make_config("covernet", name="store-test", raster="tiny", hidden=64, epochs=1, set_epsilon_m=3.0)


def test_keys_change_with_config_data_and_code(monkeypatch, tmp_path):
    import bench.training.store

    key = run_key(TINY, None)
    assert key == run_key(TINY, None) and len(key) == 16
    assert run_key(replace(TINY, seed=1), None) != key
    assert run_key(replace(TINY, set_epsilon_m=2.0), None) != key
    assert run_key(TINY, tmp_path) != key  # real data is another identity than the embedded one
    assert data_identity("argoverse1", None)["data"] == "embedded"
    monkeypatch.setattr(bench.training.store, "code_version", lambda: "0" * 16)
    assert run_key(TINY, None) != key
    assert config_hash(TINY) != config_hash(replace(TINY, lr=1e-4))


def test_ensure_run_trains_once_and_records_provenance(embedded_root, tmp_path, monkeypatch):
    import bench.training

    store = tmp_path / "runs"
    run = ensure_run(TINY, store=store)
    assert run == run_dir_for(TINY, None, store) and is_complete(run)
    record = json.loads((run / "run.json").read_text())
    assert record["complete"] is True and record["key"] == run_key(TINY, None)
    assert record["config_hash"] == config_hash(TINY) and record["seed"] == 0
    assert record["samples"] == {"train": 200, "val": 100}
    assert record["code_version"] and record["packages"]["torch"] and record["date"].endswith("Z")
    assert record["data_identity"]["data"] == "embedded" and "weights_origin" in record

    def refuse(*args, **kwargs):
        raise AssertionError("a complete run must not be trained again")

    monkeypatch.setattr(bench.training, "train_run", refuse)
    assert ensure_run(TINY, store=store) == run


def test_an_interrupted_run_is_resumed(embedded_root, tmp_path, monkeypatch):
    import bench.training

    store = tmp_path / "runs"
    config = replace(TINY, epochs=2)
    run = ensure_run(config, store=store)
    (run / "final.pt").unlink()  # as if killed after the last checkpoint
    assert not is_complete(run)
    calls = []
    real = bench.training.train_run

    def spy(*args, **kwargs):
        calls.append(kwargs["resume"])
        return real(*args, **kwargs)

    monkeypatch.setattr(bench.training, "train_run", spy)
    assert ensure_run(config, store=store) == run and calls == [True] and is_complete(run)


def test_a_learned_table_row_comes_from_the_store(embedded_root, tmp_path, monkeypatch):
    from bench.paper import specs, tables

    monkeypatch.setattr(tables, "EMBEDDED_EPOCHS", 1)
    row = specs.Row("CoverNet (eps = 3 m)", "covernet", (("set_epsilon_m", 3.0), ("set_size", None)), "eps=3")
    monkeypatch.setattr(
        tables,
        "row_config",
        lambda r, d, p="embedded", seed=0, overrides=(): replace(
            TINY, name="row-test", dataset=d, seed=seed, **dict(r.params)
        ),
    )
    out = tables.build_table(specs.MAIN, ("argoverse1",), {}, {}, rows=[row], store=tmp_path / "runs")
    (record,) = out
    assert record["method"] == "covernet" and record["set_param"] == "eps=3" and int(record["set_size"]) > 0
    assert record["samples"] == 100 and 0 < record["minADE1"] < 20 and record["run_key"] and record["config_hash"]
    again = tables.build_table(specs.MAIN, ("argoverse1",), {}, {}, rows=[row], store=tmp_path / "runs")
    assert again == out  # found again, scored the same


@pytest.mark.parametrize(
    "config", [TINY, make_config("multipath", name="store-test-mp", raster="tiny", hidden=64, epochs=1, set_size=8)]
)
def test_a_run_scores_through_the_harness_as_evaluate_run_does(config, embedded_root, tmp_path):
    """One contract: the run as a `Method` under `evaluate_method` (rasters drawn from the
    samples) gives `evaluate_run`'s numbers (rasters from the run's cache), the head's
    diagnostics (MultiPath's residual norms) included; both score through one `Scorer`."""
    from bench.datasets import open_dataset
    from bench.evaluation.harness import evaluate_method
    from bench.training import evaluate_run

    run = ensure_run(config, store=tmp_path / "runs")
    adapter = open_dataset("argoverse1", None, "val")
    via_harness = evaluate_method(adapter, "run", method_options={"run_dir": run})
    via_cache = evaluate_run(run)
    for key in ("minADE_1", "minADE_5", "minADE_10", "minFDE_1", "MissRate_5_2", "DAC_1", "DAC_5"):
        assert via_harness.metrics[key] == pytest.approx(via_cache.metrics[key], abs=1e-6), key
    assert via_harness.samples == via_cache.samples == 100
    assert set(via_harness.diagnostics) == set(via_cache.diagnostics)
    assert bool(via_cache.diagnostics) == (config.method == "multipath")
    for key, value in via_cache.diagnostics.items():
        assert via_harness.diagnostics[key] == pytest.approx(value, abs=1e-6), key


def test_runs_train_jobs_at_once_and_are_found_again(embedded_root, tmp_path, monkeypatch):
    """`ensure_runs(jobs=2)` trains the missing runs in 2 spawned processes (a duplicate
    once); the weights agree with a run trained here to rounding (other thread counts), and a
    second call finds every run and trains nothing."""
    import torch

    import bench.training.store
    from bench.training.store import ensure_runs

    store = tmp_path / "runs"
    configs = [replace(TINY, seed=s) for s in (0, 1)]
    ensure_runs([(configs[0], None), (configs[1], None), (configs[0], None)], store=store, jobs=2)
    runs = [run_dir_for(c, None, store) for c in configs]
    assert all(is_complete(r) for r in runs)
    assert [json.loads((r / "run.json").read_text())["seed"] for r in runs] == [0, 1]
    here = ensure_run(configs[1], store=tmp_path / "here")
    a, b = (torch.load(r / "final.pt", weights_only=True)["model"] for r in (runs[1], here))
    assert a.keys() == b.keys() and all(torch.allclose(a[k], b[k], rtol=0, atol=1e-4) for k in a)

    def refuse(*args, **kwargs):
        raise AssertionError("a complete run must not be trained again")

    monkeypatch.setattr(bench.training.store, "ensure_run", refuse)
    ensure_runs([(c, None) for c in configs], store=store, jobs=2)
