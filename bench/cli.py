"""The `trajset-bench` command line (also `python -m bench`).

Every error a user can cause (bad path, malformed file, unknown name) is printed as one line
naming the dataset, the file and the problem, with exit status 2.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import traceback
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any, NoReturn, cast, get_args

from bench import subsets
from bench.core.drivable import GT_COMPLIANCE_WARN_BELOW
from bench.core.errors import BenchError
from bench.core.metrics import FLAVOURS
from bench.core.outputs import (
    check_output_dir,
    check_output_file,
    check_outside_stored,
    default_output,
    describe_contents,
)
from bench.core.processes import MAX_PROCESSES, max_processes
from bench.core.registry import list_datasets, list_methods
from bench.core.schema import Sample
from bench.core.unit_write import UnitFile, bytes_file, text_file, write_unit
from bench.core.validate import dumps_strict
from bench.inputs.raster import RASTER_PRESETS
from bench.train_config import InputsMode

EXIT_USER_ERROR = 2
EXIT_NOT_REPRODUCED = 1  # `table` on real data: some cell lies outside the paper's tolerance


class OneLineParser(argparse.ArgumentParser):
    """argparse, with usage errors on one line (`trajset-bench: error: ...`) and exit 2, as
    every other error a user can cause."""

    def error(self, message: str) -> NoReturn:
        """Print `message` as one usage line naming the subcommand, and exit 2."""
        print(f"trajset-bench: error: {self.prog}: {message} (see {self.prog} --help)", file=sys.stderr)
        raise SystemExit(EXIT_USER_ERROR)


def _int_at_least(low: int) -> Callable[[str], int]:
    """An argparse type: an integer >= `low`."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        if value < low:
            raise argparse.ArgumentTypeError(f"must be >= {low}, got {value}")
        return value

    parse.__name__ = f"integer >= {low}"
    return parse


def _float_in(
    low: float, high: float = math.inf, *, low_open: bool = True, high_open: bool = False, unit: str = ""
) -> Callable[[str], float]:
    """An argparse type: a finite float in the interval between `low` and `high`."""

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
        if not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"must be a finite number, got {text!r}")
        below = value <= low if low_open else value < low
        above = value >= high if high_open else value > high
        if below or above:
            lo, hi = "(" if low_open else "[", ")" if high_open or math.isinf(high) else "]"
            raise argparse.ArgumentTypeError(f"must be in {lo}{low:g}, {high:g}{hi}{unit}, got {value:g}")
        return value

    parse.__name__ = "number"
    return parse


SEED = _int_at_least(0)
POSITIVE_INT = _int_at_least(1)

# `--jobs auto`: one training process per CPU, at most this many (each holds about 1.2 GB on
# the embedded profile, measured: 8 fit a 16 GB laptop).
AUTO_JOBS = 8


def _jobs(text: str) -> int:
    """An argparse type: `auto` (one per CPU, at most `AUTO_JOBS`) or a process count."""
    return min(AUTO_JOBS, max_processes()) if text == "auto" else _process_count(text)


def _loader_workers(text: str) -> int:
    """An argparse type: DataLoader workers, 0 (load in the training process) to `max_processes()`."""
    return 0 if SEED(text) == 0 else _process_count(text)


def _process_count(text: str) -> int:
    """An argparse type: a process count from 1 to `max_processes()`."""
    value = POSITIVE_INT(text)
    if value > max_processes():
        raise argparse.ArgumentTypeError(
            f"{value} processes: at most {max_processes()} here (the CPUs this process may use, at most {MAX_PROCESSES})"
        )
    return value


def run_store_path(text: str) -> Path:
    """An argparse type: the run store's folder (`--runs`); an empty path is refused rather
    than read as the current folder, which would fill it with runs."""
    if not text.strip():
        raise argparse.ArgumentTypeError(
            "an empty path; name the run store's folder, or leave --runs out for the default"
        )
    return Path(text)


METRES = _float_in(0.0, 1e6, unit=" m")
FRACTION = _float_in(0.0, 1.0)


def _add_dataset_options(p: argparse.ArgumentParser, required: bool = True) -> None:
    p.add_argument("--dataset", required=required, choices=list_datasets(), help="dataset adapter")
    p.add_argument(
        "--dataroot",
        type=Path,
        default=None,
        help="dataset folder (default: the embedded dataset, generated on first use)",
    )
    p.add_argument("--split", default=None, help="split (default: val where present; mini_val for nuScenes v1.0-mini)")
    p.add_argument("--version", default=None, help="nuScenes version (default: the one under the dataroot)")
    p.add_argument(
        "--prediction-scenes",
        type=Path,
        default=None,
        help="ScenarioNet only: the challenge's prediction_scenes.json, to predict only its instances",
    )


def _add_workers_option(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--workers",
        type=_process_count,
        default=1,
        help="processes reading the split (a pool over scenes, in the same deterministic order; default 1, "
        "at most the CPU count and 64)",
    )


def _print_metrics(
    title: str,
    result: dict[str, Any],
    keys: Sequence[str],
    no_dac: str = "not computed (no map; --dac on requires one)",
) -> None:
    """The provenance `keys`, then minADE / minFDE / MissRate (and brier-minFDE, where the
    flavour has it) per k in the result, and the DAC line."""
    print(title)
    width = max(14, *(len(k) for k in keys))
    for key in keys:
        print(f"  {key:<{width}} {result[key]}")
    ks = sorted(int(name.split("_")[1]) for name in result if name.startswith("minADE_"))
    for k in ks:
        brier = f"  brier-minFDE {result[f'brier-minFDE_{k}']:.4f}" if f"brier-minFDE_{k}" in result else ""
        print(
            f"  k={k:<3} minADE {result[f'minADE_{k}']:.4f}  minFDE {result[f'minFDE_{k}']:.4f}  "
            f"MissRate_2m {result[f'MissRate_{k}_2']:.4f}{brier}"
        )
    dac = [f"DAC_{k} {result[f'DAC_{k}']:.4f}" for k in (1, 5, 6, 10) if f"DAC_{k}" in result]
    print("  " + "  ".join(dac) if dac else f"  DAC            {no_dac}")
    if "gt_drivable_compliance" in result:
        print(f"  ground truth on the drivable area {result['gt_drivable_compliance']:.4f} (a check of the map)")


def _is_main_rank() -> bool:
    """Whether this process prints: always alone, rank 0 under torchrun."""
    return int(os.environ.get("RANK", "0")) == 0


