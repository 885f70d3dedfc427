"""Tolerance test of the main-results table on the embedded dataset.

`tox -e table_main` regenerates the whole table (baselines and the learned rows, one seed,
trained through the run store) into $TABLE_MAIN_CSV and runs this test on it. Without that
variable (the default suite) only the baseline rows are computed here and compared with
their golden rows; the learned rows need minutes of training.

The golden copy is results/embedded/table_main.csv, one file for every machine: its learned
cells are means over 5 seeds with their sample std (`table main --seeds 0 1 2 3 4
--update-goldens`), and a one-seed cell passes within mean +- max(4 std, floor)
(`bench.paper.tables.spread_tolerance`). tests/data/table_main/ holds CSVs this rule was measured
on: whole tables trained under other ATen kernels (ATEN_CPU_CAPABILITY=avx2 and =default,
which round as another CPU family does) must pass; a table trained on shuffled targets (a
deliberately broken method) must fail. TRAJSET_ACCEPT_GOLDEN=1 rewrites the golden from a
CSV of at least 5 seeds (never a one-seed CSV).
"""

import csv
import io
import os
from pathlib import Path

import pytest

from bench.core.registry import LEARNED
from bench.paper.specs import GOLDEN_MIN_SEEDS, MAIN
from bench.paper.tables import (
    RESULTS_DIR,
    build_table,
    compare_to_golden,
    compare_to_paper,
    format_rows,
    golden_spread_problems,
    read_csv,
    read_paper_cells,
    spread_tolerance,
    write_atomic,
)

GOLDEN = RESULTS_DIR / "embedded" / "table_main.csv"
MEASURED = Path(__file__).resolve().parents[1] / "data" / "table_main"
BASELINES = [r for r in MAIN.rows if r.method not in LEARNED]


def computed_rows():
    path = os.environ.get("TABLE_MAIN_CSV")
    if path:
        return read_csv(Path(path)), True
    text = format_rows(MAIN, build_table(MAIN, MAIN.default_datasets, {}, {}, seed=0, rows=BASELINES))
    return list(csv.DictReader(io.StringIO(text))), False


def test_main_table_matches_golden(embedded_root):
    rows, whole = computed_rows()
    if whole and os.environ.get("TRAJSET_ACCEPT_GOLDEN") == "1":
        assert not golden_spread_problems(rows, MAIN), (
            f"TRAJSET_ACCEPT_GOLDEN=1 needs a table of at least {GOLDEN_MIN_SEEDS} seeds "
            "(trajset-bench table main --seeds 0 1 2 3 4)"
        )
        write_atomic(GOLDEN, Path(os.environ["TABLE_MAIN_CSV"]).read_text())
    golden = read_csv(GOLDEN)
    if not whole:
        golden = [r for r in golden if r["method"] not in LEARNED]
    problems = compare_to_golden(rows, golden, MAIN)
    assert not problems, f"against {GOLDEN.name}:\n" + "\n".join(problems)
    labels = {r.label for r in (MAIN.rows if whole else BASELINES)}
    assert {r["label"] for r in rows} == labels
    assert all(r["source"] == "computed by trajset-bench" for r in rows)
    assert all(r["code_version"] for r in rows)


def test_golden_has_every_row_with_provenance():
    golden = read_csv(GOLDEN)
    assert {(r["label"], r["dataset"]) for r in golden} == {
        (r.label, d) for r in MAIN.rows for d in MAIN.default_datasets
    }
    learned = [r for r in golden if r["method"] in LEARNED]
    assert learned and all(r["config_hash"] and r["run_key"] for r in learned)
    sized = [r for r in learned if r["method"] != "mtp"]
    assert all(int(r["set_size"]) > 0 for r in sized)
    assert {r["set_size"] for r in sized if r["set_param"] == "size=16"} == {"16"}


def test_same_seed_same_csv(embedded_root):
    a = format_rows(MAIN, build_table(MAIN, ("argoverse1",), {}, {}, seed=0, rows=BASELINES))
    b = format_rows(MAIN, build_table(MAIN, ("argoverse1",), {}, {}, seed=0, rows=BASELINES))
    assert a == b


def test_paper_csv_is_transcribed():
    rows = read_csv(RESULTS_DIR / "paper" / "table_main.csv")
    assert len(rows) == 10 and all(r["source"].startswith("transcribed from the paper") for r in rows)
    cv = rows[0]
    assert cv["method"] == "Constant velocity" and cv["minADE1_av"] == "2.33" and cv["MR5_2m_ns"] == "0.90"


def test_paper_cells_keep_every_row_apart():
    cells = read_paper_cells(MAIN)
    for row in MAIN.rows:
        for dataset in ("argoverse1", "nuscenes"):
            for _, metric in MAIN.metrics[:4]:
                assert (row.method, row.set_param, dataset, "val", metric) in cells, (row, dataset, metric)
    assert cells[("covernet", "eps=1", "argoverse1", "val", "minADE_1")] == 1.75
    assert cells[("multipath", "size=64", "nuscenes", "val", "minADE_5")] == 1.94


