"""What a table's runs will cost before any is trained: GPU-hours, disk and jobs (`table --dry-run`).

GPU time per run = training samples per epoch x epochs (map-only pretraining epochs
included) x GPU-seconds per sample. The GPU-seconds per sample come from the step time that
`python -m bench.gpu_check` recorded (`$TRAJSET_BENCH_CACHE/gpu_check.json`, or a file
given), a training step of batch `batch` on one GPU, where one is recorded; else from the
paper: "The per-batch core time was ~300 ms" (the paper's section 5.2, "Models were trained
for 20 epochs on a 4 GPU machine, using a batch size of 32"; SPEC.md 7.2: 32 is the global
batch), i.e. 0.3 s x 4 GPUs / 32 samples = 37.5 GPU-ms a sample. Both figures are at the
paper geometry (ResNet-50, 400 x 400): smaller rasters or trunks cost less, and the estimate
does not scale them down. Evaluation time is not counted.

Disk: one feature cache per (dataset, data, split, raster) input, shared by every run that
reads it (issue 21's shared caches), of height x width x 3 bytes a sample (uint8 RGB rasters;
the few bytes of state and targets a sample are left out): the val split for every run, the
train split too for runs with `inputs="cached"` (the paper configs stream their train inputs).
The run folders' weights and checkpoints are not counted.

Nothing here trains or writes: sample counts come from the store's complete runs, else the
split sizes SPEC.md states for the real datasets, else, for the embedded dataset, its
manifest's counts where it is generated; else they are unknown: a dry run does not generate
the embedded dataset (the first real run does).
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

from adapters.synthetic.generate import MANIFEST, default_dataroot
from bench.core.errors import BenchError
from bench.inputs.raster import get_raster_config
from bench.training.store import is_complete, run_dir_for
from methods.config import TrainConfig

# The paper's section 5.2: "The per-batch core time was ~300 ms", batch 32 on a 4 GPU machine.
PAPER_STEP_S: Final = 0.300
PAPER_BATCH: Final = 32
PAPER_GPUS: Final = 4
GPU_CHECK_FILE: Final = "gpu_check.json"

# Samples per split of the real datasets (SPEC.md 2.1 nuScenes, 2.2 Argoverse 1.1).
SPLIT_SAMPLES: Final[dict[tuple[str, str], int]] = {
    ("argoverse1", "train"): 205_942,
    ("argoverse1", "val"): 39_472,
    ("argoverse1", "test"): 78_143,
    ("nuscenes", "train"): 32_186,
    ("nuscenes", "train_val"): 8_560,
    ("nuscenes", "val"): 9_041,
}


@dataclass(frozen=True)
class StepRate:
    """GPU time per training sample and where the figure comes from.

    Attributes:
        gpu_s_per_sample: GPU-seconds to train on one sample (one step's time x GPUs / batch).
        source: one line naming the measurement or the paper's statement.
    """

    gpu_s_per_sample: float
    source: str


def gpu_check_path(given: Path | None = None) -> Path:
    """`given`, else `$TRAJSET_BENCH_CACHE/gpu_check.json` (where `bench.gpu_check` writes)."""
    if given is not None:
        return Path(given)
    base = Path(os.environ.get("TRAJSET_BENCH_CACHE", Path.home() / ".cache" / "trajset-bench"))
    return base / GPU_CHECK_FILE


def step_rate(gpu_check: Path | None = None, precision: str = "fp32") -> StepRate:
    """The measured rate of `gpu_check` (`{"gpu": name, "train_step_s": {"fp32": s, "bf16": s},
    "batch": 32}`, one GPU) at `precision`, where the file exists; else the paper's 300 ms per
    batch of 32 on 4 GPUs. A file given but missing, or unreadable, is refused on one line."""
    path = gpu_check_path(gpu_check)
    if not path.is_file():
        if gpu_check is not None:
            raise BenchError(f"--gpu-check {path}: no such file (write one with python -m bench.gpu_check)")
        return StepRate(
            PAPER_STEP_S * PAPER_GPUS / PAPER_BATCH,
            f"the paper's ~{PAPER_STEP_S * 1000:.0f} ms per batch of {PAPER_BATCH} on {PAPER_GPUS} GPUs "
            f"(no gpu_check measurement at {path})",
        )
    try:
        record: Any = json.loads(path.read_text(encoding="utf-8"))
        step_s = float(record["train_step_s"][precision])
        batch = int(record.get("batch", PAPER_BATCH))
        gpus = int(record.get("gpus", 1))
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise BenchError(f"gpu_check record {path}: unreadable ({type(exc).__name__}: {exc})") from None
    if step_s <= 0 or batch <= 0 or gpus <= 0:
        raise BenchError(f"gpu_check record {path}: step time, batch and GPUs must be positive")
    gpu = record.get("gpu", "an unnamed GPU")
    return StepRate(
        step_s * gpus / batch,
        f"measured by gpu_check on {gpu}: {step_s * 1000:.0f} ms per batch of {batch} ({precision}), {path}",
    )


@dataclass(frozen=True)
class RunCost:
    """One run of a table: its folder name, whether the store holds it, and its estimate.

    Attributes:
        name: the run's store folder name (`<config>-<dataset>-seed<seed>-<key>`).
        stored: whether a complete run is in the store (nothing to train).
        train_samples: samples of one training epoch (None: unknown).
        epochs: training epochs plus map-only pretraining epochs.
        gpu_hours: estimated GPU-hours to train (None: samples unknown; 0 when stored).
    """

    name: str
    stored: bool
    train_samples: int | None
    epochs: int
    gpu_hours: float | None


@dataclass(frozen=True)
class CacheCost:
    """One shared feature cache the runs read: (dataset, split, raster) and its size."""

    dataset: str
    split: str
    raster: str
    samples: int | None
    bytes: int | None
    stored: bool


@dataclass(frozen=True)
class Estimate:
    """A dry run's figures: the runs, the caches, the rate used and the jobs to launch."""

    runs: tuple[RunCost, ...]
    caches: tuple[CacheCost, ...]
    rate: StepRate
    jobs: int


def _split_samples(
    dataset: str,
    dataroot: str | Path | None,
    split: str,
    recorded: dict[tuple[str, str | None, str], int],
    real_sizes: bool = False,
) -> int | None:
    """Samples of a split: SPEC.md's size with `real_sizes`; else a stored run's record, else
    SPEC.md's size for real data, else the embedded manifest's count, else None."""
    if real_sizes:
        return SPLIT_SAMPLES.get((dataset, split))
    root = None if dataroot is None else str(dataroot)
    if (dataset, root, split) in recorded:
        return recorded[(dataset, root, split)]
    if dataroot is not None:
        return SPLIT_SAMPLES.get((dataset, split))
    manifest = default_dataroot() / MANIFEST
    if manifest.is_file():
        try:
            counts = json.loads(manifest.read_text(encoding="utf-8")).get(dataset, {})
            return int(counts[split]) if split in counts else None
        except (OSError, ValueError, TypeError):
            return None
    return None


def _recorded_samples(
    pending: Sequence[tuple[TrainConfig, str | Path | None]], store: Path | None
) -> dict[tuple[str, str | None, str], int]:
    """(dataset, dataroot, split) -> samples, from the `run.json` of the complete runs of
    `pending` and of the store's other runs on the same data (read only)."""
    out: dict[tuple[str, str | None, str], int] = {}
    folders = {run_dir_for(c, r, store).parent for c, r in pending}
    for folder in folders:
        if not folder.is_dir():
            continue
        for run in folder.iterdir():
            meta = run / "run.json"
            if not meta.is_file():
                continue
            try:
                record = json.loads(meta.read_text(encoding="utf-8"))
                config = json.loads((run / "config.json").read_text(encoding="utf-8"))
            except (OSError, ValueError):
                continue
            if record.get("complete") is not True or not isinstance(record.get("samples"), dict):
                continue
            ident = record.get("data_identity", {})
            root = ident.get("dataroot") if ident.get("data") == "real" else None
            dataset = str(config.get("dataset", ""))
            for role, split in (("train", config.get("train_split")), ("val", config.get("val_split"))):
                if split and role in record["samples"]:
                    out[(dataset, root, str(split))] = int(record["samples"][role])
    return out


def _resolved(root: str | Path | None) -> str | None:
    return None if root is None else str(Path(root).expanduser().resolve())


def estimate(
    pending: Sequence[tuple[TrainConfig, str | Path | None]],
    *,
    store: Path | None = None,
    rate: StepRate,
    default_splits: dict[str, tuple[str, str]] | None = None,
    real_sizes: bool = False,
) -> Estimate:
    """The cost of training `pending` (config, dataroot) into `store`; `default_splits` gives
    dataset -> (train, val) split names where a config leaves its split None (the adapters'
    defaults: train / val). `real_sizes`: count every split at SPEC.md's size of the real
    dataset (the paper-size estimate of a table on the embedded data)."""
    defaults = default_splits or {}
    recorded = _recorded_samples(pending, store)
    runs: list[RunCost] = []
    caches: dict[tuple[str, str | None, str, str], CacheCost] = {}
    seen: set[str] = set()
    for config, dataroot in pending:
        folder = run_dir_for(config, dataroot, store)
        if folder.name in seen:
            continue
        seen.add(folder.name)
        stored = is_complete(folder)
        root = _resolved(dataroot)
        train_split = config.train_split or defaults.get(config.dataset, ("train", "val"))[0]
        val_split = config.val_split or defaults.get(config.dataset, ("train", "val"))[1]
        train_samples = _split_samples(config.dataset, root, train_split, recorded, real_sizes)
        if train_samples is not None and config.train_fraction < 1.0:
            train_samples = math.ceil(train_samples * config.train_fraction)
        epochs = config.epochs + config.map_only_epochs
        hours = (
            0.0 if stored else None if train_samples is None else train_samples * epochs * rate.gpu_s_per_sample / 3600
        )
        runs.append(RunCost(folder.name, stored, train_samples, epochs, hours))
        preset = get_raster_config(config.raster)
        per_sample = preset.height_px * preset.width_px * 3
        splits = [val_split] + ([train_split] if config.inputs == "cached" else [])
        for split in splits:
            key = (config.dataset, root, split, config.raster)
            samples = _split_samples(config.dataset, root, split, recorded, real_sizes)
            was = caches.get(key)
            caches[key] = CacheCost(
                config.dataset,
                split,
                config.raster,
                samples,
                None if samples is None else samples * per_sample,
                stored and (was is None or was.stored),
            )
    jobs = sum(1 for r in runs if not r.stored)
    return Estimate(tuple(runs), tuple(caches.values()), rate, jobs)


def _gb(n: int | None) -> str:
    return "unknown" if n is None else f"{n / 1e9:.1f} GB"


def format_totals(est: Estimate) -> list[str]:
    """The totals of an estimate: runs to train with their GPU-hours, the caches' disk, the jobs."""
    todo = [r for r in est.runs if not r.stored]
    known = [r.gpu_hours for r in todo if r.gpu_hours is not None]
    total = f"{sum(known):.1f} GPU-h" + (f" (+{len(todo) - len(known)} runs unknown)" if len(known) < len(todo) else "")
    sizes = [c.bytes for c in est.caches if c.bytes is not None]
    disk = f"{sum(sizes) / 1e9:.1f} GB" + (
        f" (+{len(est.caches) - len(sizes)} caches unknown)" if len(sizes) < len(est.caches) else ""
    )
    return [
        f"to train: {len(todo)} of {len(est.runs)} runs, {total}",
        f"disk for the feature caches: {disk} (run folders' weights not counted)",
        f"jobs: {est.jobs}",
    ]


def format_estimate(est: Estimate) -> str:
    """The dry run's report: one line a run, one a cache, then the totals and the rate's source."""
    lines = ["runs:"]
    for r in est.runs:
        hours = "unknown (samples unknown)" if r.gpu_hours is None else f"{r.gpu_hours:.1f} GPU-h"
        state = "in the store" if r.stored else "to train"
        samples = "?" if r.train_samples is None else f"{r.train_samples:,}"
        lines.append(f"  {r.name}  {state}  {samples} samples x {r.epochs} epochs  {hours}")
    lines.append("feature caches (one per input, shared by the runs that read it):")
    for c in est.caches:
        samples = "?" if c.samples is None else f"{c.samples:,}"
        lines.append(f"  {c.dataset} {c.split} raster {c.raster}: {samples} samples, {_gb(c.bytes)}")
    lines += [
        *format_totals(est),
        f"step time: {est.rate.source}",
        "nothing was trained or written (dry run)",
    ]
    return "\n".join(lines) + "\n"