def _dataroots(args: argparse.Namespace) -> list[Path | None]:
    """The folders and files a command reads and must never write: its dataroot (the embedded
    one when none is given) and any input file it names."""
    from adapters.synthetic.generate import default_dataroot

    roots: list[Path | None] = [args.dataroot if getattr(args, "dataroot", None) is not None else default_dataroot()]
    roots += [getattr(args, name, None) for name in ("prediction_scenes", "submission", "set", "file")]
    return roots


def _open_adapter(args: argparse.Namespace, split: str | None = None) -> Any:
    """The adapter the dataset options name (`split` overrides --split)."""
    from bench.datasets import open_dataset

    return open_dataset(
        args.dataset,
        args.dataroot,
        split if split is not None else args.split,
        version=args.version,
        prediction_scenes=args.prediction_scenes,
    )


def cmd_data_generate(args: argparse.Namespace) -> int:
    """`data generate`: write the embedded dataset into `--out` (a folder the suite owns) and
    print its manifest; with `--dataset argoverse1 --train N --val M`, a generated Argoverse
    1.1 tree of that size instead (`adapters.synthetic.argoverse1_scale`). Replacing a folder
    of the suite's says what it held, on stderr once it is replaced."""
    check_output_dir(args.out, "embedded_dataset")
    # described before the work, said after it: a failed command prints its error line only
    replaced = describe_contents(args.out) if args.out.is_dir() and any(args.out.iterdir()) else None
    sized = args.train is not None or args.val is not None
    if args.dataset is None:
        if sized or args.workers != 1:
            raise BenchError("--train, --val and --workers apply to a sized tree: add --dataset argoverse1")
        from adapters.synthetic.generate import generate

        manifest = generate(args.out, seed=args.seed)
    else:
        if not sized:
            raise BenchError("--dataset argoverse1 writes a sized tree: give --train and/or --val (sequences)")
        from adapters.synthetic.argoverse1_scale import generate_argoverse1

        manifest = generate_argoverse1(
            args.out,
            train=args.train or 0,
            val=args.val or 0,
            seed=args.seed,
            workers=args.workers,
            progress=sys.stderr.isatty(),
        )
    if replaced is not None:
        print(f"replaced {args.out}, which held {replaced} (written by trajset-bench)", file=sys.stderr)
    if args.json:
        print(dumps_strict(manifest, indent=2))
    elif args.dataset is not None:
        print(f"wrote a generated Argoverse 1.1 tree to {args.out}: {manifest}")
    else:
        print(f"wrote the embedded dataset to {args.out}: {manifest}")
    return 0


def cmd_data_subsets(args: argparse.Namespace) -> int:
    """`data subsets fetch|verify DIR`: the tiny real subsets against their manifest (`bench.subsets`)."""
    return subsets.run(args.subsets_command, args)


def cmd_data_summary(args: argparse.Namespace) -> int:
    """`data summary`: count the scenes, samples and agents of one split."""
    adapter = _open_adapter(args)
    summary = adapter.summary()
    _print_mapping(summary.as_dict(), args.json)
    _warn_gt_compliance(summary.gt_drivable_compliance, f"{summary.dataset}/{summary.split}")
    return 0


def _warn_gt_compliance(value: float | None, what: str) -> None:
    """One line on stderr when the ground-truth futures of a split with maps mostly leave its
    drivable area (below `GT_COMPLIANCE_WARN_BELOW`): its DAC then measures the mask."""
    if value is not None and value < GT_COMPLIANCE_WARN_BELOW:
        print(
            f"trajset-bench: warning: {what}: only {value:.2f} of the ground-truth futures lie wholly on the "
            f"drivable area (below {GT_COMPLIANCE_WARN_BELOW}): check the map before reading DAC",
            file=sys.stderr,
        )


def _print_mapping(mapping: dict[str, Any], as_json: bool, width: int = 14) -> None:
    """One JSON object, or one `key value` line per entry."""
    if as_json:
        print(dumps_strict(mapping))
        return
    width = max(width, *(len(k) for k in mapping))
    for key, value in mapping.items():
        print(f"{key:<{width}} {value}")


def _stored_results() -> Path:
    """The stored results folder (`results/`, the goldens; `bench.tables.RESULTS_DIR`)."""
    from bench.tables import RESULTS_DIR

    return RESULTS_DIR


def _output(out: Path | None, command: str) -> Path:
    """A command's output folder: `--out`, else `default_output(command)`; never inside the
    stored results, which only `--update-goldens` rewrites."""
    chosen = out if out is not None else default_output(command)
    check_outside_stored(chosen, _stored_results())
    return chosen


def _run_name(config: Any) -> str:
    """The default run folder's name: `<config>-<dataset>-seed<seed>`."""
    return f"{config.name}-{config.dataset}-seed{config.seed}"


def cmd_train(args: argparse.Namespace) -> int:
    """`train`: train a config into a run folder (`bench.training.train_run`), print its summary."""
    from bench.train_config import load_config
    from bench.training import train_run

    config = load_config(
        args.config,
        dataset=args.dataset,
        epochs=args.epochs,
        seed=args.seed,
        workers=args.workers,
        backbone_weights=args.backbone_weights,
        train_fraction=args.train_fraction,
        inputs=args.inputs,
    )
    out = _output(args.out, "train") if args.out is not None else default_output("train") / _run_name(config)
    summary = train_run(config, out, dataroot=args.dataroot, resume=args.resume, progress=not args.json)
    if not _is_main_rank():
        return 0
    print(
        dumps_strict(summary)
        if args.json
        else f"trained {config.name} ({config.method}) into {out}: {summary['epochs']} epochs, final loss "
        f"{summary['final_loss']:.4f}, {summary['samples_per_s']:.0f} samples/s, backbone {summary['weights_origin']}"
    )
    return 0


def cmd_eval_run(args: argparse.Namespace) -> int:
    """`eval --run`: score a finished run on its cached split (`bench.training.evaluate_run`)."""
    from bench.training import evaluate_run

    metrics = evaluate_run(args.run, split=args.run_split, flavour=args.flavour or "paper").as_dict()
    if not _is_main_rank():
        return 0
    if args.json:
        print(dumps_strict(metrics))
        return 0
    _print_metrics(
        f"trajset-bench eval --run {args.run}",
        metrics,
        ("dataset", "split", "method", "config", "set_size", "flavour", "samples"),
        no_dac="not computed (the split has no map)",
    )
    if "residual_l1" in metrics:
        print(f"  residual l1 {metrics['residual_l1']:.4f}  linf {metrics['residual_linf']:.4f}")
    return 0


