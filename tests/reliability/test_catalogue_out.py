"""Catalogue, outputs (issue 19, section 4 and its messages): nothing of a user's overwritten,
nothing partial.

- `eval --write-submission` replaces only a submission the suite wrote (parquet metadata);
- `data generate` over a folder of the suite's refuses a file a user added (or changed), and
  says what it replaced;
- a table's CSV, per-sample errors and PNG (a figure's CSV and PNG) are one unit: a refused
  write leaves every earlier output as it was, on one line naming the file;
- an empty nuScenes table is named, not the intact file that refers into it;
- `--workers` out of range is refused on the nuScenes path as on the others.

Every case runs the real command and checks the catalogue guarantees (conftest.py).
"""

from __future__ import annotations

import errno
import json
import os
import shutil
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from matplotlib.figure import Figure

from adapters.argoverse2_submission import SUITE_METADATA_KEY, write_av2_submission
from bench.core.outputs import write_marker
from tests.reliability.conftest import Snapshot, assert_success, assert_user_error, copy_nuscenes_tables

EVAL_AV2 = ["eval", "--dataset", "argoverse2", "--method", "cv", "--dac", "off"]
TABLE = ["table", "main", "--datasets", "argoverse1", "--methods", "cv"]
ENOSPC = OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))


# --- eval --write-submission -------------------------------------------------------------------


def _av2_parquet(path: Path) -> None:
    """A valid AV2 challenge submission written by av2 itself, as a user would have one."""
    from av2.datasets.motion_forecasting.eval.submission import ChallengeSubmission

    traj = np.zeros((6, 60, 2))
    ChallengeSubmission(predictions={"s1": (np.full(6, 1 / 6), {"t1": traj})}).to_parquet(path)


@pytest.mark.parametrize("kind", ["text", "av2-parquet"])
def test_write_submission_refuses_a_file_the_suite_did_not_write(kind, cli, tmp_path, embedded_root):
    out = tmp_path / "mine.parquet"
    if kind == "text":
        out.write_text("my own results\n")
    else:
        _av2_parquet(out)
    snap = Snapshot(tmp_path)
    result = cli([*EVAL_AV2, "--write-submission", out])
    assert_user_error(result, str(out), "--write-submission", "trajset-bench did not write")
    assert result.out == ""  # refused before any work
    snap.assert_unchanged()


def test_write_submission_replaces_its_own_and_av2_reads_it(cli, tmp_path, embedded_root):
    from av2.datasets.motion_forecasting.eval.submission import ChallengeSubmission

    out = tmp_path / "cv.parquet"
    write_av2_submission(out, {"s1": ("t1", np.zeros((6, 60, 2)), np.full(6, 1 / 6))})  # an earlier one of ours
    assert SUITE_METADATA_KEY in (pq.read_schema(out).metadata or {})
    assert_success(cli([*EVAL_AV2, "--write-submission", out, "--json"]))
    assert SUITE_METADATA_KEY in (pq.read_schema(out).metadata or {})
    assert len(ChallengeSubmission.from_parquet(out).predictions) == 75  # replaced; av2's own reader reads it
    assert [p.name for p in tmp_path.iterdir()] == ["cv.parquet"]


# --- data generate over a folder of the suite's --------------------------------------------------


@pytest.fixture
def town(embedded_root: Path, tmp_path: Path) -> Path:
    """A user's copy of the embedded town (a folder the suite wrote, its marker copied too);
    hard links make it fast, so a case that changes a file writes a new one."""
    return Path(shutil.copytree(embedded_root, tmp_path / "town", symlinks=True, copy_function=os.link))


def _rewrite(path: Path, text: str) -> None:
    path.unlink()  # the copy's files are links to the session's embedded dataset
    path.write_text(text)


GENERATE_AV1 = ["data", "generate", "--dataset", "argoverse1", "--train", "2", "--out"]


