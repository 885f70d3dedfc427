"""Paper tables as declarative specs, regenerated as CSVs and checked against stored ones.

`results/paper/<table>.csv` holds the paper's numbers, transcribed; `results/embedded/
<table>.csv` holds the golden copy computed on the embedded dataset. Tolerances for both
comparisons are stated here, in one place.
"""

from __future__ import annotations

import csv
import io
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

from bench.atomic import write_text_atomic
from bench.errors import DataFormatError, MissingDataError, OutputError, UnknownNameError
from bench.outputs import check_not_dataroot, check_output_file, read_marker, write_marker


def _results_dir() -> Path:
    """`$TRAJSET_RESULTS_DIR`, else the `results` package's folder: the checkout's `results/`
    in a source or editable install, the installed copy of the stored CSVs otherwise."""
    if env := os.environ.get("TRAJSET_RESULTS_DIR"):
        return Path(env)
    import results

    return Path(results.__file__).resolve().parent


RESULTS_DIR: Final = _results_dir()
FLOAT_FORMAT: Final = "{:.4f}"


@dataclass(frozen=True)
class DatasetColumn:
    """One dataset block of a table.

    Attributes:
        dataset: adapter name.
        paper_suffix: suffix of this dataset's columns in the paper CSV (`av`, `ns`), or ''.
        embedded_split: split used on the embedded dataset.
        real_split: split the paper reports on real data.
    """

    dataset: str
    paper_suffix: str
    embedded_split: str
    real_split: str


@dataclass(frozen=True)
class TableSpec:
    """A paper table: which methods, on which datasets, with which metrics.

    Attributes:
        name: CSV stem (`table_main`).
        latex_label: the table's label in the paper source.
        rows: (paper row label, registered method name) pairs that are computed.
        datasets: dataset blocks.
        metrics: CSV column -> harness metric key.
        flavour: metric flavour (README, "Metric definitions").
    """

    name: str
    latex_label: str
    rows: tuple[tuple[str, str], ...]
    datasets: tuple[DatasetColumn, ...]
    metrics: tuple[tuple[str, str], ...]
    flavour: str = "paper"


MAIN: Final = TableSpec(
    name="table_main",
    latex_label="tab:main-results",
    rows=(("Constant velocity", "cv"), ("Physics oracle", "physics_oracle")),
    datasets=(
        DatasetColumn("argoverse1", "av", "val", "val"),
        DatasetColumn("nuscenes", "ns", "mini_val", "val"),
        DatasetColumn("argoverse2", "", "val", "val"),
    ),
    metrics=(("minADE1", "minADE_1"), ("minADE5", "minADE_5"), ("minADE10", "minADE_10"),
             ("MR5_2m", "MissRate_5_2"), ("minFDE1", "minFDE_1")),
)
TABLES: Final = {MAIN.name.removeprefix("table_"): MAIN}
DEFAULT_DATASETS: Final = ("argoverse1", "nuscenes")

# Embedded golden copy: the same code and seed must give the same numbers up to float
# noise across platforms.
EMBEDDED_TOLERANCE: Final = {"minADE1": 1e-3, "minADE5": 1e-3, "minADE10": 1e-3, "MR5_2m": 1e-3, "minFDE1": 1e-3, "samples": 0}
# Real data against the paper: our split sizes, heading / kinematics estimates and the
# paper's unpublished details differ, so only agreement in size is expected (metres / rate).
PAPER_TOLERANCE: Final = {"minADE1": 0.6, "minADE5": 0.6, "minADE10": 0.6, "MR5_2m": 0.12}

COLUMNS: Final = ("table", "label", "method", "dataset", "split", "protocol", "data", "flavour", "seed", "samples")


def get_table(name: str) -> TableSpec:
    """A table spec by short name (`main`)."""
    try:
        return TABLES[name]
    except KeyError:
        raise UnknownNameError(f"unknown table {name!r}; known: {', '.join(TABLES)}") from None


def build_table(
    spec: TableSpec,
    datasets: Sequence[str],
    dataroots: dict[str, str | None],
    splits: dict[str, str],
    *,
    seed: int = 0,
    progress: bool = False,
) -> list[dict[str, Any]]:
    """Compute every row of `spec` on each dataset; one dict per (method, dataset)."""
    from bench.harness import evaluate_method, open_dataset

    blocks = {d.dataset: d for d in spec.datasets}
    adapters = []
    for name in datasets:  # open every block first, so a bad dataroot fails before any work
        if name not in blocks:
            raise UnknownNameError(f"table {spec.name} has no {name!r} block; known: {', '.join(blocks)}")
        block = blocks[name]
        root = dataroots.get(name)
        split = splits.get(name) or (block.embedded_split if root is None else block.real_split)
        adapters.append((name, root, open_dataset(name, root, split)))
    rows = []
    for name, root, adapter in adapters:
        for label, method in spec.rows:
            result = evaluate_method(adapter, method, flavour=spec.flavour, seed=seed, progress=progress)
            row: dict[str, Any] = {
                "table": spec.name, "label": label, "method": method, "dataset": name, "split": adapter.split,
                "protocol": adapter.protocol.name, "data": "embedded" if root is None else "real",
                "flavour": spec.flavour, "seed": seed, "samples": int(result.metrics["samples"]),
            }
            row.update({col: result.metrics[key] for col, key in spec.metrics})
            rows.append(row)
    return rows