def _submission_writer(args: argparse.Namespace) -> Path | None:
    """`eval --write-submission FILE`: checked before any work (with --method, on Argoverse 2,
    a `.parquet` file that may be written: new, or a submission the suite wrote)."""
    path: Path | None = args.write_submission
    if path is None:
        return None
    if args.method is None:
        raise BenchError("--write-submission writes a method's predictions: give --method")
    if args.dataset != "argoverse2":
        raise BenchError("--write-submission writes the Argoverse 2 challenge parquet: use --dataset argoverse2")
    if path.suffix != ".parquet":
        raise BenchError("--write-submission needs a .parquet file name", path=path)
    check_output_file(path, dataroots=_dataroots(args), flag="--write-submission")
    from bench.av2_submission import check_submission_output

    check_submission_output(path)
    return path


def cmd_eval(args: argparse.Namespace) -> int:
    """`eval`: score a method or a submission on a split (`bench.harness`), or a run (`--run`)."""
    from bench.harness import evaluate_method, evaluate_submission

    if args.run is not None:
        if args.method is not None or args.submission is not None:
            raise BenchError("--run scores a trained run; do not combine it with --method or --submission")
        return cmd_eval_run(args)
    if args.method == "run":
        raise BenchError("--method run scores a trained run: pass --run DIR instead")
    if (args.method is None) == (args.submission is None):
        raise BenchError("give exactly one of --method, --submission or --run")
    if args.dataset is None:
        raise BenchError("--dataset is required")
    if args.submission is not None and args.dataset not in ("nuscenes", "argoverse2"):
        raise BenchError(
            "--submission scores the nuScenes challenge JSON (--dataset nuscenes) or the Argoverse 2 challenge "
            "parquet (--dataset argoverse2)",
            dataset=args.dataset,
        )
    writer = _submission_writer(args)
    adapter = _open_adapter(args)
    progress = not args.json and sys.stderr.isatty()
    if args.submission is not None:
        result = evaluate_submission(
            adapter, args.submission, flavour=args.flavour, progress=progress, dac=args.dac, workers=args.workers
        )
    else:
        from bench.av2_submission import Av2SubmissionWriter

        sink = None if writer is None else Av2SubmissionWriter(adapter, writer)
        options = {"selection": args.oracle_selection} if args.method == "physics_oracle" else {}
        result = evaluate_method(
            adapter,
            args.method,
            flavour=args.flavour or "paper",
            seed=args.seed,
            progress=progress,
            method_options=options,
            dac=args.dac,
            workers=args.workers,
            on_batch=sink,
        )
        if sink is not None:
            sink.write()
    out = result.as_dict()
    if args.json:
        print(dumps_strict(out))
    else:
        _print_metrics(
            "trajset-bench eval",
            out,
            ("dataset", "split", "protocol", "method", "flavour", "samples", "bad_neighbour_frames", "wall_s"),
        )
    _warn_gt_compliance(result.gt_drivable_compliance, f"{result.dataset}/{result.split}")
    return 0


def _pairs(items: Sequence[str] | None, flag: str, value: str, known: Sequence[str]) -> dict[str, str]:
    """`--flag DATASET=VALUE` options as a mapping; a DATASET outside `known` is an error."""
    out: dict[str, str] = {}
    for item in items or []:
        name, sep, rest = item.partition("=")
        if not sep or not rest:
            raise BenchError(f"{flag} takes DATASET={value}, got {item!r}")
        if name not in known:
            raise BenchError(f"{flag} {item!r}: unknown dataset {name!r}; this table's datasets: {', '.join(known)}")
        if name in out:
            raise BenchError(f"{flag} names {name} twice")
        out[name] = rest
    return out


def _table_seeds(args: argparse.Namespace) -> list[int] | None:
    """`--seed N` (one seed) or `--seeds N ...`; None: the table's or figure's own."""
    if args.seed is not None and args.seeds is not None:
        raise BenchError("give --seed or --seeds, not both")
    return [args.seed] if args.seed is not None else args.seeds


def _golden_target(stem: str, args: argparse.Namespace, *, real: bool, partial: str | None) -> Path | None:
    """With `--update-goldens`: the stored golden CSV it rewrites, `results/embedded/<stem>.csv`,
    checked before any work; None without the flag. Only a whole table (or figure) on the
    embedded data and profile has one: real data (the nightly's goldens, `python -m
    bench.nightly --update-goldens`), the paper profile and a part of a table (`partial`, the
    flags that cut it) are refused on one line."""
    if not args.update_goldens:
        return None
    if real:
        raise BenchError(
            "--update-goldens rewrites the embedded goldens (results/embedded); real-data goldens are the "
            "nightly's: python -m bench.nightly --out DIR --update-goldens"
        )
    if args.profile == "paper":
        raise BenchError("--update-goldens rewrites the embedded profile's goldens; the paper profile has none")
    if partial:
        raise BenchError(f"--update-goldens rewrites the whole golden {stem}.csv: drop {partial}")
    return _stored_results() / "embedded" / f"{stem}.csv"


def _check_golden_seeds(spec: Any, seeds: Sequence[int], overrides: Sequence[tuple[str, Any]]) -> None:
    """A golden with learned rows stores each cell's spread over `GOLDEN_MIN_SEEDS` seeds or
    more, and never a run of changed configs: refuse `--update-goldens` otherwise, before any work."""
    from bench.core.registry import LEARNED
    from bench.tables import GOLDEN_MIN_SEEDS

    if not any(r.method in LEARNED for r in spec.rows):
        return
    if len(set(seeds)) < GOLDEN_MIN_SEEDS:
        raise BenchError(
            f"--update-goldens on {spec.name} needs at least {GOLDEN_MIN_SEEDS} seeds for the learned cells' "
            f"spread; add --seeds {' '.join(str(s) for s in range(GOLDEN_MIN_SEEDS))}"
        )
    if overrides:
        raise BenchError("--update-goldens writes the table's own configs: drop --override")


def _write_golden(path: Path, text: str) -> None:
    """Rewrite a golden CSV (atomically) and say so; an unchanged one is left as it is."""
    from bench.tables import write_table

    if path.is_file() and path.read_text(encoding="utf-8") == text:
        print(f"golden {path}: unchanged", file=sys.stderr)
        return
    write_table(path, text)
    print(f"rewrote the golden {path}", file=sys.stderr)


