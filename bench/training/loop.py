"""The training loop: `train_run` trains a config into a run folder, epoch by epoch, with a
checkpoint after every epoch, and resumes from it.

Under `torchrun`, every rank trains a DistributedDataParallel replica on its
DistributedSampler shard of each global batch (gloo on CPU, nccl on GPUs); rank 0 writes.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.nn.parallel import DistributedDataParallel
from tqdm import tqdm

from bench.core.errors import DataFormatError, MissingDataError
from bench.core.validate import dumps_strict
from bench.training.device import autocast, configure_training, prepare_model, resolve_device
from bench.training.distributed import init_distributed, log_main
from bench.training.model import build_model, describe_model
from bench.training.prepare import plan_run, prepare_run, train_indices, training_datasets
from bench.training.rundir import (
    CHECKPOINT_FORMAT,
    RunDir,
    claimed_run_dir,
    save_checkpoint,
    write_training_log,
)
from methods.config import TrainConfig
from methods.data import CachedFeatures, epoch_loader, model_batch
from methods.losses import offroad_bce
from methods.trunk import fit_state_dict, short_reason

# Called before each training step with (epoch, batch index): a test stops a run there to
# check the resume (tests/training/); None in normal use.
BatchHook = Callable[[int, int], None]


def _optimizer(config: TrainConfig, params: Any) -> torch.optim.Optimizer:
    """The config's optimizer (SGD with momentum and weight decay, or Adam) at its base lr."""
    if config.optimizer == "sgd":
        return torch.optim.SGD(params, lr=config.lr, momentum=config.momentum, weight_decay=config.weight_decay)
    return torch.optim.Adam(params, lr=config.lr)


@dataclass(frozen=True)
class _Training:
    """What every epoch of one run uses: the config, the model (DDP-wrapped under torchrun)
    and its parts, the optimizer, the datasets per phase, and where it runs and writes."""

    config: TrainConfig
    run: RunDir
    head: Any
    trunk: Any
    model: torch.nn.Module
    optimizer: torch.optim.Optimizer
    datasets: dict[str, Any]
    device: torch.device
    ddp: Any
    progress: bool
    scaler: torch.amp.GradScaler


def _resume_state(training: _Training, plan: Any, run_dir: Path) -> tuple[int, list[dict[str, Any]]]:
    """The first epoch to train and the history so far: 0 and [] for a new run, else from the
    plan's checkpoint, whose weights and optimizer state must fit this model."""
    if plan.resume_from is None:
        return 0, []
    state, run, config = plan.resume_from, training.run, training.config
    fit_state_dict(
        training.trunk,
        state.model,
        what="checkpoint weights",
        path=run.checkpoint,
        model=describe_model(config, training.head),
    )
    try:
        training.optimizer.load_state_dict(state.optimizer)
    except (ValueError, KeyError, TypeError, RuntimeError) as exc:
        raise DataFormatError(
            f"the checkpoint's optimizer state does not fit {config.optimizer} on this model ({short_reason(exc)})",
            path=run.checkpoint,
        ) from None
    log_main(f"resuming {run_dir} after epoch {state.epoch + 1}", training.ddp)
    return state.epoch + 1, list(state.history)


def _check_labels(config: TrainConfig, datasets: dict[str, Any], trajectory_set: Any) -> None:
    """The off-road loss needs labels, and each cache must label the run's own set."""
    if datasets["train"].onroad_size is None and (config.offroad_lambda > 0 or config.map_only_epochs):
        raise MissingDataError("the off-road loss needs maps, and this dataset has none", dataset=config.dataset)
    for name, cached in datasets.items():
        labels = cached.onroad_size
        if labels is not None and trajectory_set is not None and labels != trajectory_set.size:
            where = cached.folder / "meta.json" if isinstance(cached, CachedFeatures) else None
            raise DataFormatError(
                f"the {name} cache labels {labels} set trajectories, the run's set.npz "
                f"has {trajectory_set.size}; delete the features folder to rebuild it",
                path=where,
            )


def _train_epoch(
    training: _Training, epoch: int, phase: str, phase_epoch: int, on_batch: BatchHook | None
) -> dict[str, Any]:
    """One epoch of `phase` (`pretrain`: map-only, on the whole split; `train`: the fraction),
    returning its log record (loss means per sample, samples/s)."""
    config, ddp, model, optimizer = training.config, training.ddp, training.model, training.optimizer
    n_phase = len(training.datasets[phase])
    indices = np.arange(n_phase) if phase == "pretrain" else train_indices(n_phase, config)
    data = training.datasets[phase].subset(indices)  # numpy indices: no per-sample objects for workers to copy
    lr = config.lr * config.lr_decay**phase_epoch
    for group in optimizer.param_groups:
        group["lr"] = lr
    loader = epoch_loader(
        data,
        batch_size=config.batch_size // ddp.world,
        seed=config.seed,
        workers=config.workers,
        epoch=epoch,
        world=ddp.world,
        rank=ddp.rank,
        pin_memory=training.device.type == "cuda",
    )
    generator = torch.Generator().manual_seed(config.seed * 7919 + epoch * 31 + ddp.rank)
    model.train()
    sums: dict[str, float] = {}
    seen, started = 0, time.perf_counter()
    bar = tqdm(
        loader,
        desc=f"{phase} epoch {phase_epoch + 1}",
        unit="batch",
        file=sys.stderr,
        leave=False,
        disable=not (training.progress and ddp.main and sys.stderr.isatty()),
    )
    for b, cpu_batch in enumerate(bar):
        batch = model_batch(cpu_batch, training.device)  # uint8 images moved, then normalised there
        if on_batch is not None:
            on_batch(epoch, b)
        pretrain = phase == "pretrain"
        with autocast(training.device, config.precision):  # the forward pass; losses in fp32 below
            outputs = model(batch["image"], torch.zeros_like(batch["state"]) if pretrain else batch["state"])
        outputs = outputs.float()
        if pretrain:
            logits = outputs[:, : batch["onroad"].shape[1]]
            loss = offroad_bce(logits, batch["onroad"], config.offroad_reduction)
            parts = {"offroad": float(loss.detach())}
        else:
            loss, parts = training.head.loss(outputs, batch, generator)
        optimizer.zero_grad(set_to_none=True)
        training.scaler.scale(loss).backward()  # type: ignore[no-untyped-call]
        training.scaler.step(optimizer)
        training.scaler.update()
        n = batch["image"].shape[0] * ddp.world
        seen += n
        for k, v in {"loss": float(loss.detach()), **parts}.items():
            sums[k] = sums.get(k, 0.0) + v * n
        rate = seen / max(time.perf_counter() - started, 1e-9)
        bar.set_postfix(loss=f"{float(loss.detach()):.3f}", samples_s=f"{rate:.0f}")
    wall = time.perf_counter() - started
    return {
        "epoch": epoch,
        "phase": phase,
        "lr": lr,
        "samples": seen,
        "wall_s": round(wall, 3),
        "samples_per_s": round(seen / max(wall, 1e-9), 2),
        **{k: v / max(seen, 1) for k, v in sums.items()},
    }


