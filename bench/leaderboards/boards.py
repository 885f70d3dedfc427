"""Leaderboards: every stored row of a paper table in one CSV format, split into blocks of
rows computed on the same data, and ranked by the table's primary metric.

`results/leaderboards/<table>.csv` (one per table of `bench.paper.specs.TABLES`) holds, in order:

- the paper's rows, transcribed from `results/paper/<table>.csv` (kind `transcribed`);
- for tab:argoverse-leaderboard, the published rows the paper quotes from the Argoverse
  test server (kind `transcribed`; `source` names the publication);
- the computed rows the suite stores (kind `computed`): the embedded golden
  `results/embedded/<table>.csv`, and real-data rows when someone supplies them
  (`trajset-bench leaderboard build --add CSV`).

Format (`columns`): `table, kind, label, method, set_param, set_size, dataset, split, data,
data_id, samples, protocol, flavour, seed`, the table's metric columns (metres; miss rates and DAC
as fractions), then the provenance `source, code_version, git_sha, config_hash, run_key`.
`data` is `paper` (the paper's own split, transcribed), `embedded` (the generated default)
or `real`; `data_id` (`bench.datasets.data_id`) names the exact data of a computed row:
rows are ranked together only when they share dataset, split, `data` and `data_id`
(`blocks`). A transcribed block's `samples` is the size of the paper's split.

Beside each leaderboard, `<table>.per_sample.npz` (`bench.paper.per_sample`) holds the per-sample
errors of the computed rows that have them, so `compare` can pair a new row with them
(`per_sample_rows` keeps only errors that give their row's stored numbers).
"""

from __future__ import annotations

import csv
import io
import math
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final, NoReturn

from bench.core.atomic import write_text_atomic
from bench.core.errors import DataFormatError, OutputError
from bench.core.outputs import check_output_file
from bench.core.registry import DATASETS, get_dataset
from bench.core.validate import describe_value
from bench.paper.per_sample import RowErrors, matches, row_key
from bench.paper.per_sample import read as read_per_sample
from bench.paper.specs import COLUMNS, EXTRA_COLUMNS, FLOAT_FORMAT, PROVENANCE_COLUMNS, TableSpec, is_rate
from bench.paper.tables import RESULTS_DIR, metric_columns, read_csv

IDENTITY_COLUMNS: Final = (
    "table",
    "kind",
    "label",
    "method",
    "set_param",
    "set_size",
    "dataset",
    "split",
    "data",
    "data_id",
    "samples",
    "protocol",
    "flavour",
    "seed",
)
# A leaderboard row says first where it came from (transcribed or computed), then the table provenance.
BOARD_PROVENANCE_COLUMNS: Final = ("source", *PROVENANCE_COLUMNS)
TRANSCRIBED: Final = "transcribed"
COMPUTED: Final = "computed"
PAPER_DATA: Final = "paper"
# Sizes of the splits the paper reports on (SPEC.md: the Argoverse paper's 39,472 val and
# 78,143 test sequences; the nuScenes prediction challenge's 9,041 val instance-samples).
PAPER_SPLIT_SAMPLES: Final = {("argoverse1", "val"): 39_472, ("argoverse1", "test"): 78_143, ("nuscenes", "val"): 9_041}
# The rows of tab:argoverse-leaderboard that are other authors' test-server results.
PUBLISHED: Final = {
    "cv": "Chang et al., Argoverse (CVPR 2019)",
    "lstm_ed": "Chang et al., Argoverse (CVPR 2019)",
    "vectornet": "Gao et al., VectorNet (CVPR 2020)",
    "mfp": "Tang and Salakhutdinov, Multiple Futures Prediction (NeurIPS 2019)",
}
# A row is replaced by a newer one with the same key (leaderboard build --add).
ROW_KEY: Final = ("kind", "label", "set_param", "dataset", "split", "data", "data_id")


def columns(spec: TableSpec) -> tuple[str, ...]:
    """The leaderboard CSV's columns for `spec`: identity, metric columns, provenance."""
    return (*IDENTITY_COLUMNS, *(c for c, _ in spec.metrics), *BOARD_PROVENANCE_COLUMNS)


