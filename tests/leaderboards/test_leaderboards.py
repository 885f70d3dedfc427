"""Leaderboards: one format for every table, transcribed and computed rows told apart, the
stored files are what `leaderboard build` makes of the stored CSVs, real rows are added,
kept and replaced, and foreign files are refused."""

from __future__ import annotations

import csv
import io

import pytest

from bench.cli.main import main
from bench.core.errors import DataFormatError, OutputError
from bench.leaderboards import boards as leaderboards
from bench.paper.specs import MAIN, TABLES, TEST
from bench.paper.tables import build_table, format_rows


def _rows(text: str) -> list[dict[str, str]]:
    return list(csv.DictReader(io.StringIO(text)))


@pytest.mark.parametrize("name", list(TABLES))
def test_the_stored_leaderboard_is_what_build_makes_of_the_stored_csvs(name, embedded_root):
    spec = TABLES[name]
    path = leaderboards.leaderboard_path(spec)
    stored = leaderboards.read(path, spec)
    rebuilt = leaderboards.build(spec, existing=stored)
    assert path.read_text() == leaderboards.format_csv(leaderboards.columns(spec), rebuilt), (
        f"{path} is stale: run `trajset-bench leaderboard build {name} --update-goldens`"
    )
    kinds = {r["kind"] for r in stored}
    assert kinds == {"transcribed", "computed"}
    assert all(r["data"] == "paper" and r["data_id"] == "paper" for r in stored if r["kind"] == "transcribed")
    assert all(r["data"] in ("embedded", "real") and len(r["data_id"]) == 12 for r in stored if r["kind"] == "computed")


def test_transcribed_rows_carry_the_papers_values_and_the_published_sources():
    main_rows = leaderboards.transcribed_rows(MAIN)
    assert len(main_rows) == 20  # 10 rows x (Argoverse val, nuScenes val)
    cv_av = next(r for r in main_rows if r["method"] == "cv" and r["dataset"] == "argoverse1")
    assert (cv_av["minADE5"], cv_av["MR5_2m"], cv_av["samples"]) == ("2.33", "0.77", "39472")
    assert {r["samples"] for r in main_rows if r["dataset"] == "nuscenes"} == {"9041"}
    test_rows = {r["label"]: r for r in leaderboards.transcribed_rows(TEST)}
    assert set(test_rows) == {"CV", "LSTM ED", "VectorNet", "MFP", "MultiPath*", "CoverNet*"}
    assert test_rows["VectorNet"]["source"].startswith("published by Gao et al., VectorNet")
    # VectorNet's own test table has K = 1 only: its minADE6 is the seed paper's quote
    assert "; minADE6: quoted by the seed paper" in test_rows["VectorNet"]["source"]
    # the quoted CV is the Argoverse paper's (mean observed velocity), not the suite's `cv`
    assert "the Argoverse paper's CV" in test_rows["CV"]["source"]
    assert "not trajset-bench's `cv`" in test_rows["CV"]["source"]
    assert "minADE6:" not in test_rows["CV"]["source"]  # both its cells say the same
    assert test_rows["MultiPath*"]["source"].startswith("transcribed from the paper")
    assert test_rows["MFP"]["minADE1"] == "" and test_rows["MFP"]["minADE6"] == "1.40"
    assert {r["samples"] for r in test_rows.values()} == {"78143"}


def test_ranks_are_competition_ranks_and_rows_without_the_metric_come_last():
    rows = [{"label": x, "m": v} for x, v in (("a", "2.0"), ("b", ""), ("c", "1.0"), ("d", "2.0"), ("e", "3"))]
    assert [(rank, r["label"]) for rank, r in leaderboards.ranked(rows, "m")] == [
        (1, "c"),
        (2, "a"),
        (2, "d"),
        (4, "e"),
        (None, "b"),
    ]


def _real_cv_csv(tmp_path, embedded_root, name="real_main.csv"):
    """CV's main-table rows on data given as a dataroot (so `real`): the embedded Argoverse 1.1 files."""
    rows = build_table(MAIN, ["argoverse1"], {"argoverse1": str(embedded_root / "argoverse1")}, {}, rows=[MAIN.rows[0]])
    path = tmp_path / name
    path.write_text(format_rows(MAIN, rows))
    return path, rows


