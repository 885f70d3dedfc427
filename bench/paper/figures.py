"""The paper's figures as declarative specs, regenerated as a CSV of their data and a PNG.

A figure is a grid: variants (label, learned method, the table row's set parameters,
figure-specific config overrides) crossed with a parameter grid (config field -> values),
each point trained at every seed through the run store (`bench.training.store.ensure_run`), so a
figure and a table that share a config train it once. Seed statistics (mean, sample std,
min, max, n) are computed here, in one place; the golden copies live in
`results/embedded/fig_*.csv` and the tolerances of their comparison in each spec.

A figure runs on the embedded dataset by default, or on any dataset and dataroot
(`build_figure(..., dataset=, dataroot=, split=)`, the CLI's `--datasets`, `--dataroot`,
`--split`); every CSV row and the PNG's title carry the data (`embedded` / `real`) and its
`bench.datasets.data_id`.
"""

from __future__ import annotations

import csv
import io
import itertools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any, Final

import numpy as np

from bench.core.compute import DEFAULT_COMPUTE, Compute
from bench.core.errors import DataFormatError, MissingDataError, OutputError
from bench.core.outputs import check_not_dataroot, check_output_file, read_marker
from bench.core.png import is_suite_png
from bench.core.unit_write import UnitFile, text_file, write_unit
from bench.paper.specs import (
    DATA_COLUMNS,
    FIGURE_COLUMNS,
    FIGURE_PROVENANCE_COLUMNS,
    FLOAT_FORMAT,
    SEED_STATS,
    SOURCE,
    FigureSpec,
    Point,
    Row,
    Variant,
    seed_stats,
)
from bench.paper.tables import cell_difference, read_csv, row_config, starts_with_header

if TYPE_CHECKING:
    from bench.core.typing import NDArrayAny
    from bench.training.launch import Launcher
    from methods.config import TrainConfig


@dataclass(frozen=True)
class FigureData:
    """The data a figure is computed on, and where its runs train and are scored.

    Attributes:
        dataroot: the dataset folder, or None for the embedded dataset.
        data_id: `bench.datasets.data_id` of the split the figure scores (or draws from).
        compute: the device (and scoring precision and batch) of its runs.
    """

    dataroot: str | None
    data_id: str
    compute: Compute = DEFAULT_COMPUTE

    @property
    def kind(self) -> str:
        """`embedded` or `real`, as in the tables' `data` column."""
        return "embedded" if self.dataroot is None else "real"

    def columns(self) -> dict[str, str]:
        """The `DATA_COLUMNS` of every CSV row."""
        return {"data": self.kind, "data_id": self.data_id}

    def title(self) -> str:
        """The title's note on the data: `, real data 3f2a1c0b9e8d`."""
        return f", {self.kind} data {self.data_id}"


def grid_points(spec: FigureSpec) -> list[Point]:
    """Every point of the spec's parameter grid, in grid order ((field, value), ...)."""
    fields = [f for f, _ in spec.grid]
    return [tuple(zip(fields, values, strict=True)) for values in itertools.product(*(v for _, v in spec.grid))]


def _tag(value: Any) -> str:
    return f"{value:g}" if isinstance(value, float) else str(value)


def figure_config(spec: FigureSpec, variant: Variant, point: Point, seed: int) -> TrainConfig:
    """The training config of one figure point: the table row's embedded config (same name,
    so a point equal to a table row is that row's run), the spec's epochs and split, and the
    variant's and point's overrides, each one that changes the config named in the run name."""
    base = row_config(Row(variant.label, variant.method, variant.params, variant.set_param), spec.dataset, seed=seed)
    base = replace(base, val_split=spec.split if spec.kind != "sets" else None)
    overrides = {"epochs": spec.epochs, **dict(variant.extra), **dict(point)}
    changed = [(k, v) for k, v in overrides.items() if getattr(base, k) != v]
    name = base.name + "".join(f"-{k}{_tag(v)}" for k, v in changed)
    return replace(base, name=name, **overrides)