def leaderboard_path(spec: TableSpec, folder: Path | None = None) -> Path:
    """`<folder>/<table>.csv`, by default under `results/leaderboards/`."""
    return (folder if folder is not None else RESULTS_DIR / "leaderboards") / f"{spec.name}.csv"


# The `data` a row of each kind may hold, and the form of a computed row's `data_id`.
DATA_OF_KIND: Final = {TRANSCRIBED: (PAPER_DATA,), COMPUTED: ("embedded", "real")}
DATA_ID: Final = re.compile(r"[0-9a-f]{12}")


def _metric_problem(column: str, text: str) -> str | None:
    """Why `text` cannot be a value of the metric column `column`, or None: a metric is a
    finite distance in metres (never below 0), or a rate (`bench.paper.specs.is_rate`) in [0, 1]."""
    try:
        value = float(text)
    except ValueError:
        return f"{text!r} is not a number"
    if not math.isfinite(value):
        return f"{describe_value(value)} is not a finite number"
    if value < 0:
        return f"{text} is negative; a metric is a distance or a rate, never below 0"
    if is_rate(column) and value > 1:
        return f"{text} is above 1; {column} is a rate, a fraction in [0, 1]"
    return None


def _checked_csv(path: Path) -> list[dict[str, str]]:
    """The rows of a CSV (`read_csv`) whose every row has one cell per header column, and whose
    last row ends with a line end, as every CSV the suite writes does: a file cut short (a
    full disk, a killed copy) is refused, never read as a shorter row. Row N below is the
    N-th row under the header."""
    rows = read_csv(path)
    for n, parsed in enumerate(rows, start=1):
        row: dict[Any, Any] = parsed  # csv.DictReader's rows, before they are known to be whole
        where = " (the last: the file is cut short)" if n == len(rows) else ""
        if None in row:  # DictReader files surplus cells under the key None
            last = [c for c in row if c is not None][-1]
            raise DataFormatError(f"row {n}, after column {last}: more cells than the header has{where}", path=path)
        short = next((c for c, v in row.items() if v is None), None)  # and a missing cell as None
        if short is not None:
            raise DataFormatError(
                f"row {n}, column {short}: no cell, the row is shorter than the header{where}", path=path
            )
    if rows:
        with path.open("rb") as fh:
            fh.seek(-1, 2)
            if fh.read(1) != b"\n":
                raise DataFormatError(
                    f"row {len(rows)} (the last) is cut short: the file does not end with a line end", path=path
                )
    return rows


def _check_header(
    path: Path, header: Sequence[str], required: Sequence[str], allowed: Iterable[str], what: str
) -> None:
    """Refuse a CSV that lacks a `required` column or has one `allowed` does not hold."""
    missing = [c for c in required if c not in header]
    if missing:
        raise DataFormatError(f"header: no column {', '.join(missing)}; {what} has {', '.join(required)}", path=path)
    known = set(allowed)
    extra = [c for c in header if c not in known]
    if extra:
        raise DataFormatError(f"header: column {extra[0]} is not a column of {what}", path=path)