def format_rows(spec: TableSpec, rows: Sequence[dict[str, Any]]) -> str:
    """CSV text with fixed column order, float format and `\\n` line endings."""
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    cols = [*COLUMNS, *(c for c, _ in spec.metrics), "source"]
    writer.writerow(cols)
    for row in rows:
        values = {**row, "source": "computed by trajset-bench"}
        writer.writerow([FLOAT_FORMAT.format(values[c]) if isinstance(values[c], float) else values[c] for c in cols])
    return buf.getvalue()


def write_atomic(path: Path, text: str) -> None:
    """Write `text` to `path` via a temporary file and a rename."""
    write_text_atomic(path, text)


def _is_table_csv(path: Path) -> bool:
    """Whether `path` starts with the header every table CSV of the suite has."""
    try:
        with path.open(newline="", encoding="utf-8") as fh:
            header = next(csv.reader(fh), [])
    except (OSError, UnicodeDecodeError, csv.Error):
        return False
    return tuple(header[: len(COLUMNS)]) == COLUMNS


def check_table_output(path: Path, *, dataroots: Sequence[Path | str | None] = ()) -> None:
    """Refuse, before any work, a table CSV path that overlaps a dataroot, is a folder, sits
    under a file, or would replace a file the suite did not write: an existing CSV is replaced
    only in a folder the suite created or when it is one of the suite's table CSVs."""
    check_not_dataroot(path.parent, dataroots, "--out")
    check_output_file(path, dataroots=dataroots)
    if path.exists() and read_marker(path.parent) != "tables" and not _is_table_csv(path):
        raise OutputError("exists and is not a trajset-bench table CSV; the suite replaces only its own files, "
                          "so choose another --out", path=path)


def write_table(path: Path, text: str) -> None:
    """Write a table CSV atomically; a folder this call creates is marked as the suite's."""
    created = not path.parent.exists()
    write_text_atomic(path, text)
    if created:
        write_marker(path.parent, "tables")


def read_csv(path: Path) -> list[dict[str, str]]:
    """Rows of a stored CSV (errors name the file)."""
    if not path.is_file():
        raise MissingDataError("CSV does not exist", path=path)
    try:
        with path.open(newline="") as fh:
            return list(csv.DictReader(fh))
    except (csv.Error, UnicodeDecodeError) as exc:
        raise DataFormatError(f"malformed CSV ({exc})", path=path) from None


def compare_to_golden(computed: Sequence[dict[str, str]], golden: Sequence[dict[str, str]], spec: TableSpec) -> list[str]:
    """Differences beyond `EMBEDDED_TOLERANCE`, one line each (empty when they agree)."""
    key = ("label", "dataset", "split")
    gold = {tuple(r[k] for k in key): r for r in golden}
    problems = []
    for row in computed:
        k = tuple(row[c] for c in key)
        if k not in gold:
            problems.append(f"{k}: not in the golden CSV")
            continue
        for col, tol in EMBEDDED_TOLERANCE.items():
            a, b = float(row[col]), float(gold[k][col])
            if abs(a - b) > tol:
                problems.append(f"{k} {col}: computed {a:.4f}, golden {b:.4f} (tolerance {tol})")
    missing = set(gold) - {tuple(r[c] for c in key) for r in computed}
    problems += [f"{k}: in the golden CSV but not computed" for k in sorted(missing)]
    return problems


def compare_to_paper(computed: Sequence[dict[str, str]], paper: Sequence[dict[str, str]], spec: TableSpec) -> list[str]:
    """Real-data rows against the paper's numbers, beyond `PAPER_TOLERANCE`."""
    by_label = {r["method"]: r for r in paper}
    suffix = {d.dataset: d.paper_suffix for d in spec.datasets}
    problems = []
    for row in computed:
        s = suffix.get(row["dataset"], "")
        if row.get("data") != "real" or not s or row["label"] not in by_label:  # embedded blocks are not the paper's data
            continue
        for col, tol in PAPER_TOLERANCE.items():
            a, b = float(row[col]), float(by_label[row["label"]][f"{col}_{s}"])
            if abs(a - b) > tol:
                problems.append(f"{row['label']} / {row['dataset']} {col}: computed {a:.3f}, paper {b:.3f} (tolerance {tol})")
    return problems