@dataclass(frozen=True)
class Measurement:
    """One trained run of a figure point and what it measured on the spec's split."""

    variant: Variant
    point: Point
    seed: int
    config: TrainConfig
    run_dir: Path
    metrics: dict[str, Any]
    config_hash: str
    run_key: str


def measure(
    spec: FigureSpec,
    seeds: Sequence[int],
    *,
    store: Path | None = None,
    progress: bool = False,
    dataroot: str | None = None,
    compute: Compute = DEFAULT_COMPUTE,
) -> list[Measurement]:
    """Train (or find in the run store) every (variant, grid point, seed) of `spec` on
    `dataroot` (None: the embedded dataset) and score it on the spec's split
    (`bench.training.evaluate_run`, paper flavour), on `compute`."""
    from bench.training import evaluate_run
    from bench.training.store import config_hash, ensure_run, run_key

    out = []
    for variant in spec.variants:
        for point in grid_points(spec):
            for seed in seeds:
                config = figure_config(spec, variant, point, seed)
                run_dir = ensure_run(config, dataroot, store=store, progress=progress, device=compute.device)
                metrics = evaluate_run(run_dir, split="val", compute=compute).as_dict()  # the run's val_split
                out.append(
                    Measurement(
                        variant, point, seed, config, run_dir, metrics, config_hash(config), run_key(config, dataroot)
                    )
                )
    return out


def _stat_fields(column: str, values: Sequence[float]) -> dict[str, Any]:
    """`column` (the mean), `column_std`, `_min`, `_max` and `column_per_seed` ('a;b;c')."""
    s = seed_stats(values)
    return {
        column: s["mean"],
        **{f"{column}_{k}": float(s[k]) for k in SEED_STATS},
        f"{column}_per_seed": ";".join(FLOAT_FORMAT.format(v) for v in values),
    }


def _stat_columns(column: str) -> tuple[str, ...]:
    return (column, *(f"{column}_{k}" for k in SEED_STATS), f"{column}_per_seed")


def _provenance(group: Sequence[Measurement]) -> dict[str, Any]:
    from bench.core.provenance import code_version, git_sha

    return {
        "code_version": code_version(),
        "git_sha": git_sha() or "",
        "config_hash": ";".join(m.config_hash for m in group),
        "run_key": ";".join(m.run_key for m in group),
        "source": SOURCE,
    }


def _groups(measurements: Sequence[Measurement]) -> list[list[Measurement]]:
    """The measurements of each (variant, point), seeds in order, in spec order."""
    groups: dict[tuple[str, Point], list[Measurement]] = {}
    for m in measurements:
        groups.setdefault((m.variant.label, m.point), []).append(m)
    return list(groups.values())


@dataclass(frozen=True)
class FigureResult:
    """A computed figure: its CSV rows (column order fixed) and how to draw its PNG."""

    spec: FigureSpec
    columns: tuple[str, ...]
    rows: list[dict[str, Any]]
    draw: Callable[[Path], Path] = field(compare=False)


def _measured(
    spec: FigureSpec, seeds: Sequence[int], store: Path | None, progress: bool, data: FigureData
) -> list[list[Measurement]]:
    """The spec's measurements on `data`, grouped by (variant, grid point) over seeds."""
    return _groups(measure(spec, seeds, store=store, progress=progress, dataroot=data.dataroot, compute=data.compute))


def _identity(spec: FigureSpec, label: str) -> dict[str, Any]:
    return {"figure": spec.name, "latex_label": spec.latex_label, "label": label}


def _seed_columns(seeds: Sequence[int]) -> dict[str, Any]:
    return {"seeds": ";".join(str(s) for s in seeds), "n_seeds": len(seeds)}