def _check_row(spec: TableSpec, path: Path, n: int, row: dict[str, str], kind: str) -> None:
    """Refuse (naming row `n` and the column) a row of `spec` of `kind` whose identity or
    metrics cannot be right: another table or flavour, an unknown kind, `data`, dataset or split, a
    computed row without a sample count or with a malformed data id, a metric that is not a
    finite non-negative number (a rate above 1). A transcribed row's split is one the paper
    reports on, and its empty cells are the paper's blanks; a computed row has every metric."""

    def refuse(column: str, problem: str) -> NoReturn:
        raise DataFormatError(f"row {n}, column {column}: {problem}", path=path)

    if row["table"] != spec.name:
        refuse("table", f"{row['table']!r}, not {spec.name}")
    if kind not in DATA_OF_KIND:
        refuse("kind", f"{kind!r}; a leaderboard row is {TRANSCRIBED} or {COMPUTED}")
    if row["data"] not in DATA_OF_KIND[kind]:
        refuse("data", f"{row['data']!r}; a {kind} row's data is {' or '.join(DATA_OF_KIND[kind])}")
    if not row["label"]:
        refuse("label", "empty")
    if row["flavour"] != spec.flavour:  # scored under other metric definitions: not comparable
        refuse("flavour", f"{row['flavour']!r}; {spec.name}'s rows are scored with the {spec.flavour} flavour")
    dataset, split = row["dataset"], row["split"]
    if kind == TRANSCRIBED:
        if (dataset, split) not in PAPER_SPLIT_SAMPLES:
            column = "split" if dataset in {d for d, _ in PAPER_SPLIT_SAMPLES} else "dataset"
            known = ", ".join(f"{d} {s}" for d, s in PAPER_SPLIT_SAMPLES)
            refuse(column, f"{dataset} {split} is not a split the paper reports on ({known})")
        if row["data_id"] != PAPER_DATA:
            refuse("data_id", f"{row['data_id']!r}; a transcribed row's is {PAPER_DATA}")
    else:
        if dataset not in DATASETS:
            refuse("dataset", f"unknown dataset {dataset!r}; known: {', '.join(sorted(DATASETS))}")
        splits = get_dataset(dataset).splits
        if split not in splits:
            refuse("split", f"{dataset} has no split {split!r}; known: {', '.join(splits)}")
        if row.get("data_id", "") and not DATA_ID.fullmatch(row["data_id"]):
            refuse("data_id", f"{row['data_id']!r} is not a data id (12 hex digits, bench.datasets.data_id)")
        if not (row["samples"].isascii() and row["samples"].isdigit() and int(row["samples"]) > 0):
            refuse("samples", f"{row['samples']!r} is not a sample count")
    for column, _ in spec.metrics:
        text = row[column]
        if not text and kind == TRANSCRIBED:
            continue  # a cell the paper leaves blank
        problem = _metric_problem(column, text) if text else "empty; a computed row has every metric"
        if problem:
            refuse(column, problem)


def _check_unique(path: Path, rows: Sequence[dict[str, str]]) -> None:
    """Refuse two rows with one `ROW_KEY`: whether they agree or not, a leaderboard holds one."""
    seen: dict[tuple[str, ...], int] = {}
    for n, row in enumerate(rows, start=1):
        key = tuple(row[k] for k in ROW_KEY)
        if key in seen:
            first = rows[seen[key] - 1]
            differ = next((c for c in row if row[c] != first[c]), None)
            how = f"a conflicting {differ} ({first[differ]!r}, then {row[differ]!r})" if differ else "the same cells"
            raise DataFormatError(
                f"row {n}, column {', '.join(ROW_KEY)}: the key of row {seen[key]} again, with {how}; one row per key",
                path=path,
            )
        seen[key] = n


def read_table_rows(spec: TableSpec, path: Path, *, added: bool = False) -> list[dict[str, str]]:
    """The checked rows of a table CSV of `spec` written by `trajset-bench table` (the embedded
    golden, or with `added` a CSV of `leaderboard build --add`). Every row is checked before
    any is used (`_check_row`, as computed rows); a column that is neither the table CSV's nor
    the leaderboard's, a missing identity or metric column, two rows with one key, a `kind`
    other than computed, and (with `added`) a row that is not on real data are refused by
    file, row and column. A table CSV has no `data_id` before that column existed: such an
    embedded row gets its split's id (`computed_rows`), a real row is refused."""
    rows = _checked_csv(path)
    header = list(rows[0]) if rows else []
    required = [*(c for c in IDENTITY_COLUMNS if c not in ("kind", "data_id")), *(c for c, _ in spec.metrics)]
    allowed = (
        *COLUMNS,
        *EXTRA_COLUMNS,
        *metric_columns(spec, [{"n_seeds": ""}]),
        *PROVENANCE_COLUMNS,
        *columns(spec),
    )
    _check_header(path, header, required, allowed, f"a table CSV of {spec.name}")
    for n, row in enumerate(rows, start=1):
        kind = row.get("kind", COMPUTED)
        if kind != COMPUTED:
            raise DataFormatError(
                f"row {n}, column kind: {kind!r}; a table CSV holds computed rows only "
                f"(the transcribed rows come from results/paper/)",
                path=path,
            )
        _check_row(spec, path, n, {**row, "data_id": row.get("data_id", "")}, COMPUTED)
        if added and row["data"] != "real":
            raise DataFormatError(
                f"row {n}, column data: {row['data']!r}; the embedded rows come from "
                f"results/embedded/{spec.name}.csv, so --add takes real-data rows only",
                path=path,
            )
        if row["data"] == "real" and not row.get("data_id", ""):
            raise DataFormatError(
                f"row {n}, column data_id: a real-data row has no data_id; "
                "regenerate the CSV with this version of trajset-bench",
                path=path,
            )
    _check_unique(path, [{**r, "kind": COMPUTED, "data_id": r.get("data_id", "")} for r in rows])
    return rows


