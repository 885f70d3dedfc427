"""Tolerance test of the main-results table on the embedded dataset.

`tox -e table_main` regenerates the table into $TABLE_MAIN_CSV and runs this test on it;
without that variable the table is computed here. The golden copy is
results/embedded/table_main.csv; TRAJSET_ACCEPT_GOLDEN=1 rewrites it (never a test).
"""

import csv
import io
import os
from pathlib import Path

from bench.tables import (
    MAIN,
    RESULTS_DIR,
    build_table,
    compare_to_golden,
    format_rows,
    read_csv,
    write_atomic,
)


def computed_rows(embedded_root):
    path = os.environ.get("TABLE_MAIN_CSV")
    if path:
        return read_csv(Path(path))
    text = format_rows(MAIN, build_table(MAIN, ("argoverse1", "nuscenes"), {}, {}, seed=0))
    return list(csv.DictReader(io.StringIO(text)))


def test_main_table_matches_golden(embedded_root):
    rows = computed_rows(embedded_root)
    golden_path = RESULTS_DIR / "embedded" / "table_main.csv"
    if os.environ.get("TRAJSET_ACCEPT_GOLDEN") == "1":
        write_atomic(golden_path, format_rows(MAIN, [{**r, **{c: float(r[c]) for c, _ in MAIN.metrics}} for r in rows]))
    problems = compare_to_golden(rows, read_csv(golden_path), MAIN)
    assert not problems, "\n".join(problems)
    assert {r["label"] for r in rows} == {"Constant velocity", "Physics oracle"}
    assert all(r["source"] == "computed by trajset-bench" for r in rows)


def test_same_seed_same_csv(embedded_root):
    a = format_rows(MAIN, build_table(MAIN, ("argoverse1",), {}, {}, seed=0))
    b = format_rows(MAIN, build_table(MAIN, ("argoverse1",), {}, {}, seed=0))
    assert a == b


def test_paper_csv_is_transcribed():
    rows = read_csv(RESULTS_DIR / "paper" / "table_main.csv")
    assert len(rows) == 10 and all(r["source"].startswith("transcribed from the paper") for r in rows)
    cv = rows[0]
    assert cv["method"] == "Constant velocity" and cv["minADE1_av"] == "2.33" and cv["MR5_2m_ns"] == "0.90"
