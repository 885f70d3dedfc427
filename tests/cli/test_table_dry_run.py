"""`table NAME --dry-run` lists the runs, GPU-hours, disk and jobs, and trains and writes nothing."""

from __future__ import annotations

import hashlib
from pathlib import Path

from bench.cli.main import main


def _snapshot(root: Path) -> dict[str, str]:
    """Every file under `root` (its path and a hash of its bytes) and every folder."""
    return {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest() if p.is_file() else "dir"
        for p in sorted(root.rglob("*"))
    }


def test_dry_run_prints_the_cost_and_writes_nothing(tmp_path, monkeypatch, capsys):
    cache = tmp_path / "cache"
    (cache / "runs").mkdir(parents=True)
    (cache / "runs" / "keep.txt").write_text("a user's file\n")
    out = tmp_path / "out"
    out.mkdir()
    monkeypatch.setenv("TRAJSET_BENCH_CACHE", str(cache))
    monkeypatch.delenv("TRAJSET_BENCH_RUNS", raising=False)
    before = _snapshot(tmp_path)
    args = ["table", "main", "--profile", "paper", "--dry-run", "--datasets", "argoverse1", "--out", str(out)]
    assert main(args) == 0
    text = capsys.readouterr().out
    assert _snapshot(tmp_path) == before, "a dry run writes nothing: no dataset, no store, no output"
    assert text.count("  to train  ") == 8 and "jobs: 8" in text
    assert "the paper's ~300 ms per batch of 32 on 4 GPUs" in text
    # at the real size: 8 runs x 205,942 samples x 20 epochs x 37.5 GPU-ms; the val cache 39,472 x 480 KB
    assert "to train: 8 of 8 runs, 343.2 GPU-h" in text and "disk for the feature caches: 18.9 GB" in text
