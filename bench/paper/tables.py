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
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any, Final

from bench.core.adapter import Adapter
from bench.core.atomic import write_text_atomic
from bench.core.compute import DEFAULT_COMPUTE, Compute
from bench.core.errors import BenchError, DataFormatError, MissingDataError, OutputError, UnknownNameError
from bench.core.outputs import check_not_dataroot, check_output_file, read_marker
from bench.core.unit_write import text_file, write_unit
from bench.paper.specs import (
    COLUMNS,
    EMBEDDED_EPOCHS,
    EXTRA_COLUMNS,
    FLOAT_FORMAT,
    GOLDEN_MIN_SEEDS,
    PER_SAMPLE,
    PROVENANCE_COLUMNS,
    SEED_STATS,
    SPREAD_SIGMAS,
    Profile,
    Row,
    TableSpec,
    paper_tolerance,
    seed_stats,
)

if TYPE_CHECKING:
    from bench.training.launch import Launcher
    from methods.config import TrainConfig


def _results_dir() -> Path:
    """`$TRAJSET_RESULTS_DIR`, else the `results` package's folder: the checkout's `results/`
    in a source or editable install, the installed copy of the stored CSVs otherwise."""
    if env := os.environ.get("TRAJSET_RESULTS_DIR"):
        return Path(env)
    import results

    return Path(results.__file__).resolve().parent


RESULTS_DIR: Final = _results_dir()


def metric_columns(spec: TableSpec, rows: Sequence[dict[str, Any]] = ()) -> tuple[str, ...]:
    """The metric columns of a table's CSV: the metrics, then (for a multi-seed spec, or rows
    computed at several seeds) each metric's seed std, min and max, and `n_seeds`."""
    base = tuple(c for c, _ in spec.metrics)
    if len(spec.seeds) == 1 and not any("n_seeds" in r for r in rows):
        return base
    return (*base, *(f"{c}_{s}" for c in base for s in SEED_STATS), "n_seeds")


def row_config(
    row: Row,
    dataset: str,
    profile: Profile = "embedded",
    seed: int = 0,
    overrides: Sequence[tuple[str, Any]] = (),
) -> TrainConfig:
    """The training config of a learned row: the profile's base for the row's method on
    `dataset` (the CPU config for `embedded`, `methods.config.paper_config` for `paper`),
    with the row's parameters, then `overrides` (config field, value; `table --override`).
    An override that names no field of the config is an `UnknownNameError`."""
    from bench.training.configs import named_configs, paper_config
    from methods.config import ConfigFieldError, make_config

    if profile == "embedded":
        # a method without a named CPU config (one a user added) starts from its class's
        # defaults, which are the CPU settings
        cpu = named_configs().get(f"{row.method}_cpu") or make_config(row.method)
        base = replace(cpu, epochs=EMBEDDED_EPOCHS)
    else:
        base = paper_config(row.method, dataset)
    name = f"{row.method}-{row.set_param or 'default'}-{profile}".replace("=", "")
    fields: dict[str, Any] = {"name": name, "dataset": dataset, "seed": seed, **dict(row.params)}
    known = set(base.__dataclass_fields__)
    unknown = sorted({field for field, _ in overrides} - known)
    if unknown:
        raise UnknownNameError(
            f"--override {', '.join(unknown)}: no such field of {type(base).__name__}; known: {', '.join(sorted(known))}"
        )
    try:
        return replace(base, **fields, **dict(overrides))
    except ConfigFieldError as exc:
        raise BenchError(f"--override {exc.field}: {exc.problem}") from None


def _provenance_fields() -> dict[str, Any]:
    from bench.core.provenance import code_version, git_sha

    return {"code_version": code_version(), "git_sha": git_sha() or ""}


