"""The `data` commands: write the embedded dataset, count a split, fetch or verify the real subsets."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from bench.cli.options import (
    SEED,
    add_dataset_options,
    int_at_least,
    open_adapter,
    print_mapping,
    process_count,
    warn_gt_compliance,
)
from bench.core.errors import BenchError
from bench.core.outputs import (
    check_output_dir,
    describe_contents,
)
from bench.core.validate import dumps_strict
from bench.paper import subsets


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
    """`data subsets fetch|verify DIR`: the tiny real subsets against their manifest (`bench.paper.subsets`)."""
    return subsets.run(args.subsets_command, args)


def cmd_data_summary(args: argparse.Namespace) -> int:
    """`data summary`: count the scenes, samples and agents of one split."""
    adapter = open_adapter(args)
    summary = adapter.summary()
    print_mapping(summary.as_dict(), args.json)
    warn_gt_compliance(summary.gt_drivable_compliance, f"{summary.dataset}/{summary.split}")
    return 0


def add_parser(sub: Any) -> None:
    """Add `data generate`, `data summary`, `data subsets` to the subcommands `sub`."""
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
    gen.add_argument("--train", type=int_at_least(0), default=None, help="with --dataset: train sequences")
    gen.add_argument("--val", type=int_at_least(0), default=None, help="with --dataset: val sequences")
    gen.add_argument(
        "--workers",
        type=process_count,
        default=1,
        help="with --dataset: processes simulating and writing episodes (the same bytes for any number; default 1)",
    )
    gen.add_argument("--json", action="store_true", help="print the manifest as JSON")
    gen.set_defaults(func=cmd_data_generate)
    summ = data_sub.add_parser("summary", help="count scenes, samples and agents of a split")
    add_dataset_options(summ)
    summ.add_argument("--json", action="store_true", help="print one JSON object")
    summ.set_defaults(func=cmd_data_summary)
    subsets_parser = data_sub.add_parser(
        "subsets", help="fetch or verify the tiny real subsets against their sha256 manifest (bench/paper/subsets.py)"
    )
    subsets_sub = subsets_parser.add_subparsers(dest="subsets_command", required=True)
    for name, text in (
        ("fetch", "download the subsets from their pinned public sources into DIR, verified (resumes)"),
        ("verify", "check DIR against the manifest: exit 1 naming the first file that differs or is missing"),
    ):
        sp = subsets_sub.add_parser(name, help=text)
        subsets.add_arguments(sp)
        sp.set_defaults(func=cmd_data_subsets)
