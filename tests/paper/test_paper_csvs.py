"""The paper's tables, transcribed into long-form CSVs under results/paper/ (one row per cell).

Every expected number below was read off the LaTeX source of the paper
(trajectory-sets-domain-knowledge.tex), not from the CSVs. When that source is at hand
(`TRAJSET_PAPER_TEX`, or ../shared/paper/ beside the checkout), the last tests also parse its
tabulars and compare every cell.
"""

from __future__ import annotations

import csv
import os
import re
from collections import Counter
from importlib.resources import files
from pathlib import Path

import numpy as np
import pytest

from bench.core.metrics import mean_distance_key, per_sample_displacement

HEADER = ["table", "latex_label", "label", "method", "set_param", "dataset", "split", "metric", "value", "source"]
PAPER_DIR = Path(str(files("results") / "paper"))

# short name -> (LaTeX label, caption number in the source's order, float kind)
TABLES = {
    "wce": ("tab:modified-cross-entropy-loss", "Table 1"),
    "main": ("tab:main-results", "Table 2"),
    "test": ("tab:argoverse-leaderboard", "Table 3"),
    "residuals": ("tab:residuals", "Figure 7"),  # a tabular inside a figure float, numbered as a figure
    "sets": ("tab:main-results", "Table 2"),  # the Modes column: one row per trajectory set
}
# Printed rows, and printed numeric cells (a "-" or "N/A" cell is not a number and has no CSV row).
ROWS = {"main": 10, "wce": 8, "test": 6, "residuals": 4, "sets": 3}
CELLS = {
    "main": 10 * 2 * 4 + 8 * 2,  # 10 rows x {Argoverse, nuScenes} x 4 metrics + Modes (N/A for CV and oracle)
    "wce": 8 * 4,
    "test": 6 * 2 - 1,  # MFP's minADE_1 is "-"
    "residuals": 4 * 2,
    "sets": 3 * 2,  # the three epsilon sets (shared by CoverNet and MultiPath) x 2 datasets
}
METHODS = {"cv", "physics_oracle", "mtp", "multipath", "covernet", "lstm_ed", "vectornet", "mfp"}
NUMBER = re.compile(r"^\d+(\.\d+)?$")


def _harness_metric_keys() -> set[str]:
    """The metric keys the harness writes, from the metric module itself (so a renamed key fails here)."""
    rng = np.random.default_rng(0)
    per = per_sample_displacement(
        rng.normal(size=(2, 3, 4, 2)), np.full((2, 3), 1 / 3), rng.normal(size=(2, 4, 2)), ks=(1, 5, 6, 10)
    )
    return set(per) | {mean_distance_key(5), "set_size", "residual_l1", "residual_linf"}


def load(short: str) -> list[dict[str, str]]:
    path = PAPER_DIR / f"{short}.csv"
    with path.open(newline="", encoding="utf-8") as f:
        reader = csv.DictReader(f)
        assert reader.fieldnames == HEADER, f"{path.name}: header {reader.fieldnames}"
        return list(reader)


def cell(short: str, label: str, set_param: str, dataset: str, metric: str) -> str:
    hits = [
        r["value"]
        for r in load(short)
        if (r["label"], r["set_param"], r["dataset"], r["metric"]) == (label, set_param, dataset, metric)
    ]
    assert len(hits) == 1, f"{short}: {label!r} {set_param!r} {dataset} {metric}: {len(hits)} rows"
    return hits[0]


def test_the_files_are_the_papers_tables():
    long_form = {p.stem for p in PAPER_DIR.glob("*.csv")} - {"table_main"}  # table_main: the legacy wide file
    assert long_form == set(TABLES)