def _save_epoch(training: _Training, epoch: int, history: list[dict[str, Any]]) -> None:
    """Rank 0 writes the log and the checkpoint after an epoch, then says so."""
    if training.ddp.main:
        write_training_log(training.run.log, history)
        save_checkpoint(
            training.run.checkpoint,
            {
                "format": CHECKPOINT_FORMAT,
                "epoch": epoch,
                "model": training.trunk.state_dict(),
                "optimizer": training.optimizer.state_dict(),
                "history": dumps_strict(history),
            },
        )
        record = history[-1]
        log_main(
            f"{record['phase']} epoch {_phase_epoch(training.config, epoch) + 1}: loss {record['loss']:.4f}, "
            f"{record['samples_per_s']:.0f} samples/s",
            training.ddp,
        )
    training.ddp.barrier()


def _phases(config: TrainConfig) -> list[tuple[str, int]]:
    """(phase, epoch within it) of every epoch: map-only pretraining first, then training."""
    return [("pretrain", e) for e in range(config.map_only_epochs)] + [("train", e) for e in range(config.epochs)]


def _phase_epoch(config: TrainConfig, epoch: int) -> int:
    return _phases(config)[epoch][1]


def train_run(
    config: TrainConfig,
    run_dir: Path,
    *,
    dataroot: str | Path | None = None,
    resume: bool = False,
    progress: bool = True,
    on_batch: BatchHook | None = None,
    device: str = "auto",
) -> dict[str, Any]:
    """Train `config` into `run_dir`; `resume` continues from its last checkpoint; `on_batch`
    is called with (epoch, batch index) before each step (None: nothing). `device`: `auto`
    (this rank's GPU when there is one, else the CPU), `cpu`, `cuda` or `cuda:N`; the
    config's `precision` sets the forward passes' autocast dtype.

    Returns a summary (epochs run, final loss, samples/s, weights origin, device).
    """
    ddp = init_distributed(device)
    compute_device = resolve_device(device)
    configure_training(compute_device)
    run_dir = Path(run_dir)
    plan = plan_run(config, run_dir, dataroot, resume, ddp)
    with claimed_run_dir(run_dir, ddp):
        trajectory_set = prepare_run(config, run_dir, plan, ddp)
        head, trunk = build_model(config, trajectory_set, plan.train.protocol.future_steps, compute_device)
        trunk = prepare_model(trunk, compute_device)
        device_ids = [compute_device.index] if compute_device.type == "cuda" else None
        model: torch.nn.Module = DistributedDataParallel(trunk, device_ids=device_ids) if ddp.world > 1 else trunk
        datasets = training_datasets(config, run_dir, plan, trajectory_set)
        training = _Training(
            config,
            RunDir(run_dir),
            head,
            trunk,
            model,
            _optimizer(config, model.parameters()),
            datasets,
            compute_device,
            ddp,
            progress,
            # fp16 gradients underflow without loss scaling; bf16 and fp32 need none
            torch.amp.GradScaler(
                compute_device.type, enabled=config.precision == "fp16" and compute_device.type == "cuda"
            ),
        )
        start_epoch, history = _resume_state(training, plan, run_dir)
        _check_labels(config, datasets, trajectory_set)
    phases = _phases(config)
    for epoch in range(start_epoch, len(phases)):
        phase, phase_epoch = phases[epoch]
        history.append(_train_epoch(training, epoch, phase, phase_epoch, on_batch))
        _save_epoch(training, epoch, history)
    if ddp.main:
        save_checkpoint(
            training.run.final,
            {
                "format": CHECKPOINT_FORMAT,
                "epoch": len(phases) - 1,
                "model": trunk.state_dict(),
                "optimizer": {},
                "history": dumps_strict(history),
                "weights_origin": trunk.weights_origin,
            },
        )
    ddp.barrier()
    last = history[-1] if history else {}
    return {
        "run_dir": str(run_dir),
        "epochs": len(phases),
        "final_loss": last.get("loss"),
        "samples_per_s": last.get("samples_per_s"),
        "weights_origin": trunk.weights_origin,
        "world": ddp.world,
        "device": str(compute_device),
    }