def test_compare_to_paper_is_cell_by_cell():
    rows = [
        {
            "label": r.label,
            "method": r.method,
            "set_param": r.set_param,
            "dataset": "argoverse1",
            "split": "val",
            "data": "real",
            "minADE1": "0",
            "minADE5": "0",
            "minADE10": "0",
            "MR5_2m": "0",
        }
        for r in MAIN.rows
    ]
    problems = compare_to_paper(rows, MAIN)
    assert any("CoverNet (eps = 1 m)" in p and "paper 1.750" in p for p in problems)
    assert any("MultiPath (16 anchors)" in p for p in problems) and any("MultiPath (64 anchors)" in p for p in problems)
    assert compare_to_paper([{**r, "data": "embedded"} for r in rows], MAIN) == []


def test_every_learned_golden_cell_has_its_seed_spread():
    golden = read_csv(GOLDEN)
    assert not golden_spread_problems(golden, MAIN)
    learned = [r for r in golden if r["method"] in LEARNED]
    assert all(int(r["n_seeds"]) >= GOLDEN_MIN_SEEDS and r["seed"] == "0;1;2;3;4" for r in learned)
    assert not list(GOLDEN.parent.glob("table_main.*.csv"))  # one golden per table, no per-CPU copies


def test_the_spread_rule():
    assert spread_tolerance(0.1, 0.05) == pytest.approx(0.4)
    assert spread_tolerance(0.0, 0.05) == 0.05
    golden = [dict(r) for r in read_csv(GOLDEN)]
    row = next(r for r in golden if r["method"] in LEARNED)
    row["n_seeds"] = "3"
    assert any("3 seed(s)" in p for p in compare_to_golden(golden, golden, MAIN))


def _shifted(rows, label, dataset, column, by):
    out = [dict(r) for r in rows]
    cell = next(r for r in out if r["label"] == label and r["dataset"] == dataset)
    cell[column] = f"{float(cell[column]) + by:.4f}"
    return out


def _one_seed(golden):
    """The golden's learned cells at their means, as a one-seed CSV has them (no spread columns)."""
    return [{k: v for k, v in r.items() if not k.endswith(("_std", "_min", "_max")) and k != "n_seeds"} for r in golden]


def test_a_learned_cell_moved_by_one_metre_fails():
    golden = read_csv(GOLDEN)
    computed = _one_seed(golden)
    assert not compare_to_golden(computed, golden, MAIN)
    moved = _shifted(computed, "CoverNet (eps = 2 m)", "argoverse1", "minADE5", 1.0)
    problems = compare_to_golden(moved, golden, MAIN)
    assert len(problems) == 1 and "CoverNet (eps = 2 m)" in problems[0] and "minADE5" in problems[0]
    nan = _shifted(computed, "MTP", "nuscenes", "minFDE1", float("nan"))
    assert compare_to_golden(nan, golden, MAIN)  # a NaN is never within tolerance
    baseline = _shifted(computed, "Constant velocity", "argoverse1", "minADE1", 0.01)
    assert compare_to_golden(baseline, golden, MAIN)  # baselines keep their tight tolerance


@pytest.mark.parametrize("isa", ["avx2", "default"])
def test_a_table_trained_under_other_cpu_kernels_passes(isa):
    """`ATEN_CPU_CAPABILITY=<isa> trajset-bench table main` with a fresh run store (the
    command is in the file's provenance): the drift another CPU family gives."""
    measured = read_csv(MEASURED / f"aten_{isa}.csv")
    assert len(measured) == len(read_csv(GOLDEN)) and all(r["seed"] == "0" for r in measured)
    problems = compare_to_golden(measured, read_csv(GOLDEN), MAIN)
    assert not problems, "\n".join(problems)


def test_a_method_trained_on_shuffled_targets_fails():
    """`trajset-bench table main --override shuffle_targets=true`: every learned row trained on
    other samples' futures. Its learned cells must break the tolerance."""
    broken = read_csv(MEASURED / "shuffled_targets.csv")
    golden = [r for r in read_csv(GOLDEN) if r["dataset"] in {b["dataset"] for b in broken}]
    problems = compare_to_golden(broken, golden, MAIN)
    learned_rows = {(r["label"], r["dataset"]) for r in broken if r["method"] in LEARNED}
    caught = {(p.split("'")[1], p.split("'")[5]) for p in problems}
    assert caught, "the shuffled-target table passed the tolerance test"
    assert len(caught & learned_rows) >= len(learned_rows) // 2, sorted(learned_rows - caught)


def test_the_docs_state_the_tolerances_of_the_golden():
    """docs/tolerances.md is `trajset-bench table main --tolerances` on the stored golden."""
    from bench.paper.tables import tolerance_report

    docs = Path(__file__).resolve().parents[2] / "docs" / "tolerances.md"
    assert docs.read_text() == tolerance_report(MAIN, read_csv(GOLDEN)), "regenerate docs/tolerances.md"