def build_table(
    spec: TableSpec,
    datasets: Sequence[str],
    dataroots: dict[str, str | None],
    splits: dict[str, str],
    *,
    seed: int | None = None,
    seeds: Sequence[int] | None = None,
    progress: bool = False,
    profile: Profile = "embedded",
    store: Path | None = None,
    rows: Sequence[Row] | None = None,
    workers: int = 1,
    overrides: Sequence[tuple[str, Any]] = (),
    jobs: int = 1,
    launcher: Launcher | None = None,
    compute: Compute = DEFAULT_COMPUTE,
) -> list[dict[str, Any]]:
    """Compute every row of `spec` (or just `rows`) on each dataset; one dict per (row,
    dataset). Learned rows train through the run store (`bench.training.store.ensure_run`), once per
    seed: `seeds` (default the spec's; `seed` is the one-seed shorthand); a multi-seed spec
    reports each metric's mean over them with its std, min and max (`metric_columns`).
    Baseline rows read their split with `workers` processes (the numbers do not depend on it);
    `overrides` (config field, value) apply to every learned row's config (`row_config`).
    The runs the store lacks train first, `jobs` at once, through `launcher` (None: in this
    process; `bench.training.launch.launch_runs`); training and the learned rows' scoring run
    on `compute` (device; precision and batch of the scoring forward passes)."""
    from bench.core.registry import LEARNED
    from bench.datasets import data_id, open_dataset
    from bench.evaluation.harness import evaluate_method
    from bench.training.launch import launch_runs

    if seed is not None and seeds is not None:
        raise ValueError("give seed or seeds, not both")
    chosen = (seed,) if seed is not None else tuple(seeds) if seeds is not None else spec.seeds
    if not chosen:
        raise ValueError(f"{spec.name}: no seeds to compute")

    blocks = {d.dataset: d for d in spec.datasets}
    unknown = [name for name in datasets if name not in blocks]
    if unknown:
        raise UnknownNameError(f"table {spec.name} has no {unknown[0]!r} block; known: {', '.join(blocks)}")
    for row in rows if rows is not None else spec.rows:  # a bad override fails before any work
        if row.method in LEARNED:
            for name in datasets:
                row_config(row, name, profile, chosen[0], overrides)
    adapters = []
    for name in datasets:  # open every block first, so a bad dataroot fails before any work
        block = blocks[name]
        root = dataroots.get(name)
        split = splits.get(name) or (block.embedded_split if root is None else block.real_split)
        adapters.append((name, root, open_dataset(name, root, split)))
    pending = [
        (learned_config(row, adapter, profile, s, overrides), root)
        for _name, root, adapter in adapters
        for row in (rows if rows is not None else spec.rows)
        if row.method in LEARNED
        for s in chosen
    ]
    launch_runs(pending, store=store, launcher=launcher, jobs=jobs, progress=progress, device=compute.device)
    out = []
    for _name, root, adapter in adapters:
        identity = data_id(adapter, root)
        for row in rows if rows is not None else spec.rows:
            record = base_record(spec, row, adapter, root, chosen, identity)
            per_seed = []
            for s in chosen:
                if row.method in LEARNED:
                    metrics = _learned_metrics(
                        spec, row, adapter, root, profile, s, store, progress, overrides, compute
                    )
                else:
                    result = evaluate_method(
                        adapter,
                        row.method,
                        flavour=spec.flavour,
                        seed=s,
                        ks=spec.ks,
                        progress=progress,
                        workers=workers,
                    )
                    metrics = {**result.metrics, PER_SAMPLE: result.per_sample}
                per_seed.append(metrics)
            if row.method in LEARNED:
                record.update(
                    set_size=per_seed[0].get("set_size") or "",
                    config_hash=";".join(m["config_hash"] for m in per_seed),
                    run_key=";".join(m["run_key"] for m in per_seed),
                )
            record["samples"] = int(per_seed[0]["samples"])
            record.update(seed_means(spec, per_seed))
            record[PER_SAMPLE] = tuple(m[PER_SAMPLE] for m in per_seed)
            out.append(record)
    return out