def build_grid(
    spec: FigureSpec, seeds: Sequence[int], store: Path | None, progress: bool, data: FigureData
) -> FigureResult:
    """Metrics per (variant, grid point): the mean over seeds with std, min, max and n."""
    from bench.paper.drawing import plot_grid

    fields = [f for f, _ in spec.grid]
    rows = []
    for group in _measured(spec, seeds, store, progress, data):
        first = group[0]
        record: dict[str, Any] = {
            **_identity(spec, first.variant.label),
            "method": first.variant.method,
            "dataset": spec.dataset,
            "split": spec.split,
            **data.columns(),
            **{f: v for f, v in first.point},
            "n_train": _train_count(first.run_dir),
            "samples": int(first.metrics["samples"]),
            **_seed_columns([m.seed for m in group]),
        }
        for col, key in spec.metrics:
            record.update(_stat_fields(col, [float(m.metrics[key]) for m in group]))
        rows.append({**record, **_provenance(group)})
    columns = (
        *FIGURE_COLUMNS,
        "method",
        "dataset",
        "split",
        *DATA_COLUMNS,
        *fields,
        "n_train",
        "samples",
        "seeds",
        "n_seeds",
        *(c for col, _ in spec.metrics for c in _stat_columns(col)),
        *FIGURE_PROVENANCE_COLUMNS,
    )
    x = fields[0]
    metrics = [c for c, _ in spec.metrics]
    return FigureResult(spec, columns, rows, lambda path: plot_grid(rows, spec, x, metrics, path, data=data.title()))


def _train_count(run_dir: Path) -> int:
    """Training samples a run was fitted on (its fraction of the train split)."""
    from bench.core.jsonio import read_json_object
    from bench.training import read_run_config

    config = read_run_config(run_dir / "config.json")
    n = int(read_json_object(run_dir / "run.json", what="run metadata")["samples"]["train"])
    return n if config.train_fraction >= 1 else max(1, math.ceil(config.train_fraction * n))


def build_dac_by_rank(
    spec: FigureSpec, seeds: Sequence[int], store: Path | None, progress: bool, data: FigureData
) -> FigureResult:
    """Long form (lambda, rank, DAC): the DAC of the i-th most likely mode, mean over seeds."""
    from bench.paper.drawing import plot_dac_by_rank

    fields = [f for f, _ in spec.grid]
    rows = []
    for group in _measured(spec, seeds, store, progress, data):
        first = group[0]
        by_rank = [list(m.metrics["DAC_by_rank"]) for m in group]
        if min(len(r) for r in by_rank) < spec.ranks:
            raise DataFormatError(
                f"{spec.name}: a run scored fewer than {spec.ranks} mode ranks (its set is smaller)",
                path=first.run_dir,
            )
        for rank in range(1, spec.ranks + 1):
            rows.append(
                {
                    **_identity(spec, first.variant.label),
                    **{f: v for f, v in first.point},
                    "rank": rank,
                    **_stat_fields("DAC", [r[rank - 1] for r in by_rank]),
                    "dataset": spec.dataset,
                    "split": spec.split,
                    **data.columns(),
                    "samples": int(first.metrics["samples"]),
                    **_seed_columns([m.seed for m in group]),
                    **_provenance(group),
                }
            )
    columns = (
        *FIGURE_COLUMNS,
        *fields,
        "rank",
        *_stat_columns("DAC"),
        "dataset",
        "split",
        *DATA_COLUMNS,
        "samples",
        "seeds",
        "n_seeds",
        *FIGURE_PROVENANCE_COLUMNS,
    )
    return FigureResult(
        spec, columns, rows, lambda path: plot_dac_by_rank(rows, spec, fields[0], path, data=data.title())
    )


@dataclass(frozen=True)
class Predictions:
    """A run's top modes on its cached split: (B, k, T, 2) agent-frame metres, (B, k)
    probabilities, (B, k) off-road flags (the DAC points rule), and the cache they came from."""

    trajectories: NDArrayAny
    probabilities: NDArrayAny
    offroad: NDArrayAny
    cache_dir: Path