def transcribed_rows(spec: TableSpec) -> list[dict[str, str]]:
    """The paper's rows of `spec` (and, for tab:argoverse-leaderboard, the published rows it
    quotes), one per (label, set parameter, dataset, split), from the long-form
    `results/paper/<table>.csv`; values are kept as the paper prints them. A row's source is
    its first cell's; a later cell whose source says more (VectorNet's minADE6, which only the
    seed paper quotes) adds that, named by its column."""
    short = spec.name.removeprefix("table_")
    path = RESULTS_DIR / "paper" / f"{short}.csv"
    column_of = {key: col for col, key in spec.metrics}
    rows: dict[tuple[str, ...], dict[str, str]] = {}
    first_source: dict[tuple[str, ...], str] = {}
    for cell in read_csv(path):
        try:
            key = (cell["label"], cell["method"], cell["set_param"], cell["dataset"], cell["split"])
            metric, value, source = cell["metric"], cell["value"], cell["source"]
        except KeyError as exc:
            raise DataFormatError(f"a transcribed cell has no {exc.args[0]!r} column", path=path) from None
        if metric not in column_of:
            continue
        if key in rows and source != first_source[key]:
            extra = source.removeprefix(first_source[key]).lstrip("; ")
            rows[key]["source"] += f"; {column_of[metric]}: {extra}"
        if key not in rows:
            first_source[key] = source
            label, method, set_param, dataset, split = key
            who = PUBLISHED.get(method) if spec.latex_label == "tab:argoverse-leaderboard" else None
            rows[key] = {
                **dict.fromkeys(columns(spec), ""),
                "table": spec.name,
                "kind": TRANSCRIBED,
                "label": label,
                "method": method,
                "set_param": set_param,
                "dataset": dataset,
                "split": split,
                "data": PAPER_DATA,
                "data_id": PAPER_DATA,
                "samples": str(PAPER_SPLIT_SAMPLES.get((dataset, split), "")),
                "protocol": dataset,
                "flavour": spec.flavour,
                "source": f"published by {who} on the Argoverse test server; {source}" if who else source,
            }
        rows[key][column_of[metric]] = value
    return list(rows.values())


def computed_rows(spec: TableSpec, table_rows: Iterable[dict[str, str]], where: Path) -> list[dict[str, str]]:
    """Rows of a table CSV written by `trajset-bench table` (`where` names it in errors) as
    leaderboard rows. An embedded row without `data_id` (a CSV from before the column
    existed) gets the embedded split's id; a real row without one is refused."""
    from bench.datasets import data_id, open_dataset

    out = []
    ids: dict[tuple[str, str], str] = {}
    for row in table_rows:
        if row.get("table") != spec.name:
            raise DataFormatError(f"holds a row of table {row.get('table')!r}, not {spec.name}", path=where)
        identity = row.get("data_id", "")
        if not identity:
            if row.get("data") != "embedded":
                raise DataFormatError(
                    "a real-data row has no data_id; regenerate the CSV with this version of trajset-bench", path=where
                )
            split_key = (row["dataset"], row["split"])
            if split_key not in ids:
                ids[split_key] = data_id(open_dataset(row["dataset"], None, row["split"]), None)
            identity = ids[split_key]
        record = {c: row.get(c, "") for c in columns(spec)}
        record.update(kind=COMPUTED, data_id=identity)
        out.append(record)
    return out