def _figure_data(args: argparse.Namespace, default: str) -> tuple[str, str | None, str | None]:
    """(dataset, dataroot, split) of a figure from `--datasets` (one), `--dataroot D=PATH`
    and `--split D=SPLIT`, as the tables take them; the dataset defaults to the one the
    dataroot or split names, else the figure's own."""
    known = ["argoverse1", "nuscenes", "argoverse2"]
    roots = _pairs(args.dataroot, "--dataroot", "PATH", known)
    splits = _pairs(args.split, "--split", "SPLIT", known)
    named = sorted({*roots, *splits})
    datasets = args.datasets or named or [default]
    if len(datasets) != 1:
        raise BenchError(f"a figure is drawn on one dataset; got {', '.join(datasets)}")
    (dataset,) = datasets
    unused = sorted(set(named) - {dataset})
    if unused:
        raise BenchError(f"--dataroot/--split name {', '.join(unused)}, which --datasets leaves out")
    return dataset, roots.get(dataset), splits.get(dataset)


def cmd_figure(args: argparse.Namespace) -> int:
    """`table NAME` for a figure name: compute it (on the embedded profile; on the embedded
    dataset unless `--datasets` / `--dataroot` / `--split` say otherwise), write CSV + PNG."""
    from adapters.synthetic.generate import default_dataroot
    from bench.figures import build_figure, check_figure_output, format_figure, get_figure, write_figure

    given = [
        flag
        for flag, value in (("--methods", args.methods), ("--profile paper", args.profile == "paper" or None))
        if value
    ]
    if given:
        raise BenchError(f"{', '.join(given)}: not for figures, which train the embedded profile's configs")
    spec = get_figure(args.name)
    dataset, root, split = _figure_data(args, spec.dataset)
    partial = ", ".join(f for f, v in (("--datasets", dataset != spec.dataset), ("--split", split)) if v)
    golden = _golden_target(spec.name, args, real=root is not None, partial=partial)
    out = _output(args.out, "table")
    check_figure_output(spec, out, dataroots=[root if root is not None else default_dataroot()])
    result = build_figure(
        spec,
        seeds=_table_seeds(args),
        store=args.runs,
        progress=sys.stderr.isatty(),
        dataset=dataset,
        dataroot=root,
        split=split,
        jobs=args.jobs,
    )
    csv_path, png_path = write_figure(result, out)
    if spec.kind != "sets":  # the sets' long form is thousands of lines
        sys.stdout.write(format_figure(result))
    print(f"wrote {csv_path} and {png_path}", file=sys.stderr)
    if golden is not None:
        _write_golden(golden, format_figure(result))
    return 0


def cmd_table(args: argparse.Namespace) -> int:
    """`table NAME`: regenerate a table's CSV (a figure's CSV + PNG: `cmd_figure`), or `--list` them."""
    from adapters.synthetic.generate import default_dataroot
    from bench import per_sample
    from bench.figures import FIGURES, check_png_output
    from bench.table_image import paper_lookup, write_table_image
    from bench.tables import (
        RESULTS_DIR,
        TABLES,
        build_table,
        check_table_output,
        format_rows,
        get_table,
        golden_csv,
        paper_cells,
        read_csv,
        reproduction_report,
        tolerance_report,
    )

    if args.list:
        for short, table in TABLES.items():
            print(
                f"{short:<11} {table.latex_label:<35} {len(table.rows)} rows on "
                f"{', '.join(d.dataset for d in table.datasets)}"
                + (f", seeds {' '.join(map(str, table.seeds))}" if len(table.seeds) > 1 else "")
            )
        for short, figure in FIGURES.items():
            print(f"{short:<11} {figure.latex_label:<35} {figure.description}")
        return 0
    if args.name is None:
        raise BenchError("name a table (see trajset-bench table --list)")
    if args.name in FIGURES:
        return cmd_figure(args)
    spec = get_table(args.name)
    if args.tolerances:
        sys.stdout.write(tolerance_report(spec, read_csv(golden_csv(RESULTS_DIR / "embedded", spec.name))))
        return 0
    known = [d.dataset for d in spec.datasets]
    roots: dict[str, str | None] = dict(_pairs(args.dataroot, "--dataroot", "PATH", known))
    splits = _pairs(args.split, "--split", "SPLIT", known)
    defaults = spec.default_datasets
    datasets = args.datasets or [*defaults, *(d for d in roots if d not in defaults)]
    for flag, given in (("--dataroot", roots), ("--split", splits)):
        unused = sorted(set(given) - set(datasets))
        if unused:
            raise BenchError(f"{flag} names {', '.join(unused)}, which --datasets leaves out; add it to --datasets")
    partial = ", ".join(
        flag
        for flag, cut in (
            ("--methods", args.methods),
            ("--datasets", set(datasets) != set(defaults)),
            ("--split", splits),
        )
        if cut
    )
    golden = _golden_target(spec.name, args, real=bool(roots), partial=partial)
    if golden is not None:
        _check_golden_seeds(spec, _table_seeds(args) or spec.seeds, args.override)
    folder = _output(args.out, "table")
    out = folder / f"{spec.name}.csv"
    report_path = folder / f"{spec.name}_vs_paper.csv"
    inputs = [roots.get(d) if roots.get(d) is not None else default_dataroot() for d in datasets]
    image_path = folder / f"{spec.name}.png"
    check_table_output(out, dataroots=inputs)
    errors_path = per_sample.per_sample_path(out)
    per_sample.check_output(errors_path, dataroots=inputs)
    check_png_output(image_path, dataroots=inputs)
    if roots:
        check_table_output(report_path, dataroots=inputs)
    rows_wanted = None
    if args.methods:
        known_methods = sorted({r.method for r in spec.rows})
        unknown = sorted(set(args.methods) - set(known_methods))
        if unknown:
            raise BenchError(
                f"--methods {', '.join(unknown)}: not in table {args.name}; its methods: {', '.join(known_methods)}"
            )
        rows_wanted = [r for r in spec.rows if r.method in args.methods]
    rows = build_table(
        spec,
        datasets,
        roots,
        splits,
        seeds=_table_seeds(args),
        progress=sys.stderr.isatty(),
        profile=args.profile,
        store=args.runs,
        rows=rows_wanted,
        workers=args.workers,
        overrides=args.override,
        jobs=args.jobs,
    )
    errors = per_sample.from_records(spec, rows)
    text = per_sample.add_interval_columns(spec, format_rows(spec, rows), errors)
    import csv
    import io

    written = list(csv.DictReader(io.StringIO(text)))
    cells = paper_cells(written, spec)
    title = f"{spec.latex_label} ({args.profile} profile)"
    metric_columns = [c for c, _ in spec.metrics]
    # the CSV, its per-sample errors, its picture (and the report) are one unit: all or none
    unit = [
        text_file(out, text),
        bytes_file(errors_path, per_sample.encode(spec.name, metric_columns, errors), ".npz"),
        UnitFile(
            image_path,
            lambda tmp: write_table_image(tmp, title, written, metric_columns, paper_lookup(cells)),
            ".png",
        ),
    ]
    if roots:
        unit.append(text_file(report_path, reproduction_report(cells)))
    write_unit(unit, mark="tables")
    sys.stdout.write(text)
    print(f"wrote {out} and its per-sample errors {errors_path.name}", file=sys.stderr)
    print(f"wrote {image_path}", file=sys.stderr)
    if golden is not None:
        _write_golden(golden, text)
    if not roots:
        return 0
    outside = [c for c in cells if not c.within]
    for c in outside:
        print(
            f"differs from the paper: {c.label} / {c.dataset} {c.column}: ours {c.ours:.3f}, paper {c.paper:g} "
            f"(tolerance {c.tolerance:g})",
            file=sys.stderr,
        )
    print(
        f"wrote {report_path}: {len(cells) - len(outside)} of {len(cells)} cells reproduce the paper", file=sys.stderr
    )
    return EXIT_NOT_REPRODUCED if outside else 0