def predictions(run_dir: Path, split: str = "val", compute: Compute = DEFAULT_COMPUTE) -> Predictions:
    """Decode a finished run's top-10 modes on its `split` cache (the role, `val` or `train`,
    whatever the split's name), on `compute`, and test each on the map."""
    from bench.core.geometry import agent_to_global
    from bench.core.scoring import offroad_matrix
    from bench.datasets import open_dataset
    from bench.inputs.feature_cache import FeatureCache
    from bench.training import load_trained, predict_cache

    _config, head, trunk, meta = load_trained(run_dir)
    cache_dir = run_dir / "features" / split
    cache = FeatureCache(cache_dir)
    part = predict_cache(head, trunk, cache_dir, np.arange(len(cache)), compute, verified=True)  # FeatureCache did
    poses = np.asarray(cache.poses)
    world = np.stack([agent_to_global(t, p[:2], float(p[2])) for t, p in zip(part["trajectories"], poses, strict=True)])
    adapter = open_dataset(meta["dataset"], meta["dataroot"], meta[f"{split}_split"])
    offroad = offroad_matrix(adapter, cache.map_refs, cache.keys, world, flavour="paper")
    return Predictions(part["trajectories"], part["probabilities"], offroad, cache_dir)


def pick_scene(dac_per_model: Sequence[NDArrayAny]) -> int:
    """The sample where the models' top-k DAC differ most (max - min over models); ties go
    to the largest DAC gain of the last model over the first, then to the lowest index."""
    d = np.stack([np.asarray(a, dtype=np.float64) for a in dac_per_model])
    spread = d.max(0) - d.min(0)
    gain = d[-1] - d[0]
    order = np.lexsort((np.arange(d.shape[1]), -gain, -spread))
    return int(order[0])


def build_qualitative(
    spec: FigureSpec, seeds: Sequence[int], store: Path | None, progress: bool, data: FigureData
) -> FigureResult:
    """One val scene, one panel per grid point: the input raster and the top-k modes, with a
    CSV of the drawn trajectories (agent frame, metres), probabilities and on-road flags."""
    from bench.core.metrics import per_sample_dac
    from bench.inputs.feature_cache import FeatureCache
    from bench.paper.drawing import plot_qualitative

    field_name = spec.grid[0][0]
    group = list(measure(spec, seeds[:1], store=store, progress=progress, dataroot=data.dataroot, compute=data.compute))
    preds = [predictions(m.run_dir, "val", data.compute) for m in group]  # the run's cache of its val_split, spec.split
    dac = [per_sample_dac(p.offroad, p.probabilities, spec.top_k) for p in preds]
    index = pick_scene(dac)
    cache = FeatureCache(preds[0].cache_dir)
    key = cache.keys[index]
    gt = np.asarray(cache.futures[index], dtype=np.float64)
    rows: list[dict[str, Any]] = []
    panels = []
    for m, p, d in zip(group, preds, dac, strict=True):
        value = dict(m.point)[field_name]
        common = {
            **_identity(spec, f"{m.variant.label}, {field_name} = {_tag(value)}"),
            field_name: value,
            "sample_index": index,
            "sample_key": key,
            "dataset": spec.dataset,
            "split": spec.split,
            **data.columns(),
            "seed": m.seed,
            f"DAC{spec.top_k}_scene": float(d[index]),
        }
        prov = _provenance([m])
        modes = []
        for rank in range(spec.top_k):
            traj = p.trajectories[index, rank]
            prob = float(p.probabilities[index, rank])
            onroad = int(not p.offroad[index, rank])
            modes.append((traj, prob, bool(onroad)))
            for step, (x, y) in enumerate(traj, start=1):
                rows.append(
                    {**common, "kind": "mode", "mode_rank": rank + 1, "probability": prob, "onroad": onroad}
                    | {"step": step, "x_m": float(x), "y_m": float(y), **prov}
                )
        for step, (x, y) in enumerate(gt, start=1):
            rows.append(
                {**common, "kind": "ground_truth", "mode_rank": 0, "probability": "", "onroad": ""}
                | {"step": step, "x_m": float(x), "y_m": float(y), **prov}
            )
        panels.append((f"lambda = {_tag(value)}", float(d[index]), modes))
    columns = (
        *FIGURE_COLUMNS,
        field_name,
        "sample_index",
        "sample_key",
        "dataset",
        "split",
        *DATA_COLUMNS,
        "seed",
        f"DAC{spec.top_k}_scene",
        "kind",
        "mode_rank",
        "probability",
        "onroad",
        "step",
        "x_m",
        "y_m",
        *FIGURE_PROVENANCE_COLUMNS,
    )
    image = np.array(cache.rasters[index])
    raster = cache.raster_config
    return FigureResult(
        spec, columns, rows, lambda path: plot_qualitative(image, raster, gt, panels, key, path, data=data.title())
    )


