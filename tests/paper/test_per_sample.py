"""Per-sample errors: the scorer keeps the values whose means are its metrics, the tables
store them beside their CSVs (`bench.paper.per_sample`) without moving any number, and the
intervals come after the existing columns."""

from __future__ import annotations

import csv
import io

import numpy as np
import pytest

from bench.cli.main import main
from bench.core.errors import DataFormatError
from bench.core.scoring import Scorer
from bench.leaderboards import boards as leaderboards
from bench.paper import per_sample
from bench.paper.specs import MAIN, PER_SAMPLE, TEST
from bench.paper.tables import build_table, format_rows
from tests.core.test_scoring import HalfPlaneMap, batch, dac


def test_the_scorers_per_sample_values_give_its_metrics_bit_for_bit():
    rng = np.random.default_rng(4)
    scorer = Scorer(drivable=HalfPlaneMap(), mean_distance_ks=(5,))
    keys = []
    for b in (5, 1, 11):  # batches of several sizes: the means are over the concatenation
        traj, probs, gt, valid = batch(rng, b=b)
        names = [f"s{len(keys) + i}" for i in range(b)]
        keys += names
        diag = {"residual_l1": rng.random(b)}
        scorer.add(traj, probs, gt, gt_valid=valid, dac_inputs=dac(traj), diagnostics=diag, keys=names)
    result = scorer.result(dataset="toy", split="val", method="m")
    assert result.per_sample is not None and result.per_sample.keys == tuple(f"s{i}" for i in range(17))
    values = result.per_sample.values
    metrics = {k: v for k, v in result.metrics.items() if k != "samples"}
    assert set(values) == set(metrics)
    for key, value in metrics.items():
        assert float(values[key].mean()) == value, key  # exact, not approximately
        assert values[key].shape == (17,) and not values[key].flags.writeable
    assert set(np.unique(values["MissRate_5_2"])) <= {0.0, 1.0} and set(np.unique(values["DAC_1"])) <= {0.0, 1.0}


def test_repeated_sample_keys_are_numbered_in_scoring_order():
    assert per_sample.sample_ids(["a", "b", "a", "a"]) == ("a", "b", "a#2", "a#3")


def test_table_per_sample_file_gives_the_csvs_numbers_exactly(embedded_root, tmp_path):
    """The aggregates are untouched (the goldens' numbers) and the stored per-sample means are
    exactly the unformatted aggregates, after a round trip through the file."""
    records = build_table(MAIN, ("argoverse1", "nuscenes"), {}, {}, rows=[MAIN.rows[0], MAIN.rows[1]])
    errors = per_sample.from_records(MAIN, records)
    assert [e.key[:3] for e in errors] == [(r["label"], "", r["dataset"]) for r in records]
    path = tmp_path / "table_main.per_sample.npz"
    per_sample.write(path, MAIN.name, [c for c, _ in MAIN.metrics], errors)
    back = {e.key: e for e in per_sample.read(path, MAIN)}
    for record in records:
        e = back[per_sample.row_key(record)]
        assert len(e.sample_ids) == record["samples"] == len(set(e.sample_ids))
        for column, _ in MAIN.metrics:
            assert e.mean(column) == record[column], column
    board = leaderboards.read(leaderboards.leaderboard_path(MAIN), MAIN)
    golden = {(r["label"], r["dataset"]): r for r in board if r["data"] == "embedded"}
    text = format_rows(MAIN, records)
    for row in csv.DictReader(io.StringIO(text)):
        stored = golden[row["label"], row["dataset"]]
        assert all(row[c] == stored[c] for c, _ in MAIN.metrics)


def test_several_seeds_are_stored_and_give_the_seed_mean(embedded_root):
    (record,) = build_table(MAIN, ("argoverse1",), {}, {}, seeds=(0, 1), rows=[MAIN.rows[0]])
    (e,) = per_sample.from_records(MAIN, [record])
    assert e.seeds == (0, 1) and e.values["minADE5"].shape == (2, 100)
    per_seed = np.array([float(v.mean()) for v in e.values["minADE5"]])
    assert e.mean("minADE5") == float(per_seed.mean()) == record["minADE5"]


def test_table_writes_intervals_after_the_existing_columns(embedded_root, tmp_path, capsys):
    code = main(["table", "test", "--methods", "cv", "--out", str(tmp_path)])
    assert code == 0
    capsys.readouterr()
    text = (tmp_path / "table_test.csv").read_text()
    (record,) = build_table(TEST, ("argoverse1",), {}, {}, rows=[TEST.rows[0]])
    plain = format_rows(TEST, [record]).splitlines()
    header, row = text.splitlines()
    # the existing columns keep their text: the new ones follow them
    assert header.startswith(plain[0] + ",") and row.startswith(plain[1].rsplit(",", 0)[0])
    written = next(csv.DictReader(io.StringIO(text)))
    assert written["code_version"] == next(csv.DictReader(io.StringIO("\n".join(plain))))["code_version"]
    low, high = float(written["minADE6_ci_low"]), float(written["minADE6_ci_high"])
    assert low < float(written["minADE6"]) < high
    assert per_sample.read(tmp_path / "table_test.per_sample.npz", TEST)[0].key[0] == "CV (val, not test)"


def test_a_foreign_or_broken_file_is_refused_by_name(tmp_path):
    path = tmp_path / "x.per_sample.npz"
    np.savez(path, format=np.array("something else"), table=np.array("table_main"))
    with pytest.raises(DataFormatError, match="has no format"):
        per_sample.read(path, MAIN)
    path.write_bytes(b"not a zip")
    with pytest.raises(DataFormatError, match=r"x\.per_sample\.npz"):
        per_sample.read(path, MAIN)
    with pytest.raises(DataFormatError, match="of table .table_main., not table_test"):
        per_sample.read(leaderboards.leaderboard_path(MAIN).with_name("table_main.per_sample.npz"), TEST)


def test_stored_per_sample_files_give_their_leaderboard_rows_numbers():
    """Every row of a stored per-sample file is a computed leaderboard row whose numbers it gives."""
    for spec in (MAIN, TEST):
        board = leaderboards.read(leaderboards.leaderboard_path(spec), spec)
        rows = {per_sample.row_key(r): r for r in board if r["kind"] == "computed"}
        stored = per_sample.read(per_sample.per_sample_path(leaderboards.leaderboard_path(spec)), spec)
        assert stored
        for e in stored:
            assert per_sample.matches(e, rows[e.key], [c for c, _ in spec.metrics]), e.key
    assert PER_SAMPLE.startswith("_")  # never a CSV column