def nth_sample(adapter: Any, index: int) -> Sample:
    """The `index`-th sample of the split in its deterministic order (streams up to it)."""
    if index < 0:
        raise BenchError(f"--index must be >= 0, got {index}")
    count = 0
    for count, sample in enumerate(adapter, start=1):
        if count - 1 == index:
            return cast(Sample, sample)
    raise BenchError(
        f"--index {index} is out of range: split {adapter.split} has {count} samples", dataset=adapter.name
    )


def cmd_raster(args: argparse.Namespace) -> int:
    """`raster`: draw one sample's bird's-eye-view input raster to a PNG."""
    from bench.core.atomic import write_bytes_atomic
    from bench.inputs.raster import Rasterizer, encode_png, get_raster_config

    overrides: dict[str, object] = {}
    if args.fade is not None:
        overrides["fade"] = args.fade
    if args.resolution is not None:
        overrides["resolution_m"] = args.resolution
    if args.no_agents:
        overrides["draw_agents"] = False
    config = get_raster_config(args.preset, **overrides)
    check_output_file(args.out, dataroots=_dataroots(args))
    adapter = _open_adapter(args)
    sample = nth_sample(adapter, args.index)
    image = Rasterizer(config, adapter.load_map).render(sample)
    write_bytes_atomic(args.out, encode_png(image))
    ext = config.extent_m
    print(
        f"wrote {args.out}: {adapter.name}/{adapter.split} sample {args.index} ({sample.key}), "
        f"preset {config.name}, {config.height_px}x{config.width_px} px at {config.resolution_m} m/px, agent at "
        f"row {config.agent_row} col {config.agent_col} ({ext['ahead']:g} m ahead, {ext['behind']:g} behind, "
        f"{ext['left']:g} left, {ext['right']:g} right), {config.fade} fading"
    )
    return 0


def cmd_sets_build(args: argparse.Namespace) -> int:
    """`sets build`: build a trajectory set from a split's futures (agent frame, metres) and
    write it as .npz."""
    import time

    from tqdm import tqdm

    from bench.inputs.trajsets import build_trajectory_set, save_trajectory_set

    if args.method == "greedy" and args.epsilon is None and args.size is None:
        raise BenchError("the greedy cover needs --epsilon (metres) or --size")
    check_output_file(args.out, dataroots=_dataroots(args))
    adapter = _open_adapter(args)
    if args.split is None:  # sets come from training futures: prefer the train split over the default (val)
        train = next((s for s in ("train", "mini_train") if s in adapter.available_splits()), None)
        if train is not None and train != adapter.split:
            adapter = _open_adapter(args, split=train)
    start = time.perf_counter()
    with tqdm(desc="futures", unit="sample", file=sys.stderr, disable=not sys.stderr.isatty(), leave=False) as bar:

        def counted() -> Iterator[Sample]:
            for s in adapter.samples(args.workers):
                bar.update()
                yield s

        samples = counted()
        with tqdm(
            desc=f"cover eps={args.epsilon}", unit="traj", file=sys.stderr, disable=not sys.stderr.isatty(), leave=False
        ) as cover_bar:

            def set_total(n: int) -> None:
                cover_bar.total = n
                cover_bar.refresh()

            try:
                ts = build_trajectory_set(
                    samples,
                    adapter.protocol,
                    dataset=adapter.name,
                    epsilon_m=args.epsilon,
                    size=args.size,
                    method=args.method,
                    pool=args.pool,
                    max_samples=args.max_samples,
                    seed=args.seed,
                    progress=cover_bar.update,
                    on_total=set_total,
                )
            except ValueError as exc:
                raise BenchError(str(exc), dataset=adapter.name) from None
    save_trajectory_set(ts, args.out)
    print(
        f"wrote {args.out}: {ts.size} trajectories ({ts.method}, pool {ts.pool}, epsilon {ts.epsilon_m} m) from {ts.source_samples} "
        f"{adapter.name}/{adapter.split} futures, {ts.future_steps} steps at {ts.hz:g} Hz, "
        f"{time.perf_counter() - start:.1f} s"
    )
    return 0


def cmd_sets_info(args: argparse.Namespace) -> int:
    """`sets info`: size, epsilon (metres), horizon and coverage of a set file."""
    from bench.inputs.trajsets import coverage, futures_in_agent_frame, load_trajectory_set

    ts = load_trajectory_set(args.file)
    info: dict[str, Any] = {
        "file": str(args.file),
        "size": ts.size,
        "epsilon_m": ts.epsilon_m,
        "method": ts.method,
        "pool": ts.pool,
        "dataset": ts.dataset,
        "protocol": ts.protocol,
        "hz": ts.hz,
        "future_steps": ts.future_steps,
        "horizon_s": ts.horizon_s,
        "source_samples": ts.source_samples,
        "seed": ts.seed,
        "coverage": ts.extra.get("coverage"),
    }
    if args.dataset is not None:
        adapter = _open_adapter(args)
        ts.check_protocol(adapter.protocol, source=args.file)
        eps = args.epsilon if args.epsilon is not None else ts.epsilon_m
        if eps is None:
            raise BenchError("this set records no epsilon; pass --epsilon to measure coverage")
        futures = futures_in_agent_frame(adapter, ts.future_steps)
        info["coverage"] = float(coverage(ts.trajectories, futures, eps).mean()) if len(futures) else None
        info["coverage_of"] = f"{adapter.name}/{adapter.split} ({len(futures)} futures) at {eps} m"
    if info["coverage"] is None and not args.json:
        info["coverage"] = "unknown (no source futures recorded; pass --dataset to measure)"
    _print_mapping(info, args.json, width=15)
    return 0


