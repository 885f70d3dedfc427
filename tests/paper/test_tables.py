"""Every table spec: its rows resolve to registered methods and valid configs, the paper
has a cell for each row it prints, and (slow: `tox -e tables`, nightly) the regenerated
CSV matches its golden copy in results/embedded/ within the spec's tolerances."""

from __future__ import annotations

import csv
import io
import os
from pathlib import Path

import pytest

from bench.core.registry import LEARNED, METHODS
from bench.paper.specs import TABLES
from bench.paper.tables import (
    RESULTS_DIR,
    build_table,
    compare_to_golden,
    format_rows,
    golden_csv,
    read_csv,
    read_paper_cells,
    row_config,
)


@pytest.mark.parametrize("name", sorted(TABLES))
def test_rows_resolve(name):
    spec = TABLES[name]
    assert len({(r.label, r.set_param) for r in spec.rows}) == len(spec.rows), "rows must be distinct"
    for row in spec.rows:
        assert row.method in METHODS or row.method in LEARNED, row
        if row.method in LEARNED:
            for dataset in spec.default_datasets:
                for profile in ("embedded", "paper"):
                    config = row_config(row, dataset, profile)  # validated when built
                    assert config.method == row.method and config.dataset == dataset
    assert {c for c, _ in spec.tolerance} | {c for c, _ in spec.learned_tolerance} <= {
        *(c for c, _ in spec.metrics),
        "samples",
        "set_size",
    }


@pytest.mark.parametrize("name", sorted(TABLES))
def test_the_paper_has_a_cell_for_every_row_it_prints(name):
    spec = TABLES[name]
    cells = read_paper_cells(spec)
    printed = {(m, p, d) for (m, p, d, _split, _metric) in cells}
    if name == "test":  # the paper's rows are on the test server; ours on val, labelled so
        assert {(r.method, r.set_param) for r in spec.rows} <= {(m, p) for m, p, _ in printed}
        return
    paper_datasets = [d.dataset for d in spec.datasets if d.paper_suffix and d.dataset in spec.default_datasets]
    assert paper_datasets  # every table reports at least one of the paper's datasets
    for row in spec.rows:
        for dataset in paper_datasets:
            assert (row.method, row.set_param, dataset) in printed, (row.label, dataset)


def test_learned_rows_share_runs_across_tables():
    """The residual figure's MultiPath rows are the main table's: one run each."""
    main = {(r.method, r.params) for r in TABLES["main"].rows}
    assert all((r.method, r.params) in main for r in TABLES["residuals"].rows)
    assert row_config(TABLES["residuals"].rows[0], "argoverse1") == row_config(TABLES["main"].rows[3], "argoverse1")


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(set(TABLES) - {"main"}))
def test_table_matches_golden(name, embedded_root):
    spec = TABLES[name]
    folder = os.environ.get("TABLES_DIR")
    if folder:
        rows = read_csv(Path(folder) / f"{spec.name}.csv")
    else:
        text = format_rows(spec, build_table(spec, spec.default_datasets, {}, {}))
        rows = list(csv.DictReader(io.StringIO(text)))
    golden = golden_csv(RESULTS_DIR / "embedded", spec.name)
    problems = compare_to_golden(rows, read_csv(golden), spec)
    assert not problems, f"against {golden.name}:\n" + "\n".join(problems)


def test_golden_rows_of_one_label_are_kept_apart_by_their_set_parameter():
    """WCE prints three rows labelled `Max l2 WCE` (tau 2 / 3 / 1000): each is compared with
    its own golden row, not with whichever came last."""
    from bench.paper.specs import WCE
    from bench.paper.tables import compare_to_golden

    def row(tag: str, value: str) -> dict[str, str]:
        return {
            "label": "Max l2 WCE",
            "set_param": tag,
            "dataset": "argoverse1",
            "split": "val",
            "method": "covernet",
            "minADE1": value,
            "minADE5": "1",
            "MR5_2m": "0.5",
            "meandist5": "3",
            "samples": "100",
            "n_seeds": "5",
            **{f"{c}_std": "0.0100" for c in ("minADE1", "minADE5", "MR5_2m", "meandist5")},
        }

    golden = [row("wce_max tau=2", "2.0000"), row("wce_max tau=3", "3.0000")]
    assert compare_to_golden(golden, golden, WCE) == []
    swapped = [row("wce_max tau=2", "3.0000"), row("wce_max tau=3", "2.0000")]
    assert len(compare_to_golden(swapped, golden, WCE)) == 2


def test_overrides_reach_every_learned_rows_config():
    """`table --override FIELD=VALUE`: applied after the row's own parameters; a field the
    config lacks, or a value it refuses, is a one-line error."""
    from bench.core.errors import BenchError, UnknownNameError
    from bench.paper.specs import MAIN

    row = next(r for r in MAIN.rows if r.method == "covernet")
    config = row_config(row, "argoverse1", overrides=(("shuffle_targets", True), ("epochs", 3)))
    assert (
        config.shuffle_targets
        and config.epochs == 3
        and config.set_epsilon_m == row_config(row, "argoverse1").set_epsilon_m
    )
    with pytest.raises(UnknownNameError, match="no such field"):
        row_config(row, "argoverse1", overrides=(("shufle_targets", True),))
    with pytest.raises(BenchError, match="epochs"):
        row_config(row, "argoverse1", overrides=(("epochs", "many"),))


def test_override_option_is_read_as_json(capsys):
    from bench.cli.main import main

    assert main(["table", "main", "--override", "nofield=1", "--out", "/nonexistent/x"]) == 2
    assert "no such field" in capsys.readouterr().err