def table_runs(
    spec: TableSpec,
    datasets: Sequence[str],
    dataroots: dict[str, str | None],
    splits: dict[str, str],
    *,
    seeds: Sequence[int] | None = None,
    profile: Profile = "embedded",
    rows: Sequence[Row] | None = None,
    overrides: Sequence[tuple[str, Any]] = (),
) -> list[tuple[TrainConfig, str | None]]:
    """The (config, dataroot) of every learned run `build_table` trains for these arguments,
    found without opening a dataset (`table --dry-run`): a block's split is the one
    `--split` names, else the block's embedded or real split, as `build_table` opens it."""
    from bench.core.registry import LEARNED

    blocks = {d.dataset: d for d in spec.datasets}
    chosen = tuple(seeds) if seeds is not None else spec.seeds
    out: list[tuple[TrainConfig, str | None]] = []
    for name in datasets:
        block = blocks[name]
        root = dataroots.get(name)
        split = splits.get(name) or (block.embedded_split if root is None else block.real_split)
        for row in rows if rows is not None else spec.rows:
            if row.method in LEARNED:
                out += [(replace(row_config(row, name, profile, s, overrides), val_split=split), root) for s in chosen]
    return out


def base_record(
    spec: TableSpec, row: Row, adapter: Adapter, root: str | Path | None, seeds: Sequence[int], identity: str
) -> dict[str, Any]:
    """A row's identity and provenance before its metrics: which table, row and split, on
    which data (`data_id`: `bench.datasets.data_id`), at which seeds, by which code."""
    return {
        "table": spec.name,
        "label": row.label,
        "method": row.method,
        "dataset": adapter.name,
        "split": adapter.split,
        "protocol": adapter.protocol.name,
        "data": "embedded" if root is None else "real",
        "data_id": identity,
        "flavour": spec.flavour,
        "seed": ";".join(str(s) for s in seeds),
        "set_param": row.set_param,
        "set_size": "",
        **_provenance_fields(),
        "config_hash": "",
        "run_key": "",
    }


def seed_means(spec: TableSpec, per_seed: Sequence[dict[str, Any]]) -> dict[str, float | int]:
    """Each metric column of a row from its per-seed metrics (harness keys: `minADE_5`):
    the value itself for a one-seed spec; else the mean, sample std (ddof 1; 0 for one
    seed), min, max and n (`bench.paper.specs.seed_stats`). A metric the results lack is a
    `DataFormatError` naming it."""
    lacking = sorted({key for _, key in spec.metrics for m in per_seed if key not in m})
    if lacking:
        raise DataFormatError(f"table {spec.name} needs {', '.join(lacking)}, which the results do not have")

    stats = len(spec.seeds) > 1 or len(per_seed) > 1
    out: dict[str, float | int] = {}
    for col, key in spec.metrics:
        values = [float(m[key]) for m in per_seed]
        if not stats:
            out[col] = values[0]
            continue
        s = seed_stats(values)
        out.update({col: s["mean"], f"{col}_std": s["std"], f"{col}_min": s["min"], f"{col}_max": s["max"]})
    if stats:
        out["n_seeds"] = len(per_seed)
    return out


def learned_config(
    row: Row, adapter: Adapter, profile: Profile, seed: int, overrides: Sequence[tuple[str, Any]] = ()
) -> TrainConfig:
    """The training config of a learned row's run on a block: the row's config for the
    block's dataset, validated on the block's split."""
    return replace(row_config(row, adapter.name, profile, seed, overrides), val_split=adapter.split)