@pytest.mark.parametrize("short", sorted(TABLES))
def test_file_is_well_formed(short):
    rows = load(short)
    latex_label, number = TABLES[short]
    keys = [(r["label"], r["set_param"], r["dataset"], r["split"], r["metric"]) for r in rows]
    dupes = [k for k, n in Counter(keys).items() if n > 1]
    assert not dupes, f"{short}: duplicate keys {dupes}"
    metrics = _harness_metric_keys()
    for r in rows:
        assert r["table"] == short and r["latex_label"] == latex_label
        assert NUMBER.match(r["value"]), f"{short}: {r['label']} {r['metric']}: {r['value']!r} is not a number"
        assert r["source"].startswith(f"transcribed from the paper, {number} ({latex_label})"), r["source"]
        assert r["method"] in METHODS and r["dataset"] in {"argoverse1", "nuscenes"}
        assert r["split"] in {"val", "test", "train"} and r["metric"] in metrics
    assert len({(r["label"], r["set_param"]) for r in rows}) == ROWS[short]
    assert len(rows) == CELLS[short]


SPOT = [  # (file, label as printed, set_param, dataset, metric, the number as printed in the LaTeX)
    ("main", "Constant velocity", "", "argoverse1", "minADE_1", "2.33"),
    ("main", "Constant velocity", "", "nuscenes", "MissRate_5_2", "0.90"),
    ("main", "Physics oracle", "", "nuscenes", "minADE_1", "2.97"),
    ("main", "MTP", "", "nuscenes", "minADE_10", "3.41"),
    ("main", "MTP", "", "argoverse1", "set_size", "1"),
    ("main", "MultiPath", "size=16", "argoverse1", "MissRate_5_2", "0.56"),
    ("main", "MultiPath", "size=64", "nuscenes", "minADE_5", "1.94"),
    ("main", "MultiPath, ε=3", "eps=3", "argoverse1", "minADE_10", "0.75"),
    ("main", "MultiPath, ε=2", "eps=2", "nuscenes", "set_size", "2339"),
    ("main", "CoverNet, ε=3", "eps=3", "nuscenes", "minADE_10", "1.68"),
    ("main", "CoverNet, ε=2", "eps=2", "nuscenes", "MissRate_5_2", "0.71"),
    ("main", "CoverNet, ε=1", "eps=1", "nuscenes", "minADE_1", "6.10"),
    ("main", "CoverNet, ε=1", "eps=1", "nuscenes", "set_size", "9909"),
    ("wce", "CE", "none", "argoverse1", "top5_mean_distance", "1.34"),
    ("wce", "Avoid Nearby WCE", "avoid_nearby radius=2", "argoverse1", "top5_mean_distance", "1.35"),
    ("wce", "Max ℓ2 WCE", "wce_max tau=3", "argoverse1", "MissRate_5_2", "0.49"),
    ("wce", "Max ℓ2 WCE", "wce_max tau=1000", "argoverse1", "minADE_1", "2.01"),
    ("wce", "Mean ℓ2 WCE", "wce_mean tau=2", "argoverse1", "minADE_1", "2.05"),
    ("wce", "Mean ℓ2 WCE", "wce_mean tau=1000", "argoverse1", "top5_mean_distance", "0.93"),
    ("residuals", "16", "size=16", "argoverse1", "residual_linf", "63.67"),
    ("residuals", "64", "size=64", "argoverse1", "residual_linf", "74.34"),
    ("residuals", "682", "eps=3", "argoverse1", "residual_l1", "0.29"),
    ("residuals", "1571", "eps=2", "argoverse1", "residual_l1", "0.18"),
    ("test", "CV", "", "argoverse1", "minADE_6", "3.55"),
    ("test", "VectorNet", "", "argoverse1", "minADE_6", "1.18"),
    ("test", "MFP", "", "argoverse1", "minADE_6", "1.40"),
    ("test", "MultiPath*", "eps=2", "argoverse1", "minADE_1", "2.34"),
    ("test", "CoverNet*", "eps=2", "argoverse1", "minADE_1", "2.38"),
    ("sets", "CoverNet, ε=1", "eps=1", "argoverse1", "set_size", "5077"),
    ("sets", "CoverNet, ε=3", "eps=3", "nuscenes", "set_size", "946"),
]


