"""The paper figures (`bench.paper.figures`): specs resolve and share runs with the tables, the
machinery runs end to end on a tiny spec (one fraction, one seed, one epoch), the sets
figure matches its golden copy, and the paper's directions hold on the stored goldens and
(slow: `tox -e tables`) on the regenerated CSVs in $TABLES_DIR, as means over seeds."""

from __future__ import annotations

import os
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from bench.cli.main import main
from bench.core.errors import OutputError
from bench.core.png import PNG_SOFTWARE
from bench.datasets import data_id, open_dataset
from bench.inputs.trajsets import coverage, futures_in_agent_frame
from bench.paper.figures import (
    build_figure,
    check_figure_output,
    compare_figure,
    figure_config,
    format_figure,
    grid_points,
    pick_scene,
    read_figure_csv,
    write_figure,
)
from bench.paper.specs import (
    DAC,
    FIGURE_COLUMNS,
    FIGURES,
    MAIN,
    PRETRAIN,
    PROVENANCE_COLUMNS,
    QUALITATIVE,
    RESIDUALS,
    SETS,
    seed_stats,
    table_names,
)
from bench.paper.tables import RESULTS_DIR, read_csv, row_config

GOLDEN = RESULTS_DIR / "embedded"


def _golden(name: str) -> list[dict[str, str]]:
    return read_figure_csv(GOLDEN / f"{name}.csv")


def _regenerated(name: str) -> list[dict[str, str]]:
    """The CSV `tox -e tables` wrote into $TABLES_DIR (skip without it: the direction is
    then checked on the golden copy only)."""
    folder = os.environ.get("TABLES_DIR")
    if not folder:
        pytest.skip("TABLES_DIR is not set: run under `tox -e tables` (or a table_* env)")
    return read_csv(Path(folder) / f"{name}.csv")


def test_every_name_is_listed_and_accepted(capsys):
    assert set(FIGURES) == {"pretrain", "dac", "qualitative", "sets"}
    assert main(["table", "--list"]) == 0
    listed = {line.split()[0] for line in capsys.readouterr().out.splitlines()}
    assert listed == set(table_names()) == {"main", "wce", "residuals", "test", *FIGURES}


@pytest.mark.parametrize("flags", [["--methods", "cv"], ["--profile", "paper"]])
def test_table_options_that_do_not_apply_to_figures_are_refused(flags, tmp_path, capsys):
    assert main(["table", "dac", "--out", str(tmp_path), *flags]) == 2
    assert "not for figures" in capsys.readouterr().err
    assert not any(tmp_path.iterdir())


@pytest.mark.parametrize("name", sorted(FIGURES))
def test_spec_configs_resolve(name):
    spec = FIGURES[name]
    names = set()
    for variant in spec.variants:
        for point in grid_points(spec) or [()]:
            for seed in spec.seeds:
                config = figure_config(spec, variant, point, seed)  # validated when built
                assert config.seed == seed and config.dataset == spec.dataset
                assert all(getattr(config, f) == v for f, v in (*variant.extra, *point))
                names.add((config.name, seed))
    assert len(names) == len(spec.variants) * max(1, len(grid_points(spec))) * len(spec.seeds), "runs must differ"


def test_figures_share_runs_with_the_tables_and_each_other():
    """lambda 0 on the full data is the main table's CoverNet eps = 2 m run; the DAC figure's
    lambda 0 / 1 points are the pretraining figure's at fraction 1; the qualitative panels
    are the DAC figure's seed 0."""
    main_eps2 = next(r for r in MAIN.rows if r.method == "covernet" and r.set_param == "eps=2")
    table_config = replace(row_config(main_eps2, "argoverse1"), val_split="val")
    full = (("train_fraction", 1.0),)
    assert figure_config(PRETRAIN, PRETRAIN.variants[0], full, 0) == table_config
    for lam, variant in ((0.0, PRETRAIN.variants[0]), (1.0, PRETRAIN.variants[1])):
        for seed in DAC.seeds:
            point = (("offroad_lambda", lam),)
            assert figure_config(DAC, DAC.variants[0], point, seed) == figure_config(PRETRAIN, variant, full, seed)
    for point in grid_points(QUALITATIVE):
        assert figure_config(QUALITATIVE, QUALITATIVE.variants[0], point, 0) == figure_config(
            DAC, DAC.variants[0], point, 0
        )


def test_seed_stats():
    s = seed_stats([1.0, 2.0, 3.0])
    assert s == {"mean": 2.0, "std": 1.0, "min": 1.0, "max": 3.0, "n": 3}
    assert seed_stats([0.5])["std"] == 0.0
    with pytest.raises(ValueError, match="finite"):
        seed_stats([1.0, float("nan")])


