"""The input commands: one sample's raster (`raster`), trajectory sets (`sets`), feature caches (`features`)."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from bench.cli.options import (
    METRES,
    POSITIVE_INT,
    SEED,
    add_dataset_options,
    add_workers_option,
    dataroots,
    float_in,
    int_at_least,
    open_adapter,
    print_mapping,
)
from bench.core.adapter import Adapter
from bench.core.errors import BenchError
from bench.core.outputs import (
    check_output_dir,
    check_output_file,
)
from bench.core.schema import Sample
from bench.inputs.raster import RASTER_PRESETS


def nth_sample(adapter: Adapter, index: int) -> Sample:
    """The `index`-th sample of the split in its deterministic order (streams up to it)."""
    if index < 0:
        raise BenchError(f"--index must be >= 0, got {index}")
    count = 0
    for count, sample in enumerate(adapter, start=1):
        if count - 1 == index:
            return sample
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
    check_output_file(args.out, dataroots=dataroots(args))
    adapter = open_adapter(args)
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
    check_output_file(args.out, dataroots=dataroots(args))
    adapter = open_adapter(args)
    if args.split is None:  # sets come from training futures: prefer the train split over the default (val)
        train = next((s for s in ("train", "mini_train") if s in adapter.available_splits()), None)
        if train is not None and train != adapter.split:
            adapter = open_adapter(args, split=train)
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
        adapter = open_adapter(args)
        ts.check_protocol(adapter.protocol, source=args.file)
        eps = args.epsilon if args.epsilon is not None else ts.epsilon_m
        if eps is None:
            raise BenchError("this set records no epsilon; pass --epsilon to measure coverage")
        futures = futures_in_agent_frame(adapter, ts.future_steps)
        info["coverage"] = float(coverage(ts.trajectories, futures, eps).mean()) if len(futures) else None
        info["coverage_of"] = f"{adapter.name}/{adapter.split} ({len(futures)} futures) at {eps} m"
    if info["coverage"] is None and not args.json:
        info["coverage"] = "unknown (no source futures recorded; pass --dataset to measure)"
    print_mapping(info, args.json, width=15)
    return 0


def cmd_features_build(args: argparse.Namespace) -> int:
    """`features build`: render and label a split into a memory-mapped feature cache."""
    import time

    from tqdm import tqdm

    from bench.inputs.feature_cache import build_feature_cache
    from bench.inputs.raster import Rasterizer, get_raster_config
    from bench.inputs.trajsets import load_trajectory_set

    check_output_dir(args.out, "feature_cache", dataroots=dataroots(args))
    adapter = open_adapter(args)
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


def add_parser(sub: Any) -> None:
    """Add `raster`, `sets build`, `sets info` and `features build` to the subcommands `sub`."""
    _add_raster_parser(sub)
    _add_sets_parser(sub)
    _add_features_parser(sub)


def _add_raster_parser(sub: Any) -> None:
    """`raster`: one sample's input raster as a PNG."""
    ras = sub.add_parser("raster", help="write one sample's bird's-eye-view input raster as a PNG")
    add_dataset_options(ras)
    ras.add_argument(
        "--index", type=int_at_least(0), required=True, help="sample index in the split's deterministic order"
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
        type=float_in(0.0, 100.0, unit=" m/px"),
        default=None,
        help="override metres per pixel (0 < m/px <= 100)",
    )
    ras.add_argument("--no-agents", action="store_true", help="map layers only (the map-only pretraining input)")
    ras.set_defaults(func=cmd_raster)


def _add_sets_parser(sub: Any) -> None:
    """`sets build` and `sets info`."""
    sets = sub.add_parser("sets", help="build or inspect trajectory sets")
    sets_sub = sets.add_subparsers(dest="sets_command", required=True)
    build = sets_sub.add_parser("build", help="greedy epsilon-cover (or fixed-size anchors) of a split's futures")
    add_dataset_options(build)
    add_workers_option(build)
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
    add_dataset_options(info, required=False)
    info.add_argument(
        "--epsilon", type=METRES, default=None, help="radius for the coverage measurement (default: the set's)"
    )
    info.add_argument("--json", action="store_true", help="print one JSON object")
    info.set_defaults(func=cmd_sets_info)


def _add_features_parser(sub: Any) -> None:
    """`features build`."""
    feats = sub.add_parser("features", help="cache model inputs (rasters, states, futures, off-road labels)")
    feats_sub = feats.add_subparsers(dest="features_command", required=True)
    fb = feats_sub.add_parser("build", help="render and label a split into a memory-mapped cache folder")
    add_dataset_options(fb)
    add_workers_option(fb)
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