def build_sets(
    spec: FigureSpec, seeds: Sequence[int], store: Path | None, progress: bool, data: FigureData
) -> FigureResult:
    """Each variant's trajectory set, built from the train futures exactly as its runs build
    it (the row config's epsilon, size, method, pool, subsample and seed): long form, one row
    per (member, step), agent frame (x right, y forward), metres."""
    from bench.datasets import open_dataset
    from bench.inputs.trajsets import build_trajectory_set
    from bench.paper.drawing import plot_sets
    from bench.training.store import config_hash
    from methods.config import SetMethodConfig

    adapter = open_dataset(spec.dataset, data.dataroot, spec.split)
    rows: list[dict[str, Any]] = []
    sets = []
    for variant in spec.variants:
        config = figure_config(spec, variant, (), seeds[0])
        assert isinstance(config, SetMethodConfig), f"{config.method} has no trajectory set to draw"
        ts = build_trajectory_set(adapter, adapter.protocol, dataset=spec.dataset, **config.set_build_options())
        from bench.core.provenance import code_version, git_sha

        common = {
            **_identity(spec, variant.label),
            "used_by": f"CoverNet and MultiPath ({variant.set_param})",
            "dataset": spec.dataset,
            "split": spec.split,
            **data.columns(),
            "eps_m": ts.epsilon_m,
            "pool": ts.pool or "",
            "set_method": ts.method,
            "size": int(ts.trajectories.shape[0]),
            "source_samples": ts.source_samples,
            "seed": ts.seed,
        }
        prov = {
            "code_version": code_version(),
            "git_sha": git_sha() or "",
            "config_hash": config_hash(config),
            "run_key": "",
            "source": SOURCE,
        }
        for member, traj in enumerate(ts.trajectories):
            for step, (x, y) in enumerate(traj, start=1):
                rows.append({**common, "member": member, "step": step, "x_m": float(x), "y_m": float(y), **prov})
        sets.append((variant.label, np.asarray(ts.trajectories)))
    columns = (
        *FIGURE_COLUMNS,
        "used_by",
        "dataset",
        "split",
        *DATA_COLUMNS,
        "eps_m",
        "pool",
        "set_method",
        "size",
        "source_samples",
        "seed",
        "member",
        "step",
        "x_m",
        "y_m",
        *FIGURE_PROVENANCE_COLUMNS,
    )
    return FigureResult(spec, columns, rows, lambda path: plot_sets(sets, spec, path, data=data.title()))


BUILDERS: Final[dict[str, Callable[[FigureSpec, Sequence[int], Path | None, bool, FigureData], FigureResult]]] = {
    "grid": build_grid,
    "dac_by_rank": build_dac_by_rank,
    "qualitative": build_qualitative,
    "sets": build_sets,
}