def cmd_features_build(args: argparse.Namespace) -> int:
    """`features build`: render and label a split into a memory-mapped feature cache."""
    import time

    from tqdm import tqdm

    from bench.inputs.feature_cache import build_feature_cache
    from bench.inputs.raster import Rasterizer, get_raster_config
    from bench.inputs.trajsets import load_trajectory_set

    check_output_dir(args.out, "feature_cache", dataroots=_dataroots(args))
    adapter = _open_adapter(args)
    trajectory_set = None if args.set is None else load_trajectory_set(args.set, adapter.protocol)
    rasterizer = Rasterizer(get_raster_config(args.preset), adapter.load_map)
    start = time.perf_counter()
    with tqdm(
        desc=f"features {adapter.name}/{adapter.split}",
        unit="sample",
        file=sys.stderr,
        disable=not sys.stderr.isatty(),
        leave=False,
    ) as bar:
        n = build_feature_cache(
            adapter.samples(args.workers),
            args.out,
            rasterizer=rasterizer,
            drivable=adapter.drivable_raster,
            trajectory_set=trajectory_set,
            future_steps=adapter.protocol.future_steps,
            provenance={
                "dataset": adapter.name,
                "split": adapter.split,
                "protocol": adapter.protocol.name,
                "dataroot": str(adapter.dataroot),
            },
            progress=bar.update,
        )
    wall = time.perf_counter() - start
    labels = f", off-road labels for {trajectory_set.size} set trajectories" if trajectory_set else ""
    print(
        f"wrote {args.out}: {n} samples, preset {args.preset}{labels}, {wall:.1f} s ({n / max(wall, 1e-9):.0f} samples/s)"
    )
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The argument parser (exposed for the `--help` tests)."""
    parser = OneLineParser(
        prog="trajset-bench",
        description=__doc__.splitlines()[0] + " Re-run the tables of "
        "'Motion Prediction using Trajectory Sets and Self-Driving Domain Knowledge'.",
    )
    parser.add_argument(
        "--register",
        action="append",
        default=[],
        metavar="NAME=MODULE:OBJECT",
        help="register a method of your own for this command, the registry line given on the command line "
        "(e.g. soft_cover=examples.soft_cover:SoftCoverHead; MODULE may be importable from the current folder); "
        "repeatable",
    )
    parser.add_argument(
        "--debug",
        action="store_true",
        help="on an error, print the traceback (of a registered method that raised, its own) before the "
        "one-line message",
    )
    sub = parser.add_subparsers(dest="command", required=True)

    data = sub.add_parser("data", help="generate or inspect datasets")
    data_sub = data.add_subparsers(dest="data_command", required=True)
    gen = data_sub.add_parser(
        "generate", help="write the embedded dataset (nuScenes, Argoverse 1.1, Argoverse 2 formats)"
    )
    gen.add_argument(
        "--out",
        type=Path,
        required=True,
        help="output folder: new, empty, or one written by `data generate` before (replaced atomically)",
    )
    gen.add_argument("--seed", type=SEED, default=0, help="generator seed (default 0)")
    gen.add_argument(
        "--dataset",
        choices=["argoverse1"],
        default=None,
        help="write only this dataset, at the size --train / --val give (default: the whole embedded dataset)",
    )
    gen.add_argument("--train", type=_int_at_least(0), default=None, help="with --dataset: train sequences")
    gen.add_argument("--val", type=_int_at_least(0), default=None, help="with --dataset: val sequences")
    gen.add_argument(
        "--workers",
        type=_process_count,
        default=1,
        help="with --dataset: processes simulating and writing episodes (the same bytes for any number; default 1)",
    )
    gen.add_argument("--json", action="store_true", help="print the manifest as JSON")
    gen.set_defaults(func=cmd_data_generate)
    summ = data_sub.add_parser("summary", help="count scenes, samples and agents of a split")
    _add_dataset_options(summ)
    summ.add_argument("--json", action="store_true", help="print one JSON object")
    summ.set_defaults(func=cmd_data_summary)
    subsets_parser = data_sub.add_parser(
        "subsets", help="fetch or verify the tiny real subsets against their sha256 manifest (bench/subsets.py)"
    )
    subsets_sub = subsets_parser.add_subparsers(dest="subsets_command", required=True)
    for name, text in (
        ("fetch", "download the subsets from their pinned public sources into DIR, verified (resumes)"),
        ("verify", "check DIR against the manifest: exit 1 naming the first file that differs or is missing"),
    ):
        sp = subsets_sub.add_parser(name, help=text)
        subsets.add_arguments(sp)
        sp.set_defaults(func=cmd_data_subsets)

    ev = sub.add_parser("eval", help="score a baseline or a challenge submission (nuScenes, Argoverse 2) on a split")
    _add_dataset_options(ev, required=False)
    _add_workers_option(ev)
    ev.add_argument("--method", choices=list_methods(), default=None, help="registered method to run")
    ev.add_argument(
        "--submission",
        type=Path,
        default=None,
        help="nuScenes prediction-challenge JSON (list of {instance, sample, prediction, probabilities}), or "
        "with --dataset argoverse2 an AV2 challenge parquet (or a folder of them), scored at k = 1, 6",
    )
    ev.add_argument(
        "--write-submission",
        type=Path,
        default=None,
        metavar="FILE.parquet",
        help="with --method on --dataset argoverse2: also write the predictions as an AV2 challenge parquet "
        "(the 6 most probable modes, probabilities renormalised)",
    )
    ev.add_argument(
        "--flavour",
        choices=sorted(FLAVOURS),
        default=None,
        help="metric definitions (default: paper; av2, the leaderboard's, for an Argoverse 2 submission)",
    )
    ev.add_argument(
        "--oracle-selection",
        choices=("ade", "frobenius"),
        default="ade",
        help="physics oracle: paper's lowest-ADE rule or nuscenes-devkit's Frobenius rule",
    )
    ev.add_argument("--seed", type=SEED, default=0, help="seed passed to the method (default 0)")
    ev.add_argument(
        "--dac",
        choices=("auto", "on", "off"),
        default="auto",
        help="drivable-area compliance DAC_k (k = 1, 5, 6, 10): auto = when the split has maps (default), "
        "on = require maps, off = skip; nuscenes_devkit flavour tests the devkit's 200-point spline",
    )
    ev.add_argument(
        "--run",
        "--run-dir",
        dest="run",
        type=Path,
        default=None,
        help="a trained run directory (from `trajset-bench train`); under torchrun spell it --run-dir, "
        "since torchrun's own parser claims --run",
    )
    ev.add_argument(
        "--run-split", default="val", choices=("val", "train"), help="with --run: which cached split (default val)"
    )
    ev.add_argument("--json", action="store_true", help="print one JSON object")
    ev.set_defaults(func=cmd_eval)

    tr = sub.add_parser("train", help="train a learned method (CoverNet, MultiPath, MTP) from a config")
    tr.add_argument(
        "--config",
        required=True,
        help="a named config (covernet_cpu, multipath_cpu, mtp_cpu, covernet_paper_argoverse_eps2, ...) "
        "or a JSON file of TrainConfig fields",
    )
    tr.add_argument("--dataset", choices=list_datasets(), default=None, help="override the config's dataset")
    tr.add_argument("--dataroot", type=Path, default=None, help="dataset folder (default: the embedded dataset)")
    tr.add_argument(
        "--out",
        type=Path,
        default=None,
        help="run directory (default $TRAJSET_BENCH_OUT/train/<config>-<dataset>-seed<seed>, else "
        "./trajset-out/train/...)",
    )
    tr.add_argument("--resume", action="store_true", help="continue an interrupted run from its last checkpoint")
    tr.add_argument("--epochs", type=POSITIVE_INT, default=None, help="override the number of epochs")
    tr.add_argument("--seed", type=SEED, default=None, help="override the seed")
    tr.add_argument(
        "--workers", type=_loader_workers, default=None, help="DataLoader worker processes (0 to max CPUs, at most 64)"
    )
    tr.add_argument(
        "--inputs",
        choices=get_args(InputsMode),
        default=None,
        help="how training reads its inputs: cached (the train split rendered once into a raw memory-mapped "
        "feature cache, 480 KB a sample at the paper geometry) or streamed (rasters and off-road labels drawn "
        "on the fly in the DataLoader workers from the parsed-sample cache); default: the config's (streamed "
        "for the *_paper_* configs, cached for the CPU configs)",
    )
    tr.add_argument(
        "--train-fraction", type=FRACTION, default=None, help="train on a nested seeded fraction of the split"
    )
    tr.add_argument(
        "--backbone-weights",
        default=None,
        metavar="imagenet|none|FILE",
        help="initial ResNet backbone weights: imagenet (torchvision's IMAGENET1K_V1 from the torch hub "
        "cache, $TORCH_HOME/hub/checkpoints; downloaded once when online), none (seeded random init) "
        "or a local state-dict FILE (default: the config's; imagenet for the *_paper_* configs, none "
        "for the CPU configs)",
    )
    tr.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    tr.set_defaults(func=cmd_train)

    ras = sub.add_parser("raster", help="write one sample's bird's-eye-view input raster as a PNG")
    _add_dataset_options(ras)
    ras.add_argument(
        "--index", type=_int_at_least(0), required=True, help="sample index in the split's deterministic order"
    )
    ras.add_argument("--out", type=Path, required=True, help="output .png (written atomically)")
    ras.add_argument(
        "--preset",
        choices=tuple(RASTER_PRESETS),
        default="paper",
        help="geometry: paper = 0.25 m/px 400x400, agent at row 320 col 200 (default); paper_narrow = "
        "400x200, col 100; devkit = nuscenes-devkit's 0.1 m/px 500x500; cpu = 0.5 m/px 200x200; "
        "tiny = 1 m/px 100x100 (tests)",
    )
    ras.add_argument(
        "--fade",
        choices=("saturation", "value"),
        default=None,
        help="history fading: saturation (paper) or value (nuscenes-devkit); default: the preset's",
    )
    ras.add_argument(
        "--resolution",
        type=_float_in(0.0, 100.0, unit=" m/px"),
        default=None,
        help="override metres per pixel (0 < m/px <= 100)",
    )
    ras.add_argument("--no-agents", action="store_true", help="map layers only (the map-only pretraining input)")
    ras.set_defaults(func=cmd_raster)

    sets = sub.add_parser("sets", help="build or inspect trajectory sets")
    sets_sub = sets.add_subparsers(dest="sets_command", required=True)
    build = sets_sub.add_parser("build", help="greedy epsilon-cover (or fixed-size anchors) of a split's futures")
    _add_dataset_options(build)
    _add_workers_option(build)
    build.add_argument(
        "--epsilon",
        type=METRES,
        default=None,
        help="cover radius, metres (the paper: 1, 2, 3); required for the greedy method",
    )
    build.add_argument(
        "--size",
        type=POSITIVE_INT,
        default=None,
        help="fixed-size set (MultiPath's 16 / 64 anchors): greedy truncated at the bisected epsilon, "
        "or k-means with --method kmeans",
    )
    build.add_argument("--method", choices=("greedy", "kmeans"), default="greedy", help="construction (default greedy)")
    build.add_argument(
        "--pool",
        choices=("uncovered", "all"),
        default="uncovered",
        help="greedy candidate pool: only still-uncovered trajectories (default, as every set so far) "
        "or all trajectories (the textbook greedy set cover)",
    )
    build.add_argument(
        "--max-samples",
        type=POSITIVE_INT,
        default=None,
        help="use a seeded random subset of this many futures (the paper: 60,000 on Argoverse)",
    )
    build.add_argument("--seed", type=SEED, default=0, help="shuffle / subset / k-means seed (default 0)")
    build.add_argument("--out", type=Path, required=True, help="output .npz (written atomically)")
    build.set_defaults(func=cmd_sets_build)
    info = sets_sub.add_parser(
        "info", help="size, epsilon, horizon and coverage of a set file (ours or the devkit's .pkl)"
    )
    info.add_argument("file", type=Path, help="set file (.npz from `sets build`, or nuscenes-devkit epsilon_*.pkl)")
    _add_dataset_options(info, required=False)
    info.add_argument(
        "--epsilon", type=METRES, default=None, help="radius for the coverage measurement (default: the set's)"
    )
    info.add_argument("--json", action="store_true", help="print one JSON object")
    info.set_defaults(func=cmd_sets_info)

    feats = sub.add_parser("features", help="cache model inputs (rasters, states, futures, off-road labels)")
    feats_sub = feats.add_subparsers(dest="features_command", required=True)
    fb = feats_sub.add_parser("build", help="render and label a split into a memory-mapped cache folder")
    _add_dataset_options(fb)
    _add_workers_option(fb)
    fb.add_argument(
        "--preset",
        choices=tuple(RASTER_PRESETS),
        default="paper",
        help="raster geometry (default paper; cpu for the embedded CPU configs)",
    )
    fb.add_argument("--set", type=Path, default=None, help="trajectory-set file: also store its off-road labels r[k]")
    fb.add_argument(
        "--out",
        type=Path,
        required=True,
        help="cache folder: new, empty, or a feature cache built before (replaced atomically)",
    )
    fb.set_defaults(func=cmd_features_build)

    from bench.tables import table_names

    table = sub.add_parser("table", help="regenerate a paper table (CSV) or figure (CSV + PNG)")
    table.add_argument(
        "name",
        nargs="?",
        choices=table_names(),
        help="which table: main (tab:main-results), wce (tab:modified-cross-entropy-loss), residuals "
        "(tab:residuals, seeds 0 1 2), test (tab:argoverse-leaderboard, on val); or figure (embedded "
        "profile, CSV + PNG): pretrain (fig:pretrain-data-size), dac (fig:off-road-mode-prob), "
        "qualitative (fig:image-examples), sets (fig:traj-set-viz); see --list",
    )
    table.add_argument("--list", action="store_true", help="list the tables and exit")
    table.add_argument(
        "--methods",
        nargs="+",
        default=None,
        metavar="METHOD",
        help="compute only the rows of these methods (e.g. cv physics_oracle: no training)",
    )
    table.add_argument(
        "--profile",
        choices=("embedded", "paper"),
        default="embedded",
        help="training configs of the learned rows: embedded = the CPU configs, 10 epochs (default); "
        "paper = the paper's (ResNet-50, 400x400, 20 epochs)",
    )
    table.add_argument(
        "--runs",
        type=run_store_path,
        default=None,
        help="run store for the learned rows (default $TRAJSET_BENCH_RUNS or $TRAJSET_BENCH_CACHE/runs); "
        "a model is trained once and found again",
    )
    table.add_argument(
        "--datasets",
        nargs="+",
        choices=("argoverse1", "nuscenes", "argoverse2"),
        default=None,
        help="dataset blocks to compute (default: the table's own, argoverse1 nuscenes for main)",
    )
    table.add_argument(
        "--dataroot",
        action="append",
        metavar="DATASET=PATH",
        help="real data for a block (repeatable); blocks without one use the embedded dataset",
    )
    table.add_argument(
        "--split", action="append", metavar="DATASET=SPLIT", help="override a block's split (repeatable)"
    )
    table.add_argument(
        "--out",
        type=Path,
        default=None,
        help="output folder (default $TRAJSET_BENCH_OUT/table, else ./trajset-out/table); never inside results/",
    )
    table.add_argument(
        "--update-goldens",
        action="store_true",
        help="also rewrite the stored golden, results/embedded/<table>.csv (the whole table on the embedded "
        "data and profile only), and say so; the only way a command changes results/",
    )
    table.add_argument("--seed", type=SEED, default=None, help="one seed (default: the table's own, 0 for most)")
    table.add_argument(
        "--seeds",
        type=SEED,
        nargs="+",
        default=None,
        metavar="SEED",
        help="seeds to train and average (default: the table's or figure's own: 0 1 2 for residuals and "
        "the figures but qualitative and sets, 0 otherwise)",
    )
    table.add_argument(
        "--tolerances",
        action="store_true",
        help="print each learned cell's tolerance from the table's golden (mean +- max(4 std, floor)) "
        "and the adjacent rows that lie inside the seed spread, then exit",
    )
    table.add_argument(
        "--override",
        type=_config_override,
        action="append",
        default=[],
        metavar="FIELD=VALUE",
        help="set a training-config field of every learned row (repeatable; VALUE is JSON, else text), "
        "e.g. epochs=20 or shuffle_targets=true (the broken-method control)",
    )
    _add_workers_option(table)
    table.add_argument(
        "--jobs",
        type=_jobs,
        default=1,
        metavar="N|auto",
        help=f"learned runs the store lacks train N at once, each on CPUs/N threads (default 1; auto: one "
        f"per CPU, at most {AUTO_JOBS}; for the CPU profiles, keep 1 on one GPU); the numbers agree with "
        "--jobs 1 to rounding (bit for bit on the machines measured)",
    )
    table.set_defaults(func=cmd_table)

    from bench.cli_methods import add_parsers

    add_parsers(sub)
    return parser


def _config_override(text: str) -> tuple[str, Any]:
    """`FIELD=VALUE` as (field, value): VALUE read as JSON (`true`, `20`, `0.5`), else as text."""
    field, sep, value = text.partition("=")
    if not sep or not field:
        raise argparse.ArgumentTypeError(f"expected FIELD=VALUE, got {text!r}")
    try:
        return field, json.loads(value)
    except ValueError:
        return field, value


def _register(items: Sequence[str]) -> None:
    """Apply `--register NAME=MODULE:OBJECT` options (`bench.core.registry.register`)."""
    from bench.core.registry import register

    for item in items:
        name, sep, target = item.partition("=")
        if not sep or not name or not target:
            raise BenchError(f"--register takes NAME=MODULE:OBJECT, got {item!r}")
        register(name, target)


def _global_options(argv: Sequence[str]) -> argparse.Namespace:
    """`--register` and `--debug`, read before the parser is built: a registered method must
    be among the choices of every option that takes a method name (`eval --method`), and
    those choices are fixed when the parser is built. Only the exact spellings count here
    (no abbreviations), so a subcommand's own option is never taken for one."""
    early = OneLineParser(prog="trajset-bench", add_help=False, allow_abbrev=False)
    early.add_argument("--register", action="append", default=[])
    early.add_argument("--debug", action="store_true")
    known, _ = early.parse_known_args(argv)
    return known


