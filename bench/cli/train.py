"""The `train` command: train a learned method from a named config or a config file."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any, get_args

from bench.cli.options import (
    FRACTION,
    POSITIVE_INT,
    SEED,
    add_compute_options,
    compute_of,
    is_main_rank,
    loader_workers,
    output,
    run_name,
)
from bench.core.outputs import (
    default_output,
)
from bench.core.registry import list_datasets
from bench.core.validate import dumps_strict
from methods.config import InputsMode


def cmd_train(args: argparse.Namespace) -> int:
    """`train`: train a config into a run folder (`bench.training.train_run`), print its summary."""
    from bench.training import train_run
    from bench.training.configs import load_config

    config = load_config(
        args.config,
        dataset=args.dataset,
        epochs=args.epochs,
        seed=args.seed,
        workers=args.workers,
        backbone_weights=args.backbone_weights,
        train_fraction=args.train_fraction,
        inputs=args.inputs,
        precision=args.precision,
    )
    out = output(args.out, "train") if args.out is not None else default_output("train") / run_name(config)
    device = compute_of(args).device
    summary = train_run(config, out, dataroot=args.dataroot, resume=args.resume, progress=not args.json, device=device)
    if not is_main_rank():
        return 0
    print(
        dumps_strict(summary)
        if args.json
        else f"trained {config.name} ({config.method}) into {out}: {summary['epochs']} epochs, final loss "
        f"{summary['final_loss']:.4f}, {summary['samples_per_s']:.0f} samples/s, backbone {summary['weights_origin']}"
    )
    return 0


def add_parser(sub: Any) -> None:
    """Add `train` to the subcommands `sub`."""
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
        "--workers", type=loader_workers, default=None, help="DataLoader worker processes (0 to max CPUs, at most 64)"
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
    add_compute_options(tr, what="the run trains")
    tr.set_defaults(func=cmd_train)