def test_pick_scene_takes_the_largest_spread_then_gain_then_index():
    a = np.array([1.0, 0.6, 0.4, 1.0])
    b = np.array([1.0, 1.0, 0.8, 0.2])
    assert pick_scene([a, b]) == 3  # spread 0.8
    assert pick_scene([a, a]) == 0  # no spread: the lowest index
    assert pick_scene([np.array([0.2, 1.0]), np.array([1.0, 0.2])]) == 0  # equal spread: the gain


def _tiny(spec, **fields):
    """`spec` cut down to run in seconds: one epoch on the tiny raster."""
    spec = replace(spec, epochs=1, **fields)
    return replace(spec, variants=tuple(replace(v, extra=(*v.extra, ("raster", "tiny"))) for v in spec.variants))


@pytest.fixture(scope="module")
def tiny_store(embedded_root, tmp_path_factory):
    return tmp_path_factory.mktemp("figure-runs")


def test_tiny_grid_figure_end_to_end(tiny_store, tmp_path):
    spec = _tiny(
        PRETRAIN,
        grid=(("train_fraction", (1.0,)),),
        seeds=(0,),
        variants=(
            PRETRAIN.variants[0],
            replace(PRETRAIN.variants[2], extra=(("offroad_lambda", 1.0), ("map_only_epochs", 1))),
        ),
    )
    result = build_figure(spec, store=tiny_store)
    csv_path, png_path = write_figure(result, tmp_path)
    rows = read_figure_csv(csv_path)
    assert len(rows) == 2 and {r["label"] for r in rows} == {v.label for v in spec.variants}
    for r in rows:
        assert tuple(r)[: len(FIGURE_COLUMNS)] == FIGURE_COLUMNS and all(r[c] for c in PROVENANCE_COLUMNS[:3])
        assert r["n_train"] == "200" and r["n_seeds"] == "1" and r["seeds"] == "0"
        for col in ("DAC1", "DAC6", "minADE5", "MR5_2m"):
            assert float(r[f"{col}_min"]) <= float(r[col]) <= float(r[f"{col}_max"])
            assert float(r[f"{col}_std"]) == 0.0
    assert 0.0 <= float(rows[0]["DAC6"]) <= 1.0 and float(rows[0]["minADE5"]) > 0
    head = png_path.read_bytes()[:4096]
    assert head.startswith(b"\x89PNG") and PNG_SOFTWARE.encode() in head
    finals = {p: p.stat().st_mtime_ns for p in tiny_store.glob("*/final.pt")}
    assert len(finals) == 2
    again = build_figure(spec, store=tiny_store)  # found in the store, not retrained
    assert format_figure(again) == format_figure(result)
    assert {p: p.stat().st_mtime_ns for p in tiny_store.glob("*/final.pt")} == finals
    assert not compare_figure(rows, rows, spec)
    worse = [{**rows[0], "DAC6": f"{float(rows[0]['DAC6']) + 0.2:.4f}"}, rows[1]]
    assert any("DAC6" in p for p in compare_figure(worse, rows, spec))


def test_tiny_dac_and_qualitative_figures(tiny_store, tmp_path):
    """Two seeds of lambda 1 (their mean and std), then the qualitative panels of lambda 0
    and 1 at seed 0, both found in the store after the grid test (fraction 1 = its runs)."""
    dac = _tiny(DAC, grid=(("offroad_lambda", (1.0,)),), seeds=(0, 1), ranks=6)
    rows = read_figure_csv(write_figure(build_figure(dac, store=tiny_store), tmp_path)[0])
    assert [(r["offroad_lambda"], r["rank"]) for r in rows] == [("1.0000", str(k)) for k in range(1, 7)]
    for r in rows:
        per_seed = [float(v) for v in r["DAC_per_seed"].split(";")]
        assert len(per_seed) == 2 and r["n_seeds"] == "2"
        assert float(r["DAC"]) == pytest.approx(np.mean(per_seed), abs=1e-4)
        assert float(r["DAC_std"]) == pytest.approx(np.std(per_seed, ddof=1), abs=1e-4)
        assert len(r["run_key"].split(";")) == 2
    qual = _tiny(QUALITATIVE, grid=(("offroad_lambda", (0.0, 1.0)),))
    rows = read_figure_csv(write_figure(build_figure(qual, store=tiny_store), tmp_path)[0])
    modes = [r for r in rows if r["kind"] == "mode"]
    assert len({r["sample_index"] for r in rows}) == 1
    assert len(modes) == 2 * QUALITATIVE.top_k * 30 and len(rows) - len(modes) == 2 * 30
    for lam in ("0.0000", "1.0000"):
        probs = [float(r["probability"]) for r in modes if r["offroad_lambda"] == lam and r["step"] == "1"]
        assert probs == sorted(probs, reverse=True) and 0 < sum(probs) <= 1.0 + 1e-6