def _learned_metrics(
    spec: TableSpec,
    row: Row,
    adapter: Adapter,
    root: str | None,
    profile: Profile,
    seed: int,
    store: Path | None,
    progress: bool,
    overrides: Sequence[tuple[str, Any]] = (),
    compute: Compute = DEFAULT_COMPUTE,
) -> dict[str, Any]:
    """Train (or find) the row's run and score it on the block's split, on `compute`."""
    from bench.training import evaluate_run
    from bench.training.store import config_hash, ensure_run, run_key

    config = learned_config(row, adapter, profile, seed, overrides)
    run_dir = ensure_run(config, root, store=store, progress=progress, device=compute.device)
    result = evaluate_run(run_dir, flavour=spec.flavour, ks=spec.ks, compute=compute)
    metrics = result.as_dict()
    metrics.update(config_hash=config_hash(config), run_key=run_key(config, root), **{PER_SAMPLE: result.per_sample})
    return metrics


def format_rows(spec: TableSpec, rows: Sequence[dict[str, Any]]) -> str:
    """CSV text with fixed column order, float format and newline (LF) line endings: the row's
    identity, its metrics, then its provenance (code version, git SHA, config hash, run key)."""
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    cols = [*COLUMNS, *EXTRA_COLUMNS, *metric_columns(spec, rows), *PROVENANCE_COLUMNS, "source"]
    writer.writerow(cols)
    for row in rows:
        values = {**row, "source": "computed by trajset-bench"}
        writer.writerow(
            [FLOAT_FORMAT.format(values[c]) if isinstance(values[c], float) else values.get(c, "") for c in cols]
        )
    return buf.getvalue()


def write_atomic(path: Path, text: str) -> None:
    """Write `text` to `path` via a temporary file and a rename."""
    write_text_atomic(path, text)


def starts_with_header(path: Path, columns: Sequence[str]) -> bool:
    """Whether the CSV at `path` starts with the header `columns` (how the suite knows a CSV
    of its own before replacing it); False for a file that cannot be read as a CSV."""
    try:
        with path.open(newline="", encoding="utf-8") as fh:
            header = next(csv.reader(fh), [])
    except (OSError, UnicodeDecodeError, csv.Error):
        return False
    return tuple(header[: len(columns)]) == tuple(columns)


def _is_table_csv(path: Path) -> bool:
    """Whether `path` starts with the header every table CSV of the suite has."""
    return starts_with_header(path, COLUMNS)


def check_table_output(path: Path, *, dataroots: Sequence[Path | str | None] = ()) -> None:
    """Refuse, before any work, a table CSV path that overlaps a dataroot, is a folder, sits
    under a file, or would replace a file the suite did not write: an existing CSV is replaced
    only in a folder the suite created or when it is one of the suite's table CSVs."""
    check_not_dataroot(path.parent, dataroots, "--out")
    check_output_file(path, dataroots=dataroots)
    if path.exists() and read_marker(path.parent) != "tables" and not _is_table_csv(path):
        raise OutputError(
            "exists and is not a trajset-bench table CSV; the suite replaces only its own files, "
            "so choose another --out",
            path=path,
        )


def write_table(path: Path, text: str) -> None:
    """Write a table CSV atomically (`bench.core.unit_write`: a refusal of the file system is
    one line naming the file); a folder this call creates is marked as the suite's."""
    write_unit([text_file(path, text)], mark="tables")


def read_csv(path: Path) -> list[dict[str, str]]:
    """Rows of a stored CSV (errors name the file)."""
    if not path.is_file():
        raise MissingDataError("CSV does not exist", path=path)
    try:
        with path.open(newline="") as fh:
            return list(csv.DictReader(fh))
    except (csv.Error, UnicodeDecodeError) as exc:
        raise DataFormatError(f"malformed CSV ({exc})", path=path) from None


GOLDEN_KEY: Final = (
    "label",
    "set_param",
    "dataset",
    "split",
)  # set_param keeps rows of one label apart (WCE at tau 2 / 3 / 1000)


def golden_csv(folder: Path, name: str) -> Path:
    """The golden copy of table `name` in `folder`: one file for every machine."""
    return folder / f"{name}.csv"


def spread_tolerance(std: float, floor: float) -> float:
    """How far a one-seed learned cell may lie from its golden mean: `SPREAD_SIGMAS` sample
    stds of the golden's seeds, at least `floor` (the spec's `learned_tolerance`)."""
    return max(SPREAD_SIGMAS * std, floor)


