"""The training loop: `train_run` trains a config into a run folder, epoch by epoch, with a
checkpoint after every epoch, and resumes from it.

Under `torchrun`, every rank trains a DistributedDataParallel replica on its
DistributedSampler shard of each global batch (gloo on CPU, nccl on GPUs); rank 0 writes.
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path
from typing import Any, Final

import numpy as np
import torch
from torch.nn.parallel import DistributedDataParallel
from tqdm import tqdm

from bench.core.errors import DataFormatError, MissingDataError
from bench.core.validate import dumps_strict
from bench.train_config import TrainConfig
from bench.training.distributed import init_distributed, log_main, rank_device
from bench.training.model import build_model, describe_model
from bench.training.prepare import plan_run, prepare_run, train_indices, training_datasets
from bench.training.rundir import (
    CHECKPOINT_FORMAT,
    RunDir,
    claimed_run_dir,
    save_checkpoint,
    write_training_log,
)
from methods.data import CachedFeatures, epoch_loader, model_batch
from methods.losses import offroad_bce
from methods.trunk import fit_state_dict, short_reason

KILL_ENV: Final = "TRAJSET_BENCH_KILL_AT"  # "epoch:batch", tests only: SIGKILL the run there


def _optimizer(config: TrainConfig, params: Any) -> torch.optim.Optimizer:
    """The config's optimizer (SGD with momentum and weight decay, or Adam) at its base lr."""
    if config.optimizer == "sgd":
        return torch.optim.SGD(params, lr=config.lr, momentum=config.momentum, weight_decay=config.weight_decay)
    return torch.optim.Adam(params, lr=config.lr)


def train_run(
    config: TrainConfig,
    run_dir: Path,
    *,
    dataroot: str | Path | None = None,
    resume: bool = False,
    progress: bool = True,
) -> dict[str, Any]:
    """Train `config` into `run_dir`; `resume` continues from its last checkpoint.

    Returns a summary (epochs run, final loss, samples/s, weights origin).
    """
    os.environ.setdefault("CUBLAS_WORKSPACE_CONFIG", ":4096:8")  # cuBLAS needs it for deterministic kernels
    ddp = init_distributed()
    device = rank_device()
    torch.use_deterministic_algorithms(True, warn_only=device.type != "cpu")
    run_dir = Path(run_dir)
    run = RunDir(run_dir)
    plan = plan_run(config, run_dir, dataroot, resume, ddp)
    with claimed_run_dir(run_dir, ddp):
        trajectory_set = prepare_run(config, run_dir, plan, ddp)
        head, trunk = build_model(config, trajectory_set, plan.train.protocol.future_steps, device)
        device_ids = [device.index] if device.type == "cuda" else None
        model: torch.nn.Module = DistributedDataParallel(trunk, device_ids=device_ids) if ddp.world > 1 else trunk
        optimizer = _optimizer(config, model.parameters())
        start_epoch, history = 0, []
        if plan.resume_from is not None:
            state = plan.resume_from
            fit_state_dict(
                trunk, state.model, what="checkpoint weights", path=run.checkpoint, model=describe_model(config, head)
            )
            try:
                optimizer.load_state_dict(state.optimizer)
            except (ValueError, KeyError, TypeError, RuntimeError) as exc:
                raise DataFormatError(
                    f"the checkpoint's optimizer state does not fit {config.optimizer} on this "
                    f"model ({short_reason(exc)})",
                    path=run.checkpoint,
                ) from None
            start_epoch, history = state.epoch + 1, list(state.history)
            log_main(f"resuming {run_dir} after epoch {start_epoch}", ddp)
        per_rank = config.batch_size // ddp.world
        phases = [("pretrain", e) for e in range(config.map_only_epochs)] + [("train", e) for e in range(config.epochs)]
        datasets = training_datasets(config, run_dir, plan, trajectory_set)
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
    kill_at = os.environ.get(KILL_ENV)
    for epoch in range(start_epoch, len(phases)):
        phase, phase_epoch = phases[epoch]
        # map-only pretraining sees the whole split (it needs no futures); fine-tuning the fraction
        n_phase = len(datasets[phase])
        indices = np.arange(n_phase) if phase == "pretrain" else train_indices(n_phase, config)
        data = datasets[phase].subset(indices)  # numpy indices: no per-sample objects for workers to copy
        lr = config.lr * config.lr_decay**phase_epoch
        for group in optimizer.param_groups:
            group["lr"] = lr
        loader = epoch_loader(
            data,
            batch_size=per_rank,
            seed=config.seed,
            workers=config.workers,
            epoch=epoch,
            world=ddp.world,
            rank=ddp.rank,
            pin_memory=device.type == "cuda",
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
            disable=not (progress and ddp.main and sys.stderr.isatty()),
        )
        for b, cpu_batch in enumerate(bar):
            batch = model_batch(cpu_batch, device)  # uint8 images moved, then normalised there
            if kill_at == f"{epoch}:{b}":
                os.kill(os.getpid(), 9)
            if phase == "pretrain":
                outputs = model(batch["image"], torch.zeros_like(batch["state"]))
                logits = outputs[:, : batch["onroad"].shape[1]]
                loss = offroad_bce(logits, batch["onroad"], config.offroad_reduction)
                parts = {"offroad": float(loss.detach())}
            else:
                outputs = model(batch["image"], batch["state"])
                loss, parts = head.loss(outputs, batch, generator)
            optimizer.zero_grad(set_to_none=True)
            loss.backward()  # type: ignore[no-untyped-call]
            optimizer.step()
            n = batch["image"].shape[0] * ddp.world
            seen += n
            for k, v in {"loss": float(loss.detach()), **parts}.items():
                sums[k] = sums.get(k, 0.0) + v * n
            rate = seen / max(time.perf_counter() - started, 1e-9)
            bar.set_postfix(loss=f"{float(loss.detach()):.3f}", samples_s=f"{rate:.0f}")
        wall = time.perf_counter() - started
        record = {
            "epoch": epoch,
            "phase": phase,
            "lr": lr,
            "samples": seen,
            "wall_s": round(wall, 3),
            "samples_per_s": round(seen / max(wall, 1e-9), 2),
            **{k: v / max(seen, 1) for k, v in sums.items()},
        }
        history.append(record)
        if ddp.main:
            write_training_log(run.log, history)
            save_checkpoint(
                run.checkpoint,
                {
                    "format": CHECKPOINT_FORMAT,
                    "epoch": epoch,
                    "model": trunk.state_dict(),
                    "optimizer": optimizer.state_dict(),
                    "history": dumps_strict(history),
                },
            )
            log_main(
                f"{phase} epoch {phase_epoch + 1}: loss {record['loss']:.4f}, {record['samples_per_s']:.0f} samples/s",
                ddp,
            )
        ddp.barrier()
    if ddp.main:
        save_checkpoint(
            run.final,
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
    }
