"""Tolerance test of the main-results table on the embedded dataset.

`tox -e table_main` regenerates the whole table (baselines and the learned rows, trained
through the run store) into $TABLE_MAIN_CSV and runs this test on it. Without that
variable (the default suite) only the baseline rows are computed here and compared with
their golden rows; the learned rows need minutes of training. The golden copy is
results/embedded/table_main.csv, computed on Intel Xeon CPUs; a copy computed on another CPU
family sits beside it as table_main.<family>.csv (`bench.tables.golden_csv`): trained numbers
are reproducible per CPU family, and a golden of another family is checked with the wider
cross-CPU tolerances. TRAJSET_ACCEPT_GOLDEN=1 rewrites this family's copy (never a test).
"""

import csv
import io
import os
from pathlib import Path

from bench.core.registry import LEARNED
from bench.provenance import cpu_family
from bench.tables import (
    MAIN,
    RESULTS_DIR,
    build_table,
    compare_to_golden,
    compare_to_paper,
    format_rows,
    golden_csv,
    golden_to_write,
    read_csv,
    read_paper_cells,
    write_atomic,
)

GOLDEN = RESULTS_DIR / "embedded" / "table_main.csv"  # the plain copy (Intel Xeon), which every other test reads
BASELINES = [r for r in MAIN.rows if r.method not in LEARNED]


def computed_rows():
    path = os.environ.get("TABLE_MAIN_CSV")
    if path:
        return read_csv(Path(path)), True
    text = format_rows(MAIN, build_table(MAIN, MAIN.default_datasets, {}, {}, seed=0, rows=BASELINES))
    return list(csv.DictReader(io.StringIO(text))), False


def test_main_table_matches_golden(embedded_root):
    rows, whole = computed_rows()
    folder, family = RESULTS_DIR / "embedded", cpu_family()
    if whole and os.environ.get("TRAJSET_ACCEPT_GOLDEN") == "1":
        metrics = [c for c, _ in MAIN.metrics]
        write_atomic(
            golden_to_write(folder, MAIN.name, family),
            format_rows(MAIN, [{**r, **{c: float(r[c]) for c in metrics}} for r in rows]),
        )
    path, same_cpu = golden_csv(folder, MAIN.name, family)
    golden = read_csv(path)
    if not whole:
        golden = [r for r in golden if r["method"] not in LEARNED]
    problems = compare_to_golden(rows, golden, MAIN, same_cpu=same_cpu)
    assert not problems, f"against {path.name} (this CPU: {family}):\n" + "\n".join(problems)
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


def test_each_cpu_familys_golden_agrees_with_the_plain_one():
    """A family's copy has the same rows, the same baseline cells (deterministic numpy) and
    learned cells within the cross-CPU tolerances of the plain (Intel Xeon) golden."""
    plain = read_csv(GOLDEN)
    copies = sorted(GOLDEN.parent.glob("table_main.*.csv"))
    assert copies  # the AMD EPYC copy
    for copy in copies:
        assert not compare_to_golden(read_csv(copy), plain, MAIN, same_cpu=False), copy.name


def test_the_golden_for_a_cpu_family(tmp_path):
    (tmp_path / "table_main.csv").write_text("plain")
    (tmp_path / "table_main.AuthenticAMD.csv").write_text("amd")
    assert golden_csv(tmp_path, "table_main", "GenuineIntel") == (tmp_path / "table_main.csv", True)
    assert golden_csv(tmp_path, "table_main", "AuthenticAMD") == (tmp_path / "table_main.AuthenticAMD.csv", True)
    assert golden_csv(tmp_path, "table_main", "HygonGenuine") == (tmp_path / "table_main.csv", False)
    assert golden_to_write(tmp_path, "table_main", "GenuineIntel") == tmp_path / "table_main.csv"
    assert golden_to_write(tmp_path, "table_main", "HygonGenuine") == tmp_path / "table_main.HygonGenuine.csv"
    assert cpu_family() and cpu_family().isalnum()


def test_a_golden_of_another_cpu_family_widens_only_the_learned_tolerances():
    golden = [r for r in read_csv(GOLDEN) if r["dataset"] == "argoverse1"]
    learned = next(i for i, r in enumerate(golden) if r["method"] in LEARNED)
    baseline = next(i for i, r in enumerate(golden) if r["method"] not in LEARNED)

    def shifted(i: int, column: str, by: float) -> list[dict[str, str]]:
        rows = [dict(r) for r in golden]
        rows[i][column] = f"{float(rows[i][column]) + by:.4f}"
        return rows

    drift = shifted(learned, "minFDE1", 1.0)
    assert compare_to_golden(drift, golden, MAIN) and not compare_to_golden(drift, golden, MAIN, same_cpu=False)
    broken = shifted(learned, "minFDE1", 3.0)
    assert compare_to_golden(broken, golden, MAIN, same_cpu=False)
    rate = shifted(learned, "MR5_2m", 0.2)
    assert compare_to_golden(rate, golden, MAIN, same_cpu=False)
    moved = shifted(baseline, "minADE1", 0.01)
    assert compare_to_golden(moved, golden, MAIN, same_cpu=False)
