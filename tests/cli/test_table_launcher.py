"""`table residuals --launcher local --jobs 2` (12 MultiPath runs as submitit LocalExecutor
jobs) gives the same cells as inline: the launcher changes where a run trains, not what."""

from __future__ import annotations

import pytest

from bench.cli.main import main


@pytest.mark.slow
def test_residuals_through_the_local_launcher_equal_inline(embedded_root, tmp_path, capsys):
    texts = []
    for name, launcher in (("inline", []), ("local", ["--launcher", "local", "--jobs", "2"])):
        out, runs = tmp_path / f"out-{name}", tmp_path / f"runs-{name}"
        assert main(["table", "residuals", "--out", str(out), "--runs", str(runs), *launcher]) == 0
        texts.append((out / "table_residuals.csv").read_text())
    capsys.readouterr()
    inline, local = texts
    assert local == inline