def _report(exc: BenchError, debug: bool) -> None:
    """The error `exc` on stderr: with `--debug` its traceback first (with the chained
    exception of the user's code that caused it), then the one line."""
    if debug:
        traceback.print_exception(exc)
    print(f"trajset-bench: error: {exc.one_line()}", file=sys.stderr)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI; returns the exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        early = _global_options(argv)
    except SystemExit as exc:  # `--register` without a value, already printed on one line (2)
        return exc.code if isinstance(exc.code, int) else EXIT_USER_ERROR
    try:
        _register(early.register)
    except BenchError as exc:
        _report(exc, early.debug)
        return EXIT_USER_ERROR
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help (0) or a usage error, already printed on one line (2)
        return exc.code if isinstance(exc.code, int) else EXIT_USER_ERROR
    try:
        return int(args.func(args))
    except BenchError as exc:
        _report(exc, args.debug)
        return EXIT_USER_ERROR
    except OSError as exc:  # the file system refused a path: read-only, full disk, a file where a folder belongs
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"trajset-bench: error: {where}{exc.strerror or exc}".replace("\n", " "), file=sys.stderr)
        return EXIT_USER_ERROR
    except KeyboardInterrupt:
        print("trajset-bench: interrupted", file=sys.stderr)
        return 130