TRAIN_SPLITS: Final = ("train", "mini_train")  # the splits training takes when none is set (bench.training.prepare)
# A split the spec names that the data lacks falls back to its nuScenes-mini counterpart.
_MINI: Final = {"train": "mini_train", "val": "mini_val"}


def figure_on(
    spec: FigureSpec, dataset: str | None = None, dataroot: str | None = None, split: str | None = None
) -> FigureSpec:
    """`spec` on `dataset` (default the spec's) under `dataroot` (None: the embedded dataset),
    scoring (or, for `sets`, drawing from) `split`: the given one, else the spec's, else its
    mini counterpart. Refused on one line, before any work: a split the data lacks, and for
    a figure that trains models, data without a train split."""
    from bench.datasets import open_dataset

    name = dataset or spec.dataset
    if dataroot is None and split is None and name == spec.dataset:
        return spec
    available = tuple(open_dataset(name, dataroot).available_splits())
    where = f"{name} at {dataroot}" if dataroot is not None else f"the embedded {name}"
    listed = ", ".join(available) or "none"
    if spec.kind != "sets" and not any(s in available for s in TRAIN_SPLITS):
        raise MissingDataError(
            f"{spec.name} trains models, and {where} has no train split (its splits: {listed}); "
            "the learned figures need one (the sets figure does not)"
        )
    if split is not None and split not in available:
        raise MissingDataError(f"--split {name}={split}: {where} has no such split (its splits: {listed})")
    chosen = split or next((s for s in (spec.split, _MINI.get(spec.split)) if s in available), None)
    if chosen is None:
        raise MissingDataError(
            f"{spec.name} reads the {spec.split} split, which {where} does not have (its splits: {listed}); "
            f"name one with --split {name}=SPLIT"
        )
    return replace(spec, dataset=name, split=chosen)


def build_figure(
    spec: FigureSpec,
    *,
    seeds: Sequence[int] | None = None,
    store: Path | None = None,
    progress: bool = False,
    dataset: str | None = None,
    dataroot: str | None = None,
    split: str | None = None,
    jobs: int = 1,
    launcher: Launcher | None = None,
    compute: Compute = DEFAULT_COMPUTE,
) -> FigureResult:
    """Compute a figure: train what it needs through the run store (`store`, else the
    default), at `seeds` (default the spec's), on `dataset` / `dataroot` / `split` (default:
    the spec's, on the embedded dataset; `figure_on`), training and scoring on `compute`.
    The runs the store lacks train first, `jobs` at once, through `launcher` (None: in this
    process; `bench.training.launch.launch_runs`)."""
    from bench.datasets import data_id, open_dataset
    from bench.training.launch import launch_runs

    chosen = tuple(seeds) if seeds is not None else spec.seeds
    if not chosen:
        raise ValueError(f"{spec.name}: no seeds to train")
    spec = figure_on(spec, dataset, dataroot, split)
    data = FigureData(dataroot, data_id(open_dataset(spec.dataset, dataroot, spec.split), dataroot), compute)
    if spec.kind != "sets":  # the sets figure trains nothing; the qualitative one its first seed
        trained = chosen[:1] if spec.kind == "qualitative" else chosen
        pending = [
            (figure_config(spec, variant, point, seed), dataroot)
            for variant in spec.variants
            for point in grid_points(spec)
            for seed in trained
        ]
        launch_runs(pending, store=store, launcher=launcher, jobs=jobs, progress=progress, device=compute.device)
    return BUILDERS[spec.kind](spec, chosen, store, progress, data)


def format_figure(result: FigureResult) -> str:
    """CSV text: the result's columns in order, floats as the tables write them, Unix line ends."""
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(result.columns)
    for row in result.rows:
        values = [row.get(c, "") for c in result.columns]
        writer.writerow([FLOAT_FORMAT.format(v) if isinstance(v, float) else v for v in values])
    return buf.getvalue()