def test_sets_figure_matches_golden(embedded_root, tmp_path):
    """The sets are deterministic numpy: the default suite checks them against the golden."""
    result = build_figure(SETS)
    rows = read_figure_csv(write_figure(result, tmp_path)[0])
    sizes = {r["label"]: int(r["size"]) for r in rows}
    main_sizes = {"eps = 2 m": 44, "eps = 3 m": 22}  # the main table's CoverNet / MultiPath eps rows
    assert sizes == main_sizes
    problems = compare_figure(rows, _golden("fig_sets"), SETS)
    assert not problems, "\n".join(problems[:20])


@pytest.mark.realdata
def test_sets_figure_on_the_av2_sensor_logs(shared_data, tmp_path, capsys):
    """The done-when of issue 18 section 4: the sets of the real AV2 sensor logs (split
    `sample`, AV1-style windows), each a cover of every future at its epsilon, with the data id."""
    root = shared_data / "av2" / "sensor_logs"
    argv = ["table", "sets", "--datasets", "argoverse2", "--dataroot", f"argoverse2={root}"]
    assert main([*argv, "--split", "argoverse2=sample", "--out", str(tmp_path)]) == 0
    rows = read_figure_csv(tmp_path / "fig_sets.csv")
    adapter = open_dataset("argoverse2", root, "sample")
    assert {(r["dataset"], r["split"], r["data"], r["data_id"]) for r in rows} == {
        ("argoverse2", "sample", "real", data_id(adapter, root))
    }
    futures = futures_in_agent_frame(adapter, adapter.protocol.future_steps)
    for variant in SETS.variants:
        mine = [r for r in rows if r["label"] == variant.label]
        size, steps = int(mine[0]["size"]), adapter.protocol.future_steps
        assert len(mine) == size * steps and int(mine[0]["source_samples"]) == len(futures) > 400
        members = np.array([[float(r["x_m"]), float(r["y_m"])] for r in mine]).reshape(size, steps, 2)
        eps = float(mine[0]["eps_m"])
        assert coverage(members, futures, eps + 1e-3).mean() == 1.0  # 1e-3: the CSV's 4 decimals
    png = (tmp_path / "fig_sets.png").read_bytes()[:4096]
    assert png.startswith(b"\x89PNG") and PNG_SOFTWARE.encode() in png
    assert f"wrote {tmp_path / 'fig_sets.csv'}" in capsys.readouterr().err


@pytest.mark.realdata
@pytest.mark.parametrize("name", ["pretrain", "dac", "qualitative"])
def test_learned_figures_refuse_data_without_a_train_split(name, shared_data, tmp_path, capsys):
    root = shared_data / "av2" / "sensor_logs"
    argv = ["table", name, "--dataroot", f"argoverse2={root}", "--split", "argoverse2=sample", "--out", str(tmp_path)]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "has no train split (its splits: sample" in err[0], err
    assert not any(tmp_path.iterdir())