def build(
    spec: TableSpec, *, added: Sequence[Path] = (), existing: Sequence[dict[str, str]] = ()
) -> list[dict[str, str]]:
    """A table's leaderboard: its transcribed rows, the embedded golden rows, the real rows
    of `existing` (the current leaderboard, so a rebuild keeps what users supplied), then the
    real rows of each `added` table CSV, an added row replacing a kept one with the same
    `ROW_KEY`. Every added row is checked before any is used (`read_table_rows`); two added
    rows with one key, in one file or two, are refused by name: neither silently wins."""
    golden = RESULTS_DIR / "embedded" / f"{spec.name}.csv"
    rows = [*transcribed_rows(spec), *computed_rows(spec, read_table_rows(spec, golden), golden)]
    rows += [dict(r) for r in existing if r.get("kind") == COMPUTED and r.get("data") == "real"]
    first_added: dict[tuple[str, ...], tuple[Path, int]] = {}
    for path in added:
        new = computed_rows(spec, read_table_rows(spec, path, added=True), path)
        for n, r in enumerate(new, start=1):
            key = tuple(r[k] for k in ROW_KEY)
            if key in first_added and first_added[key][0] != path:
                other, m = first_added[key]
                raise DataFormatError(
                    f"row {n}, column {', '.join(ROW_KEY)}: the key of row {m} of {other} again; add each row once",
                    path=path,
                )
            first_added.setdefault(key, (path, n))
        rows += new
    by_key: dict[tuple[str, ...], dict[str, str]] = {}
    for r in rows:
        by_key.pop(tuple(r[k] for k in ROW_KEY), None)
        by_key[tuple(r[k] for k in ROW_KEY)] = r
    return list(by_key.values())


def format_csv(header: Sequence[str], rows: Iterable[dict[str, Any]]) -> str:
    """CSV text with LF line endings; missing cells empty."""
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(header)
    for r in rows:
        writer.writerow([r.get(c, "") for c in header])
    return buf.getvalue()


def _header(path: Path) -> list[str]:
    try:
        with path.open(newline="", encoding="utf-8") as fh:
            return next(csv.reader(fh), [])
    except (OSError, UnicodeDecodeError, csv.Error):
        return []


def is_leaderboard(path: Path) -> bool:
    """Whether `path` is a leaderboard CSV of the suite (its header starts with the identity columns)."""
    return tuple(_header(path)[: len(IDENTITY_COLUMNS)]) == IDENTITY_COLUMNS


def check_output(path: Path) -> None:
    """Refuse, before anything is written, a leaderboard path that is a folder, sits under a
    file, or would replace a file that is not a leaderboard of the suite."""
    if path.is_dir():
        raise OutputError("is a folder; expected a leaderboard CSV path", path=path)
    check_output_file(path)
    if path.exists() and not is_leaderboard(path):
        raise OutputError(
            "exists and is not a trajset-bench leaderboard; the suite replaces only its own files", path=path
        )


def write(path: Path, spec: TableSpec, rows: Sequence[dict[str, str]]) -> None:
    """Write a leaderboard atomically; refuses to replace a file that is not one (`check_output`)."""
    check_output(path)
    write_text_atomic(path, format_csv(columns(spec), rows))


def read(path: Path, spec: TableSpec) -> list[dict[str, str]]:
    """A stored leaderboard's rows, every one checked as `build` checks an added row
    (`_check_row`): a file of another format or table, a missing or foreign column, a row cut
    short, a NaN, infinite, negative or non-numeric metric, a rate above 1, an unknown kind,
    dataset or split, and two rows with one key are refused naming the file, row and column,
    so no command ranks or keeps such a row."""
    rows = _checked_csv(path)
    if not is_leaderboard(path):
        raise DataFormatError(
            f"not a leaderboard CSV: its header does not start with {', '.join(IDENTITY_COLUMNS)}", path=path
        )
    other = next((r["table"] for r in rows if r["table"] != spec.name), None)
    if other is not None:
        raise DataFormatError(f"holds rows of table {other!r}, not {spec.name}", path=path)
    _check_header(path, _header(path), columns(spec), columns(spec), f"the leaderboard of {spec.name}")
    for n, row in enumerate(rows, start=1):
        _check_row(spec, path, n, row, row["kind"])
    _check_unique(path, rows)
    return rows