def figure_paths(spec: FigureSpec, out_dir: Path) -> tuple[Path, Path]:
    """(CSV, PNG) paths of a figure in `out_dir`."""
    return out_dir / f"{spec.name}.csv", out_dir / f"{spec.name}.png"


def _is_figure_csv(path: Path) -> bool:
    return starts_with_header(path, FIGURE_COLUMNS)


def check_png_output(path: Path, *, dataroots: Sequence[Path | str | None] = ()) -> None:
    """Refuse, before any work, a PNG output that overlaps a dataroot or would replace a file
    the suite did not write (the rule `check_figure_output` applies to a figure's files)."""
    check_output_file(path, dataroots=dataroots)
    if path.exists() and read_marker(path.parent) != "tables" and not is_suite_png(path):
        raise OutputError(
            "exists and is not a PNG trajset-bench wrote; the suite replaces only its own files, so choose another --out",
            path=path,
        )


def check_figure_output(spec: FigureSpec, out_dir: Path, *, dataroots: Sequence[Path | str | None] = ()) -> None:
    """Refuse, before any work, outputs that overlap a dataroot or would replace a file the
    suite did not write: an existing CSV / PNG is replaced only in a folder the suite created
    or when it is one of the suite's figure files."""
    check_not_dataroot(out_dir, dataroots, "--out")
    for path, ours in zip(figure_paths(spec, out_dir), (_is_figure_csv, is_suite_png), strict=True):
        check_output_file(path, dataroots=dataroots)
        if path.exists() and read_marker(path.parent) != "tables" and not ours(path):
            raise OutputError(
                "exists and is not a trajset-bench figure file; the suite replaces only its own files, "
                "so choose another --out",
                path=path,
            )


def write_figure(result: FigureResult, out_dir: Path) -> tuple[Path, Path]:
    """Write the figure's CSV and PNG (`bench.paper.drawing`) into `out_dir` as one unit
    (`bench.core.unit_write`): both replace their earlier versions, or neither does; a folder
    this call creates is marked as the suite's."""
    csv_path, png_path = figure_paths(result.spec, out_dir)
    write_unit([text_file(csv_path, format_figure(result)), UnitFile(png_path, result.draw, ".png")], mark="tables")
    return csv_path, png_path


def compare_figure(computed: Sequence[dict[str, str]], golden: Sequence[dict[str, str]], spec: FigureSpec) -> list[str]:
    """Differences beyond the spec's tolerances, one line each (empty when they agree)."""
    gold = {tuple(r.get(k, "") for k in spec.key): r for r in golden}
    problems = []
    seen = set()
    for row in computed:
        k = tuple(row.get(c, "") for c in spec.key)
        seen.add(k)
        if k not in gold:
            problems.append(f"{k}: not in the golden CSV")
            continue
        for col, tol in spec.tolerance:
            if col not in row or col not in gold[k]:
                problems.append(f"{k} {col}: no such column in the {'computed' if col not in row else 'golden'} CSV")
                continue
            a, b = row[col], gold[k][col]
            diff, problem = cell_difference(f"{k} {col}", a, b)
            if problem is not None:
                problems.append(problem)
            if diff is None:
                continue
            if not diff <= tol:
                problems.append(f"{k} {col}: computed {float(a):.4f}, golden {float(b):.4f} (tolerance {tol})")
    problems += [f"{k}: in the golden CSV but not computed" for k in sorted(set(gold) - seen)]
    return problems


def read_figure_csv(path: Path) -> list[dict[str, str]]:
    """Rows of a figure CSV (errors name the file)."""
    rows = read_csv(path)
    if rows and tuple(list(rows[0])[: len(FIGURE_COLUMNS)]) != FIGURE_COLUMNS:
        raise DataFormatError(
            f"not a figure CSV: its header does not start with {', '.join(FIGURE_COLUMNS)}", path=path
        )
    return rows
