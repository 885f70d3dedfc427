r"""The input pipeline of a training config, on its own: the DataLoader a run iterates (the
config's batch size, workers, sampler and raster), without the model steps, timed and with
its memory measured as it goes.

    python -m bench.training.pipeline_check --config covernet_paper_argoverse_eps2 \\
        --dataroot /tmp/scale/argoverse1 --split train --steps 500

reads the split into its parsed-sample cache when it has none, builds the config's
trajectory set (or reads `--set`), then draws `--steps` batches exactly as `train_run`
would (`bench.training.prepare.training_datasets`, `methods.data.epoch_loader`, the loop's own: a
`DistributedSampler` of one rank, epoch after epoch, each batch's uint8 images normalised
here as the loop does: `methods.data.model_batch`) and prints one JSON object: wall time,
samples/s, and the memory of the main process and its DataLoader workers (summed RSS and
PSS, from /proc) at the steps `--report-at` names. PSS splits the pages workers share with
the main process between them; RSS counts them in each. Model steps are not run: this
measures what feeds them (ResNet-50 at 400 x 400 on a CPU runs a few samples a second).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

from bench.core.adapter import Adapter
from bench.core.errors import BenchError

KIB = 1024


def child_pids(pid: int) -> list[int]:
    """The live child processes of `pid` (from /proc/*/stat; empty where /proc is absent)."""
    children = []
    for entry in Path("/proc").iterdir() if Path("/proc").is_dir() else ():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
        except OSError:
            continue
        fields = stat[stat.rindex(")") + 2 :].split()  # after "pid (comm) ": state, ppid, ...
        if int(fields[1]) == pid:
            children.append(int(entry.name))
    return sorted(children)


def memory_bytes(pids: Sequence[int]) -> dict[str, int]:
    """Summed `Rss` and `Pss` (bytes) of `pids` (/proc/PID/smaps_rollup); a process that ended
    meanwhile counts 0."""
    total = {"rss": 0, "pss": 0}
    for pid in pids:
        try:
            lines = Path(f"/proc/{pid}/smaps_rollup").read_text().splitlines()
        except OSError:
            continue
        for line in lines:
            key, _, value = line.partition(":")
            if key in ("Rss", "Pss"):
                total[key.lower()] += int(value.split()[0]) * KIB
    return total


def pipeline_memory() -> dict[str, int]:
    """Memory of this process and its children (the DataLoader workers), bytes."""
    me = os.getpid()
    return memory_bytes([me, *child_pids(me)])


def run_pipeline(
    dataset: Any,
    *,
    batch_size: int,
    workers: int,
    seed: int,
    steps: int,
    report_at: Sequence[int] = (),
) -> dict[str, Any]:
    """Draw `steps` batches of `dataset` as `train_run` does (one rank's DistributedSampler,
    shuffled, last partial batch dropped, a new order each epoch); returns wall seconds,
    samples/s, and at each step of `report_at` the memory now and the most seen so far
    (sampled after every batch)."""
    from methods.data import epoch_loader, model_batch

    if len(dataset) < batch_size:
        raise BenchError(f"the split has {len(dataset)} samples, fewer than one batch of {batch_size}")
    marks = sorted(set(report_at))
    out: dict[str, Any] = {"steps": steps, "batch_size": batch_size, "workers": workers, "samples": 0}
    peak = {"rss": 0, "pss": 0}
    at: dict[str, Any] = {}
    step, epoch, seen = 0, 0, 0
    started = time.perf_counter()
    first_batch_s = None
    while step < steps:
        loader = epoch_loader(dataset, batch_size=batch_size, seed=seed, workers=workers, epoch=epoch)
        for cpu_batch in loader:
            batch = model_batch(cpu_batch)  # the loop's normalisation of the batch, on the CPU
            step += 1
            seen += int(batch["image"].shape[0])
            if first_batch_s is None:
                first_batch_s = time.perf_counter() - started
            now = pipeline_memory()
            peak = {k: max(peak[k], now[k]) for k in peak}
            if step in marks:
                wall = time.perf_counter() - started
                at[str(step)] = {
                    "wall_s": round(wall, 2),
                    "samples_per_s": round(seen / wall, 1),
                    "rss_mb": round(now["rss"] / 2**20, 1),
                    "pss_mb": round(now["pss"] / 2**20, 1),
                    "peak_rss_mb": round(peak["rss"] / 2**20, 1),
                    "peak_pss_mb": round(peak["pss"] / 2**20, 1),
                }
            if step >= steps:
                break
        epoch += 1
    wall = time.perf_counter() - started
    out.update(
        samples=seen,
        epochs_started=epoch + (step < steps),
        wall_s=round(wall, 2),
        first_batch_s=round(first_batch_s or 0.0, 2),
        samples_per_s=round(seen / wall, 1),
        peak_rss_mb=round(peak["rss"] / 2**20, 1),
        peak_pss_mb=round(peak["pss"] / 2**20, 1),
        at_step=at,
    )
    return out


def streamed_dataset(config: Any, adapter: Adapter, trajectory_set: Any) -> Any:
    """The train dataset a run of `config` on `adapter`'s split iterates (`training_datasets`)."""
    from bench.core.registry import get_learned
    from bench.training.prepare import RunPlan, training_datasets

    first = next(iter(adapter), None)
    if first is None:
        raise adapter.no_samples_error()
    plan = RunPlan(adapter, adapter, get_learned(config.method), {"train": first.map_ref is not None}, None, None)
    return training_datasets(config, Path("."), plan, trajectory_set)["train"]


def main(argv: Sequence[str] | None = None) -> int:
    """The command line (see the module docstring)."""
    from bench.core.atomic import write_text_atomic
    from bench.core.validate import dumps_strict
    from bench.datasets import open_dataset
    from bench.inputs.trajsets import build_trajectory_set, load_trajectory_set
    from bench.training.configs import load_config
    from methods.config import SetMethodConfig

    p = argparse.ArgumentParser(prog="python -m bench.training.pipeline_check", description=__doc__.split("\n\n")[0])
    p.add_argument("--config", default="covernet_paper_argoverse_eps2", help="a named config or a JSON file")
    p.add_argument("--dataroot", default=None, help="the dataset's root (default: the embedded dataset)")
    p.add_argument("--split", default=None, help="the split to draw (default: the config's train split, else train)")
    p.add_argument("--steps", type=int, default=500, help="batches to draw")
    p.add_argument("--report-at", default="50,500", help="steps at which memory is reported, comma-separated")
    p.add_argument("--workers", type=int, default=None, help="DataLoader workers (default: the config's)")
    p.add_argument("--batch-size", type=int, default=None, help="batch size (default: the config's)")
    p.add_argument("--set", default=None, help="a trajectory-set file instead of building the config's set")
    p.add_argument("--read-workers", type=int, default=2, help="processes that parse the split the first time")
    p.add_argument("--out", default=None, help="also write the JSON here")
    args = p.parse_args(argv)
    try:
        config = load_config(args.config, workers=args.workers, batch_size=args.batch_size)
        config = replace(config, inputs="streamed")
        split = args.split or config.train_split or "train"
        adapter = open_dataset(config.dataset, args.dataroot, split)
        t0 = time.perf_counter()
        adapter.sample_cache_folder(workers=args.read_workers)
        cache_s = time.perf_counter() - t0
        trajectory_set, set_s = None, 0.0
        if isinstance(config, SetMethodConfig):
            t0 = time.perf_counter()
            source = args.set or config.set_file
            if source:
                trajectory_set = load_trajectory_set(source, adapter.protocol)
            else:
                trajectory_set = build_trajectory_set(
                    adapter.samples(), adapter.protocol, dataset=adapter.name, **config.set_build_options()
                )
            set_s = time.perf_counter() - t0
        dataset = streamed_dataset(config, adapter, trajectory_set)
        report_at = [int(s) for s in args.report_at.split(",") if s.strip()]
        result = {
            "config": config.name,
            "dataset": adapter.name,
            "split": adapter.split,
            "split_samples": len(dataset),
            "raster": config.raster,
            "set_size": None if trajectory_set is None else trajectory_set.size,
            "sample_cache_s": round(cache_s, 2),
            "set_s": round(set_s, 2),
            "memory_before_mb": round(pipeline_memory()["rss"] / 2**20, 1),
            **run_pipeline(
                dataset,
                batch_size=config.batch_size,
                workers=config.workers,
                seed=config.seed,
                steps=args.steps,
                report_at=report_at,
            ),
            "load_average": [round(x, 2) for x in os.getloadavg()],
        }
    except BenchError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    text = dumps_strict(result, indent=1) + "\n"
    if args.out:
        write_text_atomic(Path(args.out), text)
    sys.stdout.write(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