@dataclass(frozen=True)
class Block:
    """Rows that may be ranked together: one dataset and split, on one data.

    Attributes:
        dataset: adapter name.
        split: split name.
        data: `paper`, `embedded` or `real`.
        data_id: `paper`, or the computed rows' `bench.datasets.data_id`.
        samples: the block's sample count as stored ('' when unknown).
        rows: the rows, in stored order.
    """

    dataset: str
    split: str
    data: str
    data_id: str
    samples: str
    rows: tuple[dict[str, str], ...]

    @property
    def key(self) -> tuple[str, str, str, str]:
        """(dataset, split, data, data_id)."""
        return (self.dataset, self.split, self.data, self.data_id)

    @property
    def title(self) -> str:
        """One line saying which data the block's numbers are on and where they come from."""
        n = f"{int(self.samples):,} samples" if self.samples.isdigit() else "samples unknown"
        if self.data == PAPER_DATA:
            return f"{self.dataset} {self.split}, the paper's data ({n}): transcribed, not recomputed"
        what = "the embedded generated dataset" if self.data == "embedded" else "real data"
        return f"{self.dataset} {self.split}, {what} ({n}, data id {self.data_id}): computed by trajset-bench"


def block_key(row: dict[str, str]) -> tuple[str, str, str, str]:
    """The block a row belongs to."""
    return (row["dataset"], row["split"], row["data"], row["data_id"])


def blocks(rows: Iterable[dict[str, str]]) -> list[Block]:
    """Rows grouped into blocks, in order of first appearance."""
    grouped: dict[tuple[str, str, str, str], list[dict[str, str]]] = {}
    for r in rows:
        grouped.setdefault(block_key(r), []).append(r)
    return [Block(*key, samples=group[0].get("samples", ""), rows=tuple(group)) for key, group in grouped.items()]


def ranked(rows: Sequence[dict[str, str]], primary: str) -> list[tuple[int | None, dict[str, str]]]:
    """`rows` sorted by `primary` (lower is better; ties keep stored order) with competition
    ranks (1, 2, 2, 4); rows without a value for it come last, unranked (None)."""

    def value(r: dict[str, str]) -> float | None:
        try:
            return float(r.get(primary, ""))
        except ValueError:
            return None

    scored = sorted((v, i) for i, r in enumerate(rows) if (v := value(r)) is not None)
    out: list[tuple[int | None, dict[str, str]]] = []
    previous: float | None = None
    rank = 0
    for position, (v, i) in enumerate(scored, start=1):
        if v != previous:
            rank, previous = position, v
        out.append((rank, rows[i]))
    out += [(None, r) for r in rows if value(r) is None]
    return out


def _describe(row: dict[str, str]) -> str:
    return row["label"] + (f" ({row['set_param']})" if row["set_param"] else "") + f" on {row['dataset']} {row['data']}"


def per_sample_rows(
    spec: TableSpec, rows: Sequence[dict[str, str]], sources: Sequence[Path], given: Sequence[Path] = ()
) -> tuple[list[RowErrors], list[str]]:
    """The per-sample errors to store beside a leaderboard of `rows`, and the computed rows
    left without (described in words). `sources` (the leaderboard's current file, an added
    CSV's own) contribute errors that give their row's stored numbers, silently dropping
    stale ones; each of `given` (`leaderboard build --per-sample`) must give the numbers of
    every leaderboard row it holds, or it is refused by name. Later files replace earlier ones."""
    columns = [c for c, _ in spec.metrics]
    computed = {row_key(r): r for r in rows if r["kind"] == COMPUTED}
    kept: dict[tuple[str, ...], RowErrors] = {}
    for path in sources:
        for e in read_per_sample(path, spec):
            if e.key in computed and matches(e, computed[e.key], columns):
                kept[e.key] = e
    for path in given:
        for e in read_per_sample(path, spec):
            row = computed.get(e.key)
            if row is None:
                continue
            if not matches(e, row, columns):
                bad = next(c for c in columns if FLOAT_FORMAT.format(e.mean(c)) != row.get(c, ""))
                raise DataFormatError(
                    f"the per-sample errors of {_describe(row)} give {bad} {FLOAT_FORMAT.format(e.mean(bad))}, "
                    f"the leaderboard holds {row.get(bad, '')!r}: they are not this row's",
                    path=path,
                )
            kept[e.key] = e
    lacking = [_describe(r) for k, r in computed.items() if k not in kept]
    return [kept[k] for k in computed if k in kept], lacking