@pytest.mark.parametrize(("short", "label", "set_param", "dataset", "metric", "value"), SPOT)
def test_spot_cells_match_the_latex(short, label, set_param, dataset, metric, value):
    assert cell(short, label, set_param, dataset, metric) == value


def test_splits_and_missing_cells():
    assert {r["split"] for r in load("main")} == {r["split"] for r in load("wce")} == {"val"}
    assert {r["split"] for r in load("test")} == {"test"}  # the Argoverse test server, not val
    assert {r["split"] for r in load("sets")} == {"train"}  # the sets are built from training futures
    assert not [r for r in load("test") if r["label"] == "MFP" and r["metric"] == "minADE_1"]  # printed "-"
    assert not [r for r in load("main") if r["method"] in {"cv", "physics_oracle"} and r["metric"] == "set_size"]


def test_main_agrees_with_the_legacy_wide_transcription():
    """results/paper/table_main.csv was typed separately: the two transcriptions must agree cell for cell."""
    wide_metric = {
        "minADE1": "minADE_1",
        "minADE5": "minADE_5",
        "minADE10": "minADE_10",
        "MR5_2m": "MissRate_5_2",
        "modes": "set_size",
    }
    with (PAPER_DIR / "table_main.csv").open(newline="", encoding="utf-8") as f:
        wide = list(csv.DictReader(f))
    long_rows = load("main")
    assert len(wide) == ROWS["main"]
    seen = 0
    for w, label_set in zip(wide, dict.fromkeys((r["label"], r["set_param"]) for r in long_rows), strict=True):
        for col, value in w.items():
            name, _, suffix = col.rpartition("_")
            if name not in wide_metric or value == "NA":
                continue
            ds = {"av": "argoverse1", "ns": "nuscenes"}[suffix]
            assert cell("main", *label_set, ds, wide_metric[name]) == value, (label_set, col)
            seen += 1
    assert seen == CELLS["main"]


def test_cross_references_inside_the_paper():
    # The caption: CoverNet and MultiPath share trajectory sets, so the Modes cells agree.
    for eps in ("3", "2"):
        for ds in ("argoverse1", "nuscenes"):
            assert (
                cell("main", f"MultiPath, ε={eps}", f"eps={eps}", ds, "set_size")
                == cell("main", f"CoverNet, ε={eps}", f"eps={eps}", ds, "set_size")
                == cell("sets", f"CoverNet, ε={eps}", f"eps={eps}", ds, "set_size")
            )
    # The residual table's anchor counts are the Argoverse Modes of the four MultiPath rows.
    for r in load("residuals"):
        label = "MultiPath" if r["set_param"].startswith("size=") else f"MultiPath, ε={r['set_param'][4:]}"
        assert cell("main", label, r["set_param"], "argoverse1", "set_size") == r["label"]
    # The WCE table's CE row is CoverNet eps=1 on Argoverse in the main table.
    for metric in ("minADE_1", "minADE_5", "MissRate_5_2"):
        assert cell("wce", "CE", "none", "argoverse1", metric) == cell(
            "main", "CoverNet, ε=1", "eps=1", "argoverse1", metric
        )


# --- Every cell against the LaTeX source itself, where it is at hand -------------------------------------------------


def _paper_tex() -> str:
    env = os.environ.get("TRAJSET_PAPER_TEX")
    path = (
        Path(env) if env else Path(__file__).resolve().parents[3] / "shared/paper/trajectory-sets-domain-knowledge.tex"
    )
    if not path.is_file():
        pytest.skip(f"the paper's LaTeX source is not at {path} (set TRAJSET_PAPER_TEX)")
    return path.read_text(encoding="utf-8")


def _tabular_rows(tex: str, label: str) -> list[list[str]]:
    """The rows (header included) of the tabular in the float holding `label`, split into cells,
    with rules, \\textbf and citations removed."""
    end = tex.index(f"\\label{{{label}}}")
    start = tex.rindex("\\begin{tabular}", 0, end)
    body = tex[start : tex.index("\\end{tabular}", start)]
    rows = []
    for line in body.split("\\\\"):
        line = re.sub(r"\\(toprule|midrule|bottomrule)", "", line).strip()
        line = re.sub(r"\\textbf\{([^}]*)\}", r"\1", line)
        line = re.sub(r"~?\\cite\{[^}]*\}", "", line)
        if "&" in line:
            rows.append([c.strip() for c in line.split("&")])
    return rows


