"""`cache du` and `cache gc` (issue 21, section 2): what the shared caches and the run store
hold, and reclaiming it without touching what the suite did not create."""

from __future__ import annotations

import itertools
import json
import os
import time

import pytest


@pytest.fixture
def store(embedded_root, tmp_path, monkeypatch):
    """This test's cache root with one shared feature cache (4 samples), a run whose view
    links to it, a second shared cache no run uses, a user's folder among the shared caches
    and one in the run store. Returns (runs folder, used cache, unused cache, the user's)."""
    from bench.core.outputs import write_marker
    from bench.datasets import open_dataset
    from bench.inputs.feature_cache import build_feature_cache
    from bench.inputs.raster import Rasterizer, get_raster_config
    from bench.inputs.shared_features import ensure_shared_cache, features_root, write_view

    monkeypatch.setenv("TRAJSET_BENCH_CACHE", str(tmp_path / "cache"))
    val = open_dataset("argoverse1", embedded_root / "argoverse1", "val")

    def build(out):
        build_feature_cache(
            itertools.islice(val.samples(), 4),
            out,
            rasterizer=Rasterizer(get_raster_config("tiny"), val.load_map),
            future_steps=val.protocol.future_steps,
        )

    used, unused = features_root() / "used", features_root() / "unused"
    for folder in (used, unused):
        assert ensure_shared_cache(folder, build)
    runs = tmp_path / "runs"
    run = runs / "r1"
    run.mkdir(parents=True)
    write_marker(run, "run")
    write_view(run / "features" / "val", used)
    mine = features_root() / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("a user's file")
    (runs / "elsewhere").mkdir()
    return runs, used, unused, mine


def _age(paths, days):
    then = time.time() - days * 86400
    for path in paths:
        os.utime(path, (then, then), follow_symlinks=False)


def test_du_lists_each_cache_and_run(store, cli_json):
    runs, used, unused, mine = store
    doc = cli_json(["cache", "du", "--runs", str(runs), "--json"])
    kinds = {e["path"]: (e["kind"], e["runs_using"]) for e in doc["entries"]}
    assert kinds[str(used)] == ("shared_features", 1) and kinds[str(unused)] == ("shared_features", 0)
    assert kinds[str(mine)][0] == "foreign" and kinds[str(runs / "r1")][0] == "run"
    by = {e["path"]: e["bytes"] for e in doc["entries"]}
    rasters = (used / "rasters.u8").stat().st_size
    assert by[str(used)] >= rasters and by[str(runs / "r1")] < by[str(used)]  # a view costs links, not rasters
    assert doc["total"] == sum(doc["totals"].values())


def test_gc_removes_only_the_old_and_only_the_suites(store, cli_json):
    from bench.inputs.shared_features import lock_path

    runs, used, unused, mine = store
    assert cli_json(["cache", "gc", "--runs", str(runs), "--older-than", "1", "--json"])["removed"] == []  # all new
    _age([lock_path(used), used, lock_path(unused), unused, mine, runs / "r1", *(runs / "r1").iterdir()], 3)
    dry = cli_json(["cache", "gc", "--runs", str(runs), "--older-than", "1", "--dry-run", "--json"])
    assert sorted(e["path"] for e in dry["removed"]) == sorted([str(used), str(unused), str(runs / "r1")])
    assert used.is_dir() and unused.is_dir() and (runs / "r1").is_dir()  # a dry run removes nothing
    keep = cli_json(["cache", "gc", "--runs", str(runs), "--older-than", "1", "--keep-runs", "--json"])
    assert [e["path"] for e in keep["removed"]] == [str(unused)]  # the run's cache stays with it
    assert not unused.exists() and used.is_dir() and (runs / "r1").is_dir()
    full = cli_json(["cache", "gc", "--runs", str(runs), "--older-than", "1", "--json"])
    assert sorted(e["path"] for e in full["removed"]) == sorted([str(used), str(runs / "r1")])
    assert sorted(full["not_ours"]) == sorted([str(mine), str(runs / "elsewhere")])
    assert (mine / "notes.txt").read_text() == "a user's file" and (runs / "elsewhere").is_dir()
    assert sorted(p.name for p in used.parent.iterdir()) == ["mine"]  # the removed caches' locks too


@pytest.fixture
def cli_json(capsys):
    from bench.cli.main import main

    def run(argv):
        assert main(argv) == 0, capsys.readouterr().err
        return json.loads(capsys.readouterr().out)

    return run