@pytest.mark.realdata
def test_a_split_the_data_lacks_is_named_on_one_line(shared_data, tmp_path, capsys):
    root = shared_data / "av2" / "sensor_logs"
    assert main(["table", "sets", "--dataroot", f"argoverse2={root}", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "reads the train split" in err[0] and "--split argoverse2=SPLIT" in err[0], err
    assert main(["table", "sets", "--split", "argoverse2=test", "--out", str(tmp_path)]) == 2
    assert "no such split (its splits: train, val)" in capsys.readouterr().err
    assert main(["table", "sets", "--datasets", "argoverse1", "nuscenes", "--out", str(tmp_path)]) == 2
    assert "one dataset" in capsys.readouterr().err
    assert not any(tmp_path.iterdir())


def test_a_learned_figure_trains_on_the_dataroot_it_is_given(tiny_store, embedded_root, tmp_path):
    """The embedded AV1 files given as a dataroot are real data to the suite: the runs are
    trained on that dataroot (other run keys than the embedded ones) and the rows say so."""
    dac = _tiny(DAC, grid=(("offroad_lambda", (1.0,)),), seeds=(0,), ranks=6)
    root = str(embedded_root / "argoverse1")
    real = read_figure_csv(write_figure(build_figure(dac, store=tiny_store, dataroot=root), tmp_path / "r")[0])
    embedded = read_figure_csv(write_figure(build_figure(dac, store=tiny_store), tmp_path / "e")[0])
    assert {(r["data"], r["data_id"]) for r in real} == {
        ("real", data_id(open_dataset("argoverse1", root, "val"), root))
    }
    assert {r["data"] for r in embedded} == {"embedded"} and embedded[0]["data_id"] != real[0]["data_id"]
    assert real[0]["run_key"] != embedded[0]["run_key"]
    assert [r["DAC"] for r in real] == [r["DAC"] for r in embedded]  # the same files, trained the same way


def test_figure_output_refuses_a_foreign_file(tmp_path):
    (tmp_path / "fig_dac.png").write_bytes(b"\x89PNG not ours")
    with pytest.raises(OutputError, match="not a trajset-bench figure file"):
        check_figure_output(DAC, tmp_path)
    (tmp_path / "fig_dac.png").unlink()
    (tmp_path / "fig_dac.csv").write_text("a,b\n1,2\n")
    with pytest.raises(OutputError, match="not a trajset-bench figure file"):
        check_figure_output(DAC, tmp_path)


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(FIGURES))
def test_figure_matches_golden(name, embedded_root):
    spec = FIGURES[name]
    folder = os.environ.get("TABLES_DIR")
    if folder:
        rows = read_figure_csv(Path(folder) / f"{spec.name}.csv")
    else:
        import csv
        import io

        rows = list(csv.DictReader(io.StringIO(format_figure(build_figure(spec)))))
    problems = compare_figure(rows, _golden(spec.name), spec)
    assert not problems, "\n".join(problems[:20])


# The paper's directions, each a mean over seeds 0, 1, 2.


def _mean(rows, col, **where):
    values = [float(r[col]) for r in rows if all(r[k] == v for k, v in where.items())]
    assert values, (col, where)
    return float(np.mean(values))


def check_offroad_loss_raises_dac(dac_rows):
    """fig:off-road-mode-prob: DAC over the ranks rises with lambda (0 -> 1 and 0 -> 10)."""
    lam = {v: _mean(dac_rows, "DAC", offroad_lambda=f"{v:.4f}") for v in (0.0, 1.0, 10.0)}
    assert lam[1.0] > lam[0.0] and lam[10.0] > lam[0.0], lam
    assert all(int(r["n_seeds"]) >= 3 for r in dac_rows)


def check_pretrain_directions(rows):
    """fig:pretrain-data-size: the off-road loss raises DAC_6 at every fraction; map-only
    pretraining helps at small data: at 64 samples (the second fraction) it lowers minADE_5
    and MR_5 below lambda = 1 alone. (At 32 samples, 10 optimiser steps, neither model has
    learned CE and both rank by Omega alone; DAC there is saturated, see README "Figures".)"""
    labels = [v.label for v in PRETRAIN.variants]
    fractions = sorted({r["train_fraction"] for r in rows}, key=float)
    for f in fractions:
        l0, l1 = (_mean(rows, "DAC6", label=lab, train_fraction=f) for lab in labels[:2])
        assert l1 > l0, (f, l0, l1)
    small = fractions[1]
    for col in ("minADE5", "MR5_2m"):
        l1, pre = (_mean(rows, col, label=lab, train_fraction=small) for lab in labels[1:])
        assert pre < l1, (col, small, l1, pre)
    assert all(int(r["n_seeds"]) >= 3 for r in rows)


def check_residuals_shrink(rows):
    """tab:residuals: residual l1 falls as anchors grow (16 -> 64, eps 3 -> eps 2)."""
    r = {row["set_param"]: float(row["residual_l1"]) for row in rows}
    assert r["size=16"] > r["size=64"] and r["eps=3"] > r["eps=2"], r
    assert all(int(row["n_seeds"]) >= 3 for row in rows)


def test_directions_hold_on_the_goldens():
    check_offroad_loss_raises_dac(_golden("fig_dac"))
    check_pretrain_directions(_golden("fig_pretrain"))
    check_residuals_shrink(read_csv(GOLDEN / f"{RESIDUALS.name}.csv"))


@pytest.mark.slow
def test_offroad_loss_raises_dac_on_the_regenerated_csv():
    check_offroad_loss_raises_dac(_regenerated(DAC.name))


@pytest.mark.slow
def test_pretrain_directions_on_the_regenerated_csv():
    check_pretrain_directions(_regenerated(PRETRAIN.name))


@pytest.mark.slow
def test_residuals_shrink_on_the_regenerated_csv():
    check_residuals_shrink(_regenerated(RESIDUALS.name))