def golden_spread_problems(golden: Sequence[dict[str, str]], spec: TableSpec) -> list[str]:
    """Learned rows of a golden that lack the seed spread the tolerance rule needs: fewer
    than `GOLDEN_MIN_SEEDS` seeds, or a spread tolerance column with no `<column>_std`."""
    from bench.core.registry import LEARNED

    problems = []
    for row in golden:
        if row.get("method") not in LEARNED:
            continue
        k = tuple(row.get(c, "") for c in GOLDEN_KEY)
        try:
            n = int(row.get("n_seeds") or 0)
        except ValueError:
            n = 0
        if n < GOLDEN_MIN_SEEDS:
            problems.append(
                f"{k}: the golden has {n} seed(s), the spread tolerance needs {GOLDEN_MIN_SEEDS} "
                f"(recompute it with `table {spec.name.removeprefix('table_')} --seeds 0 1 2 3 4 --update-goldens`)"
            )
            continue
        for col, floor in spec.learned_tolerance:
            if floor and not _is_float(row.get(f"{col}_std", "")):
                problems.append(f"{k} {col}: the golden has no {col}_std")
    return problems


def cell_difference(where: str, computed: str, golden: str) -> tuple[float | None, str | None]:
    """|computed - golden| of one CSV cell, and the problem when the two differ but are not
    both numbers (naming `where`, the row key and column); (None, None) for identical text."""
    if computed == golden:
        return None, None
    try:
        return abs(float(computed) - float(golden)), None
    except ValueError:
        return None, f"{where}: computed {computed!r}, golden {golden!r}"