@pytest.mark.parametrize(
    ("change", "needle"),
    [
        (lambda town: (town / "notes.txt").write_text("mine\n"), "first: notes.txt"),
        (lambda town: (town / "argoverse2" / "my_eval.csv").write_text("a,b\n"), "first: argoverse2/my_eval.csv"),
        (lambda town: _rewrite(town / "trajset_embedded.json", "{}\n"), "trajset_embedded.json changed"),
    ],
    ids=["added-top", "added-inside", "changed"],
)
def test_generate_refuses_a_suite_folder_holding_a_users_file(change, needle, cli, town, tmp_path):
    change(town)
    snap = Snapshot(tmp_path)
    assert_user_error(cli([*GENERATE_AV1, town]), str(town), needle)
    snap.assert_unchanged()


def test_generate_says_what_it_replaces(cli, town, tmp_path):
    result = cli([*GENERATE_AV1, town])
    assert_success(result)
    lines = result.err.strip("\n").split("\n")
    assert len(lines) == 1 and lines[0].startswith(f"replaced {town}, which held "), result.err
    assert "argoverse2/" in lines[0] and "nuscenes/" in lines[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["town"]  # no temporary sibling left
    (town / "notes.txt").write_text("mine\n")  # the new tree records its files too
    assert_user_error(cli([*GENERATE_AV1, town]), "first: notes.txt")


# --- a table's outputs are one unit ------------------------------------------------------------------


def _full_disk_png(monkeypatch: pytest.MonkeyPatch) -> None:
    """matplotlib's PNG write fails as a full disk does: part of the file, then ENOSPC."""

    def savefig(self: Figure, fname: object, *args: object, **kwargs: object) -> None:
        Path(str(fname)).write_bytes(b"\x89PNG\r\n")
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(Figure, "savefig", savefig)


def _earlier(out: Path, *names: str) -> None:
    """Earlier outputs of the suite's in `out`, a marked tables folder, distinguishable from new ones."""
    out.mkdir()
    write_marker(out, "tables")
    for name in names:
        (out / name).write_bytes(b"\x89PNG earlier\n" if name.endswith(".png") else b"earlier\n")


def test_table_png_on_a_full_disk_leaves_the_earlier_outputs(cli, tmp_path, monkeypatch, embedded_root):
    out = tmp_path / "tables"
    _earlier(out, "table_main.csv", "table_main.per_sample.npz", "table_main.png")
    snap = Snapshot(tmp_path)
    _full_disk_png(monkeypatch)
    result = cli([*TABLE, "--out", out])
    assert_user_error(result, str(out / "table_main.png"), "No space left on device")
    assert result.out == ""  # the CSV is printed only once the unit is written
    snap.assert_unchanged()


def test_table_png_on_a_full_disk_creates_nothing(cli, tmp_path, monkeypatch, embedded_root):
    _full_disk_png(monkeypatch)
    assert_user_error(cli([*TABLE, "--out", tmp_path / "new" / "tables"]), "table_main.png", "No space left")
    assert list(tmp_path.iterdir()) == []


def test_table_failed_rename_puts_the_earlier_outputs_back(cli, tmp_path, monkeypatch, embedded_root):
    """The CSV is renamed last: a folder that refuses it (made read-only under the command)
    has already taken the new PNG and per-sample file, which are put back."""
    out = tmp_path / "tables"
    _earlier(out, "table_main.csv", "table_main.per_sample.npz", "table_main.png")
    snap = Snapshot(tmp_path)
    real_replace = os.replace

    def refuse_csv(src: object, dst: object) -> None:
        if Path(str(dst)).name == "table_main.csv":
            raise PermissionError(errno.EACCES, os.strerror(errno.EACCES), str(dst))
        real_replace(src, dst)  # type: ignore[arg-type]

    monkeypatch.setattr(os, "replace", refuse_csv)
    assert_user_error(cli([*TABLE, "--out", out]), str(out / "table_main.csv"), "Permission denied")
    snap.assert_unchanged()


def test_figure_png_on_a_full_disk_leaves_the_earlier_outputs(tmp_path, monkeypatch):
    """`write_figure` (what `table sets|dac|...` writes with) on a real figure of two tiny sets
    drawn by `bench.paper.drawing`; computing a whole figure for the CLI would take seconds."""
    from bench.core.errors import OutputError
    from bench.paper.drawing import plot_sets
    from bench.paper.figures import FigureResult, write_figure
    from bench.paper.specs import SETS

    sets = [("a", np.zeros((2, 12, 2))), ("b", np.ones((3, 12, 2)))]
    result = FigureResult(SETS, ("label", "size"), [{"label": "a", "size": 2}], lambda p: plot_sets(sets, SETS, p))
    out = tmp_path / "figures"
    csv_path, png_path = write_figure(result, out)  # the unit without a failure, in a new marked folder
    assert sorted(p.name for p in out.iterdir()) == [".trajset-bench.json", "fig_sets.csv", "fig_sets.png"]
    csv_path.write_text("earlier\n")
    snap = Snapshot(tmp_path)
    _full_disk_png(monkeypatch)
    with pytest.raises(OutputError) as exc:
        write_figure(result, out)
    line = exc.value.one_line()
    assert str(png_path) in line and "No space left on device" in line and "\n" not in line
    snap.assert_unchanged()


def test_table_and_figure_write_their_units(cli, tmp_path, embedded_root):
    """Without a failure every file of the unit is there, in a new marked folder, nothing beside."""
    out = tmp_path / "out"
    assert_success(cli([*TABLE, "--out", out]))
    names = sorted(p.name for p in out.iterdir())
    assert names == [".trajset-bench.json", "table_main.csv", "table_main.per_sample.npz", "table_main.png"]
    assert_success(cli([*TABLE, "--out", out]))  # and replaces it
    assert sorted(p.name for p in out.iterdir()) == names


# --- nuScenes: an empty table is named ---------------------------------------------------------------


@pytest.mark.parametrize(
    ("table", "needle"),
    [("sample_annotation", "instances the split file lists"), ("instance", "sample_annotation.json refer to it")],
)
def test_nuscenes_empty_table_is_named(table, needle, cli, tmp_path, embedded_root):
    root = copy_nuscenes_tables(embedded_root / "nuscenes", tmp_path / "nus")
    (root / "v1.0-mini" / f"{table}.json").write_text("[]\n")
    snap = Snapshot(root)
    argv = ["eval", "--dataset", "nuscenes", "--dataroot", root, "--method", "cv", "--dac", "off"]
    line = assert_user_error(cli(argv), f"{table}.json: holds no records", needle)
    assert "prediction_scenes.json" not in line  # the empty table is named, not the split file
    snap.assert_unchanged()


def test_nuscenes_empty_annotation_table_in_the_api(tmp_path, embedded_root):
    """The same message where a program opens the split itself."""
    from bench.core.errors import DataFormatError
    from bench.datasets import open_dataset

    root = copy_nuscenes_tables(embedded_root / "nuscenes", tmp_path / "nus")
    (root / "v1.0-mini" / "sample_annotation.json").write_text(json.dumps([]))
    adapter = open_dataset("nuscenes", root, "mini_val")
    with pytest.raises(DataFormatError, match="sample_annotation.json: holds no records"):
        adapter.scene_ids()


# --- --workers on the nuScenes path ------------------------------------------------------------------


@pytest.mark.parametrize("workers", ["0", "-1", "100000", "two"])
@pytest.mark.parametrize("what", ["method", "submission"])
def test_nuscenes_workers_out_of_range(what, workers, cli, tmp_path, embedded_root):
    sub = tmp_path / "sub.json"
    sub.write_text("[]\n")
    snap = Snapshot(tmp_path)
    scored = ["--method", "cv"] if what == "method" else ["--submission", sub]
    assert_user_error(cli(["eval", "--dataset", "nuscenes", *scored, "--workers", workers]), "--workers", workers)
    snap.assert_unchanged()


@pytest.mark.parametrize("workers", [0, -3, 100_000, 1.5, True])
def test_nuscenes_workers_out_of_range_in_the_api(workers, embedded_root):
    """Where a program reads the split itself: refused before anything forks, on a warm cache too."""
    from bench.core.errors import BenchError
    from bench.datasets import open_dataset

    adapter = open_dataset("nuscenes")
    with pytest.raises(BenchError, match="workers must be"):
        next(adapter.samples(workers))
    with pytest.raises(BenchError, match="workers must be"):
        adapter.sample_cache_folder(workers)