def test_real_rows_are_added_kept_on_rebuild_and_replaced_not_duplicated(tmp_path, embedded_root, capsys):
    """Beside the stored board's own real rows (kept on a first build into a new folder), the
    added row appears once, survives a rebuild, and a changed CSV replaces it."""
    path, rows = _real_cv_csv(tmp_path, embedded_root)
    out = tmp_path / "boards"
    stored_real = [r for r in leaderboards.read(leaderboards.leaderboard_path(MAIN), MAIN) if r["data"] == "real"]

    def added(board):
        return [r for r in board if r["data"] == "real" and r["data_id"] == rows[0]["data_id"]]

    assert main(["leaderboard", "build", "main", "--add", str(path), "--out", str(out)]) == 0
    board = leaderboards.read(out / "table_main.csv", MAIN)
    real = added(board)
    assert len(real) == 1 and real[0]["kind"] == "computed"
    assert len([r for r in board if r["data"] == "real"]) == len(stored_real) + 1
    assert real[0]["data_id"] != next(r["data_id"] for r in board if r["data"] == "embedded")
    assert main(["leaderboard", "build", "main", "--out", str(out)]) == 0  # a rebuild keeps it
    assert len(added(leaderboards.read(out / "table_main.csv", MAIN))) == 1
    changed = path.read_text().replace(f"{rows[0]['minADE5']:.4f}", "9.9999")
    path.write_text(changed)
    assert main(["leaderboard", "build", "main", "--add", str(path), "--out", str(out)]) == 0
    (again,) = added(leaderboards.read(out / "table_main.csv", MAIN))
    assert again["minADE5"] == "9.9999"
    assert "wrote" in capsys.readouterr().err


def test_add_refuses_embedded_rows_rows_without_data_id_and_other_tables(tmp_path, embedded_root, capsys):
    embedded = tmp_path / "embedded.csv"
    embedded.write_text((leaderboards.RESULTS_DIR / "embedded" / "table_main.csv").read_text())
    with pytest.raises(DataFormatError, match="--add takes real-data rows only"):
        leaderboards.build(MAIN, added=[embedded])
    path, _ = _real_cv_csv(tmp_path, embedded_root)
    stripped = _rows(path.read_text())
    for r in stripped:
        r["data_id"] = ""
    no_id = tmp_path / "no_id.csv"
    no_id.write_text(leaderboards.format_csv(list(stripped[0]), stripped))
    with pytest.raises(DataFormatError, match="no_id.csv.*no data_id"):
        leaderboards.build(MAIN, added=[no_id])
    code = main(["leaderboard", "build", "test", "--add", str(path), "--out", str(tmp_path / "b")])
    assert code == 2 and "holds rows of table 'main', which is not being built" in capsys.readouterr().err


def test_foreign_files_are_refused_by_name(tmp_path):
    foreign = tmp_path / "notes.csv"
    foreign.write_text("a,b\n1,2\n")
    with pytest.raises(DataFormatError, match="notes.csv.*not a leaderboard CSV"):
        leaderboards.read(foreign, MAIN)
    with pytest.raises(OutputError, match="notes.csv.*not a trajset-bench leaderboard"):
        leaderboards.write(foreign, MAIN, [])
    assert foreign.read_text() == "a,b\n1,2\n"
    other = tmp_path / "test.csv"
    leaderboards.write(other, TEST, leaderboards.transcribed_rows(TEST))
    with pytest.raises(DataFormatError, match="holds rows of table 'table_test', not table_main"):
        leaderboards.read(other, MAIN)


def test_show_prints_every_block_ranked(capsys, embedded_root):
    assert main(["leaderboard", "show", "test"]) == 0
    out = capsys.readouterr().out
    assert "ranked by minADE6" in out and "argoverse1 test, the paper's data (78,143 samples)" in out
    assert "| 1 | VectorNet |" in out and "published: Gao et al., VectorNet (CVPR 2020)" in out
    assert "the embedded generated dataset (100 samples" in out