def _is_float(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def compare_to_golden(
    computed: Sequence[dict[str, str]], golden: Sequence[dict[str, str]], spec: TableSpec
) -> list[str]:
    """Differences beyond the spec's tolerances, one line each (empty when they agree).

    Baseline cells: within `spec.tolerance` of the golden. Learned cells: within
    `spread_tolerance(golden <column>_std, floor)` of the golden mean, the floor from
    `spec.learned_tolerance` (a floor of 0 keeps the column exact); a golden without that
    spread is itself a problem (`golden_spread_problems`). The same rule on every machine."""
    from bench.core.registry import LEARNED

    gold = {tuple(r[k] for k in GOLDEN_KEY): r for r in golden}
    problems = golden_spread_problems(golden, spec)
    for row in computed:
        k = tuple(row[c] for c in GOLDEN_KEY)
        if k not in gold:
            problems.append(f"{k}: not in the golden CSV")
            continue
        learned = row["method"] in LEARNED
        for col, tol in spec.learned_tolerance if learned else spec.tolerance:
            a, b = row.get(col, ""), gold[k].get(col, "")
            diff, problem = cell_difference(f"{k} {col}", a, b)
            if problem is not None:
                problems.append(problem)
            if diff is None:
                continue
            std = gold[k].get(f"{col}_std", "")
            if learned and tol and _is_float(std):
                rule = f"{spread_tolerance(float(std), tol):.4f} = max({SPREAD_SIGMAS:g} x std {float(std):.4f}, floor {tol:g})"
                tol = spread_tolerance(float(std), tol)
            else:
                rule = f"{tol:g}"
            if not diff <= tol:  # a NaN difference is a break, never a pass
                problems.append(f"{k} {col}: computed {float(a):.4f}, golden {float(b):.4f} (tolerance {rule})")
    missing = set(gold) - {tuple(r[c] for c in GOLDEN_KEY) for r in computed}
    problems += [f"{k}: in the golden CSV but not computed" for k in sorted(missing)]
    return problems


def column_tolerances(spec: TableSpec, golden: Sequence[dict[str, str]]) -> list[dict[str, Any]]:
    """Per learned golden cell: its mean, std, seed count and the resulting tolerance, one
    dict per (row, dataset, column) (the README's tolerance table is made from these)."""
    from bench.core.registry import LEARNED

    out = []
    for row in golden:
        if row.get("method") not in LEARNED:
            continue
        for col, floor in spec.learned_tolerance:
            if not floor or not _is_float(row.get(f"{col}_std", "")):
                continue
            std = float(row[f"{col}_std"])
            out.append(
                {
                    "label": row["label"],
                    "dataset": row["dataset"],
                    "column": col,
                    "mean": float(row[col]),
                    "std": std,
                    "n_seeds": int(row["n_seeds"]),
                    "tolerance": spread_tolerance(std, floor),
                }
            )
    return out


def adjacent_differences(spec: TableSpec, golden: Sequence[dict[str, str]]) -> list[dict[str, Any]]:
    """For each dataset and spread-checked column, the difference of golden means between
    consecutive learned rows in the table's order, and whether it lies inside the spread: no
    larger than the wider of the two cells' tolerances, so a one-seed run cannot tell the
    two rows apart (such a difference is not a result on this profile)."""
    cells = {(c["label"], c["dataset"], c["column"]): c for c in column_tolerances(spec, golden)}
    learned = [r for r in spec.rows if any(label == r.label for label, _, _ in cells)]
    out = []
    for dataset in dict.fromkeys(d for _, d, _ in cells):
        for col, floor in spec.learned_tolerance:
            if not floor:
                continue
            for a, b in zip(learned, learned[1:], strict=False):
                ca, cb = cells.get((a.label, dataset, col)), cells.get((b.label, dataset, col))
                if ca is None or cb is None:
                    continue
                diff = cb["mean"] - ca["mean"]
                tolerance = max(ca["tolerance"], cb["tolerance"])
                out.append(
                    {
                        "dataset": dataset,
                        "column": col,
                        "rows": (a.label, b.label),
                        "difference": diff,
                        "tolerance": tolerance,
                        "inside": abs(diff) <= tolerance,
                    }
                )
    return out


def tolerance_report(spec: TableSpec, golden: Sequence[dict[str, str]]) -> str:
    """Markdown: each learned cell's golden mean, std, seeds and tolerance, each column's range
    of tolerances, and the adjacent-row differences that lie inside the spread
    (`trajset-bench table NAME --tolerances`; docs/tolerances.md is its output for main)."""
    cells = column_tolerances(spec, golden)
    lines = [
        f"# Tolerances of {spec.name} (embedded profile)",
        "",
        f"Generated from `results/embedded/{spec.name}.csv` by `trajset-bench table "
        f"{spec.name.removeprefix('table_')} --tolerances`. A one-seed learned cell passes within",
        f"mean ± max({SPREAD_SIGMAS:g} std, floor) of its golden; std is the sample std over the golden's "
        "seeds; baseline cells keep their fixed tolerance.",
        "",
        "## Each column",
        "",
        "| dataset | column | floor | tolerance min | median | max |",
        "|---|---|---|---|---|---|",
    ]
    for dataset in dict.fromkeys(c["dataset"] for c in cells):
        for col, floor in spec.learned_tolerance:
            tols = sorted(c["tolerance"] for c in cells if c["dataset"] == dataset and c["column"] == col)
            if tols:
                median = (
                    tols[len(tols) // 2] if len(tols) % 2 else (tols[len(tols) // 2 - 1] + tols[len(tols) // 2]) / 2
                )
                lines.append(f"| {dataset} | {col} | {floor:g} | {tols[0]:.3f} | {median:.3f} | {tols[-1]:.3f} |")
    lines += ["", "## Adjacent rows inside the spread", ""]
    lines += [
        "Consecutive learned rows whose golden means differ by no more than the wider of their two",
        "tolerances: a one-seed run cannot order them, so their order is not a result on this profile.",
        "",
        "| dataset | column | rows | difference | tolerance |",
        "|---|---|---|---|---|",
    ]
    diffs = adjacent_differences(spec, golden)
    for d in diffs:
        if d["inside"]:
            lines.append(
                f"| {d['dataset']} | {d['column']} | {d['rows'][0]} → {d['rows'][1]} | "
                f"{d['difference']:+.3f} | {d['tolerance']:.3f} |"
            )
    inside = sum(d["inside"] for d in diffs)
    lines += ["", f"{inside} of {len(diffs)} adjacent differences lie inside the spread.", ""]
    lines += [
        "## Every learned cell",
        "",
        "| row | dataset | column | mean | std | seeds | tolerance |",
        "|---|---|---|---|---|---|---|",
    ]
    lines += [
        f"| {c['label']} | {c['dataset']} | {c['column']} | {c['mean']:.4f} | {c['std']:.4f} | "
        f"{c['n_seeds']} | {c['tolerance']:.4f} |"
        for c in cells
    ]
    return "\n".join(lines) + "\n"


PAPER_KEY: Final = ("method", "set_param", "dataset", "split")


def read_paper_cells(spec: TableSpec) -> dict[tuple[str, str, str, str, str], float]:
    """The paper's cells of `spec`, transcribed in `results/paper/<short name>.csv` (long form:
    one row per cell), keyed by (method, set_param, dataset, split, metric key)."""
    path = RESULTS_DIR / "paper" / f"{spec.name.removeprefix('table_')}.csv"
    cells = {}
    for r in read_csv(path):
        try:
            cells[(r["method"], r["set_param"], r["dataset"], r["split"], r["metric"])] = float(r["value"])
        except (KeyError, ValueError):
            raise DataFormatError(
                f"row {r} is not a transcribed cell (method, set_param, dataset, metric, value)", path=path
            ) from None
    return cells


@dataclass(frozen=True)
class PaperCell:
    """One computed cell beside the paper's: ours, the paper's, and whether they agree."""

    label: str
    dataset: str
    column: str
    ours: float
    paper: float
    tolerance: float

    @property
    def difference(self) -> float:
        """Ours - paper."""
        return self.ours - self.paper

    @property
    def within(self) -> bool:
        """Whether |ours - paper| <= tolerance."""
        return abs(self.difference) <= self.tolerance + 1e-12


def paper_cells(computed: Sequence[dict[str, str]], spec: TableSpec) -> list[PaperCell]:
    """Every real-data cell of `computed` that the paper also reports (same method, set
    parameter, dataset and split), beside the paper's value. Embedded rows are never
    compared: they are not the paper's data."""
    cells = read_paper_cells(spec)
    out = []
    for row in computed:
        if row.get("data") != "real":
            continue
        for col, metric in spec.metrics:
            key = (row["method"], row["set_param"], row["dataset"], row["split"], metric)
            if key in cells:
                out.append(
                    PaperCell(row["label"], row["dataset"], col, float(row[col]), cells[key], paper_tolerance(col))
                )
    return out


def reproduction_report(cells: Sequence[PaperCell]) -> str:
    """CSV: label, dataset, column, ours, paper, difference, tolerance, within."""
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(["label", "dataset", "column", "ours", "paper", "difference", "tolerance", "within"])
    for c in cells:
        writer.writerow(
            [
                c.label,
                c.dataset,
                c.column,
                f"{c.ours:.4f}",
                f"{c.paper:g}",
                f"{c.difference:+.4f}",
                f"{c.tolerance:g}",
                "yes" if c.within else "no",
            ]
        )
    return buf.getvalue()


def compare_to_paper(computed: Sequence[dict[str, str]], spec: TableSpec) -> list[str]:
    """The cells outside the tolerance, one line each (empty when everything reproduces)."""
    return [
        f"{c.label} / {c.dataset} {c.column}: computed {c.ours:.3f}, paper {c.paper:.3f} (tolerance {c.tolerance})"
        for c in paper_cells(computed, spec)
        if not c.within
    ]