def _pairs(cells: list[str]) -> list[str]:
    """The main table's "Argoverse $|$ nuScenes" cells split into their two numbers; a lone "N/A"
    (the Modes of CV and the oracle) stands for both."""
    out = []
    for c in cells:
        parts = [p.strip() for p in c.split("$|$")]
        out += parts * 2 if parts == ["N/A"] else parts
    assert len(out) == 2 * len(cells), cells
    return out


def test_every_main_cell_equals_the_latex():
    rows = _tabular_rows(_paper_tex(), "tab:main-results")[1:]  # [0] is the header
    labels = list(dict.fromkeys((r["label"], r["set_param"]) for r in load("main")))
    assert len(rows) == len(labels) == ROWS["main"]
    for (label, set_param), row in zip(labels, rows, strict=True):
        printed = re.sub(r"\$\\varepsilon\$", "ε", row[0])
        assert printed == label
        values = _pairs(row[1:])  # Modes av, ns, then (av, ns) per metric
        for i, metric in enumerate(("set_size", "minADE_1", "minADE_5", "minADE_10", "MissRate_5_2")):
            for j, ds in enumerate(("argoverse1", "nuscenes")):
                if values[2 * i + j] == "N/A":
                    continue
                assert cell("main", label, set_param, ds, metric) == values[2 * i + j], (label, metric, ds)


def test_every_wce_cell_equals_the_latex():
    rows = _tabular_rows(_paper_tex(), "tab:modified-cross-entropy-loss")
    by_first = {r[0].split("$")[0].strip(): r[1:] for r in rows}
    thresholds = by_first["Threshold (m)"]
    assert thresholds == ["N/A", "2", "2", "3", "1000", "2", "3", "1000"]
    params = ["none", "avoid_nearby radius=2"] + [
        f"wce_{v} tau={t}" for v, t in zip(["max"] * 3 + ["mean"] * 3, thresholds[2:], strict=True)
    ]
    labels = ["CE", "Avoid Nearby WCE"] + ["Max ℓ2 WCE"] * 3 + ["Mean ℓ2 WCE"] * 3
    printed = {
        "minADE_1": by_first["\\ade{1}"],
        "minADE_5": by_first["\\ade{5}"],
        "MissRate_5_2": by_first["\\missrate"],
        "top5_mean_distance": by_first["Mean dist. between modes"],
    }
    for metric, values in printed.items():
        for label, set_param, value in zip(labels, params, values, strict=True):
            assert cell("wce", label, set_param, "argoverse1", metric) == value, (label, set_param, metric)


def test_every_residual_and_leaderboard_cell_equals_the_latex():
    tex = _paper_tex()
    for anchors, l1, linf in _tabular_rows(tex, "tab:residuals")[1:]:
        (row,) = [r for r in load("residuals") if r["label"] == anchors and r["metric"] == "residual_l1"]
        assert row["value"] == l1
        assert cell("residuals", anchors, row["set_param"], "argoverse1", "residual_linf") == linf
    header, *body = _tabular_rows(tex, "tab:argoverse-leaderboard")
    models = [re.sub(r"\\textsuperscript\{\*\}", "*", m) for m in header[1:]]
    assert models == [r["label"] for r in load("test") if r["metric"] == "minADE_6"]
    for row in body:
        metric = {"\\ade{1} $\\downarrow$": "minADE_1", "\\ade{6} $\\downarrow$": "minADE_6"}[row[0]]
        for model, value in zip(models, row[1:], strict=True):
            hits = [r for r in load("test") if r["label"] == model and r["metric"] == metric]
            assert [r["value"] for r in hits] == ([] if value == "-" else [value]), (model, metric)
