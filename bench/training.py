"""The one training harness: every learned row comes out of `train_run` and `evaluate_run`.

A run directory holds `config.json`, `set.npz` (the trajectory set), `features/` (cached
rasters, states, futures and off-road labels per split), `checkpoint.pt` (after every
epoch, written atomically), `log.jsonl` (one line per epoch), `final.pt` and, after
evaluation, `metrics_<split>.json`.

Multi-process: under `torchrun`, every rank trains a DistributedDataParallel replica on
its DistributedSampler shard of each global batch (gloo on CPU, nccl on GPUs), rank 0
writes; evaluation shards samples across ranks and gathers each exactly once.
"""

from __future__ import annotations

import json
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

import numpy as np
import torch
import torch.distributed as dist
from torch.nn.parallel import DistributedDataParallel
from torch.utils.data import DataLoader, DistributedSampler, Subset
from tqdm import tqdm

from bench.atomic import atomic_path, write_text_atomic
from bench.errors import BenchError, DataFormatError, MissingDataError
from bench.feature_cache import FeatureCache, build_feature_cache
from bench.geometry import agent_to_global
from bench.harness import DAC_KS, offroad_matrix, open_dataset
from bench.metrics import DEFAULT_KS, dac_by_rank, per_sample_dac, per_sample_displacement
from bench.raster import Rasterizer, get_raster_config
from bench.registry import get_learned
from bench.train_config import TrainConfig
from bench.trajsets import (
    TrajectorySet,
    build_trajectory_set,
    load_trajectory_set,
    save_trajectory_set,
)
from bench.typing import NDArrayAny
from methods.data import CachedFeatures, make_loader
from methods.losses import offroad_bce
from methods.trunk import Trunk, TrunkConfig, seeded_module

CHECKPOINT_FORMAT: Final = 1
TOP_MODES: Final = 10  # metrics and DAC only look at the 10 most likely modes
KILL_ENV: Final = "TRAJSET_BENCH_KILL_AT"  # "epoch:batch", tests only: SIGKILL the run there


@dataclass
class Distributed:
    """This process's place in a torchrun job (world 1 without one)."""

    rank: int = 0
    world: int = 1

    @property
    def main(self) -> bool:
        """Whether this process writes files."""
        return self.rank == 0

    def barrier(self) -> None:
        """Wait for every rank (no-op alone)."""
        if self.world > 1:
            dist.barrier()


def init_distributed() -> Distributed:
    """Join the torchrun job described by the environment, if any."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        return Distributed()
    if not dist.is_initialized():
        dist.init_process_group(backend="nccl" if torch.cuda.is_available() else "gloo")
    return Distributed(rank=dist.get_rank(), world=dist.get_world_size())


def _log(msg: str, ddp: Distributed) -> None:
    if ddp.main:
        print(msg, file=sys.stderr, flush=True)


def _splits(config: TrainConfig, dataroot: str | Path | None) -> tuple[Any, Any]:
    train = open_dataset(config.dataset, dataroot, config.train_split)
    if config.train_split is None:
        name = next((s for s in ("train", "mini_train") if s in train.available_splits()), None)
        if name is None:
            raise MissingDataError("no train split here; set train_split in the config", dataset=config.dataset,
                                   path=train.dataroot)
        train = open_dataset(config.dataset, dataroot, name)
    val = open_dataset(config.dataset, dataroot, config.val_split)
    return train, val


def prepare_run(config: TrainConfig, run_dir: Path, dataroot: str | Path | None, ddp: Distributed) -> dict[str, Any]:
    """Config, trajectory set and feature caches of a run (built by rank 0, reused on resume)."""
    run_dir.mkdir(parents=True, exist_ok=True)
    config_path = run_dir / "config.json"
    if config_path.is_file():
        stored = TrainConfig.from_dict(json.loads(config_path.read_text()), source=config_path)
        if stored != config:
            raise BenchError("the run directory holds a different config; use a new --out or the same config",
                             path=config_path)
    train, val = _splits(config, dataroot)
    head_cls = get_learned(config.method)
    set_path = run_dir / "set.npz"
    ts_opt: TrajectorySet | None = None
    if ddp.main:
        write_text_atomic(config_path, config.to_json() + "\n")
        meta = {"dataset": config.dataset, "dataroot": str(train.dataroot), "train_split": train.split,
                "val_split": val.split, "protocol": train.protocol.name}
        write_text_atomic(run_dir / "run.json", json.dumps(meta, indent=1) + "\n")
        if head_cls.needs_set and not set_path.is_file():
            if config.set_file:
                ts = load_trajectory_set(config.set_file, train.protocol)
            else:
                _log(f"building the trajectory set from {train.name}/{train.split} futures", ddp)
                ts = build_trajectory_set(train, train.protocol, dataset=train.name, epsilon_m=config.set_epsilon_m,
                                          size=config.set_size, method="kmeans" if config.set_method == "kmeans" else "greedy",
                                          max_samples=config.set_max_samples, seed=config.seed)
            save_trajectory_set(ts, set_path)
        ts_opt = load_trajectory_set(set_path, train.protocol) if head_cls.needs_set else None
        for split, adapter in (("train", train), ("val", val)):
            for variant, draw_agents in (("", True), ("_maponly", False)):
                if variant and (split == "val" or config.map_only_epochs == 0):
                    continue
                folder = run_dir / "features" / f"{split}{variant}"
                if (folder / "meta.json").is_file():
                    continue
                _log(f"caching {adapter.name}/{adapter.split} features{variant} into {folder}", ddp)
                raster = get_raster_config(config.raster, draw_agents=draw_agents)
                has_map = next(iter(adapter)).map_ref is not None
                build_feature_cache(iter(adapter), folder, rasterizer=Rasterizer(raster, adapter.load_map),
                                    drivable=adapter.drivable_raster if has_map else None,
                                    trajectory_set=ts_opt if has_map else None,
                                    future_steps=adapter.protocol.future_steps,
                                    provenance={"dataset": adapter.name, "split": adapter.split,
                                                "protocol": adapter.protocol.name})
    ddp.barrier()
    if head_cls.needs_set and ts_opt is None:  # ranks other than 0 read what rank 0 wrote
        ts_opt = load_trajectory_set(set_path, train.protocol)
    return {"train": train, "val": val, "set": ts_opt, "head_cls": head_cls}


def _device(ddp: Distributed) -> torch.device:
    """This rank's GPU when there is one (LOCAL_RANK under torchrun), else the CPU."""
    if not torch.cuda.is_available():
        return torch.device("cpu")
    index = int(os.environ.get("LOCAL_RANK", "0"))
    torch.cuda.set_device(index)
    return torch.device("cuda", index)


def build_model(config: TrainConfig, ts: TrajectorySet | None, future_steps: int,
                device: torch.device | None = None) -> tuple[Any, Trunk]:
    """(head, trunk) with the trunk seeded from the config, on `device` (default CPU)."""
    device = device or torch.device("cpu")
    set_tensor = None if ts is None else torch.tensor(np.array(ts.trajectories), dtype=torch.float32, device=device)
    head = get_learned(config.method)(config, set_tensor, future_steps)
    trunk_cfg = TrunkConfig(backbone=config.backbone, hidden=config.hidden, backbone_weights=config.backbone_weights)
    try:
        trunk = seeded_module(lambda: Trunk(trunk_cfg, head.output_dim), config.seed)
    except ValueError as exc:
        raise BenchError(str(exc)) from None
    return head, trunk.to(device)


def _optimizer(config: TrainConfig, params: Any) -> torch.optim.Optimizer:
    if config.optimizer == "sgd":
        return torch.optim.SGD(params, lr=config.lr, momentum=config.momentum, weight_decay=config.weight_decay)
    return torch.optim.Adam(params, lr=config.lr)


def _train_indices(n: int, config: TrainConfig) -> NDArrayAny:
    """A nested subset: the first ceil(f n) of one fixed permutation (seed 0), sorted."""
    if config.train_fraction >= 1:
        return np.arange(n)
    keep = max(1, int(np.ceil(config.train_fraction * n)))
    return np.sort(np.random.default_rng(0).permutation(n)[:keep])


def _save_checkpoint(path: Path, state: dict[str, Any]) -> None:
    with atomic_path(path, suffix=".pt") as tmp:
        torch.save(state, tmp)


def _load_checkpoint(path: Path) -> dict[str, Any]:
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 - torch raises many types for damaged files
        raise DataFormatError(f"unreadable checkpoint ({type(exc).__name__}: {exc})".splitlines()[0], path=path) from None
    if not isinstance(state, dict) or state.get("format") != CHECKPOINT_FORMAT:
        raise DataFormatError("not a trajset-bench checkpoint", path=path)
    return state


def train_run(config: TrainConfig, run_dir: Path, *, dataroot: str | Path | None = None, resume: bool = False,
              progress: bool = True) -> dict[str, Any]:
    """Train `config` into `run_dir`; `resume` continues from its last checkpoint.

    Returns a summary (epochs run, final loss, samples/s, weights origin).
    """
    os.environ.setdefault("CUBLAS_WORKSPACE_CONFIG", ":4096:8")  # cuBLAS needs it for deterministic kernels
    ddp = init_distributed()
    device = _device(ddp)
    torch.use_deterministic_algorithms(True, warn_only=device.type != "cpu")
    run_dir = Path(run_dir)
    checkpoint = run_dir / "checkpoint.pt"
    if not resume and checkpoint.is_file():
        raise BenchError("run directory already has a checkpoint; pass --resume to continue it or use a new --out",
                         path=run_dir)
    ctx = prepare_run(config, run_dir, dataroot, ddp)
    head, trunk = build_model(config, ctx["set"], ctx["train"].protocol.future_steps, device)
    device_ids = [device.index] if device.type == "cuda" else None
    model: torch.nn.Module = DistributedDataParallel(trunk, device_ids=device_ids) if ddp.world > 1 else trunk
    optimizer = _optimizer(config, model.parameters())
    start_epoch, history = 0, []
    if resume and checkpoint.is_file():
        state = _load_checkpoint(checkpoint)
        trunk.load_state_dict(state["model"])
        optimizer.load_state_dict(state["optimizer"])
        start_epoch, history = int(state["epoch"]) + 1, list(json.loads(state["history"]))
        _log(f"resuming {run_dir} after epoch {start_epoch}", ddp)
    if config.batch_size % ddp.world:
        raise BenchError(f"batch_size {config.batch_size} must be divisible by the {ddp.world} processes")
    per_rank = config.batch_size // ddp.world
    phases = [("pretrain", e) for e in range(config.map_only_epochs)] + [("train", e) for e in range(config.epochs)]
    datasets = {"train": CachedFeatures(run_dir / "features" / "train")}
    if config.map_only_epochs:
        datasets["pretrain"] = CachedFeatures(run_dir / "features" / "train_maponly")
    if datasets["train"].cache.onroad is None and (config.offroad_lambda > 0 or config.map_only_epochs):
        raise MissingDataError("the off-road loss needs maps, and this dataset has none", dataset=config.dataset)
    kill_at = os.environ.get(KILL_ENV)
    for epoch in range(start_epoch, len(phases)):
        phase, phase_epoch = phases[epoch]
        # map-only pretraining sees the whole split (it needs no futures); fine-tuning the fraction
        n_phase = len(datasets[phase])
        indices = np.arange(n_phase) if phase == "pretrain" else _train_indices(n_phase, config)
        data = Subset(datasets[phase], indices.tolist())
        lr = config.lr * config.lr_decay ** phase_epoch
        for group in optimizer.param_groups:
            group["lr"] = lr
        sampler: DistributedSampler[Any] = DistributedSampler(data, num_replicas=ddp.world, rank=ddp.rank, shuffle=True,
                                                              seed=config.seed, drop_last=True)
        sampler.set_epoch(epoch)
        loader = make_loader(data, batch_size=per_rank, shuffle=False, seed=config.seed, workers=config.workers,
                             sampler=sampler, epoch=epoch, drop_last=True)
        generator = torch.Generator().manual_seed(config.seed * 7919 + epoch * 31 + ddp.rank)
        model.train()
        sums: dict[str, float] = {}
        seen, started = 0, time.perf_counter()
        bar = tqdm(loader, desc=f"{phase} epoch {phase_epoch + 1}", unit="batch", file=sys.stderr, leave=False,
                   disable=not (progress and ddp.main and sys.stderr.isatty()))
        for b, cpu_batch in enumerate(bar):
            batch = {k: v.to(device, non_blocking=True) for k, v in cpu_batch.items()}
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
        record = {"epoch": epoch, "phase": phase, "lr": lr, "samples": seen, "wall_s": round(wall, 3),
                  "samples_per_s": round(seen / max(wall, 1e-9), 2), **{k: v / max(seen, 1) for k, v in sums.items()}}
        history.append(record)
        if ddp.main:
            with (run_dir / "log.jsonl").open("a") as fh:
                fh.write(json.dumps(record) + "\n")
            _save_checkpoint(checkpoint, {"format": CHECKPOINT_FORMAT, "epoch": epoch, "model": trunk.state_dict(),
                                          "optimizer": optimizer.state_dict(), "history": json.dumps(history)})
            _log(f"{phase} epoch {phase_epoch + 1}: loss {record['loss']:.4f}, {record['samples_per_s']:.0f} samples/s", ddp)
        ddp.barrier()
    if ddp.main:
        _save_checkpoint(run_dir / "final.pt", {"format": CHECKPOINT_FORMAT, "epoch": len(phases) - 1,
                                                "model": trunk.state_dict(), "optimizer": {}, "history": json.dumps(history),
                                                "weights_origin": trunk.weights_origin})
    ddp.barrier()
    last = history[-1] if history else {}
    return {"run_dir": str(run_dir), "epochs": len(phases), "final_loss": last.get("loss"),
            "samples_per_s": last.get("samples_per_s"), "weights_origin": trunk.weights_origin, "world": ddp.world}


def load_trained(run_dir: Path) -> tuple[TrainConfig, Any, Trunk, dict[str, Any]]:
    """(config, head, trunk with the final weights, run metadata) of a finished run."""
    run_dir = Path(run_dir)
    for name in ("config.json", "run.json", "final.pt"):
        if not (run_dir / name).is_file():
            raise MissingDataError(f"not a finished run: {name} is missing (train it first)", path=run_dir)
    config = TrainConfig.from_dict(json.loads((run_dir / "config.json").read_text()), source=run_dir / "config.json")
    meta = json.loads((run_dir / "run.json").read_text())
    ts = load_trajectory_set(run_dir / "set.npz") if (run_dir / "set.npz").is_file() else None
    future_steps = ts.future_steps if ts is not None else FeatureCache(run_dir / "features" / "val").meta["future_steps"]
    head, trunk = build_model(config, ts, future_steps)
    state = _load_checkpoint(run_dir / "final.pt")
    trunk.load_state_dict(state["model"])
    trunk.eval()
    return config, head, trunk, meta


@torch.no_grad()
def predict_cache(head: Any, trunk: Trunk, cache_dir: Path, indices: NDArrayAny,
                  batch_size: int = 64) -> dict[str, NDArrayAny]:
    """Top-10 agent-frame modes, probabilities and head diagnostics for `indices` of a cache."""
    data = CachedFeatures(cache_dir, indices)
    out: dict[str, list[NDArrayAny]] = {}
    for batch in DataLoader(data, batch_size=batch_size, shuffle=False):
        outputs = trunk(batch["image"], batch["state"])
        traj, probs = head.decode(outputs)
        k = min(TOP_MODES, probs.shape[1])
        top = torch.argsort(-probs, dim=1, stable=True)[:, :k]
        rows = torch.arange(probs.shape[0])[:, None]
        parts = {"trajectories": traj[rows, top].double().numpy(), "probabilities": probs[rows, top].double().numpy(),
                 "index": batch["index"].numpy()}
        parts.update({k2: v.double().numpy() for k2, v in head.diagnostics(outputs).items()})
        for key, value in parts.items():
            out.setdefault(key, []).append(value)
    return {k: np.concatenate(v) for k, v in out.items()}


def evaluate_run(run_dir: Path, *, split: str = "val", flavour: str = "paper") -> dict[str, Any]:
    """Metrics of a finished run on its cached `split` features: minADE_k, minFDE_k,
    MissRate_k_2 (k = 1, 5, 10), DAC_k where maps exist, DAC by mode rank, and MultiPath's
    residual norms. Under torchrun, ranks score interleaved shards, gathered once each."""
    ddp = init_distributed()
    config, head, trunk, meta = load_trained(Path(run_dir))
    cache_dir = Path(run_dir) / "features" / split
    cache = FeatureCache(cache_dir)
    indices = np.arange(len(cache))[ddp.rank :: ddp.world]
    part = predict_cache(head, trunk, cache_dir, indices)
    if ddp.world > 1:
        gathered: list[Any] = [None] * ddp.world
        dist.all_gather_object(gathered, part)
        merged = {k: np.concatenate([g[k] for g in gathered]) for k in part}
        order = np.argsort(merged["index"], kind="stable")
        part = {k: v[order] for k, v in merged.items()}
    if not np.array_equal(part["index"], np.arange(len(cache))):
        raise BenchError("evaluation did not score every sample exactly once", path=cache_dir)
    gt = np.asarray(cache.futures, dtype=np.float64)
    gt_valid = np.asarray(cache.future_valid, dtype=bool)
    per = per_sample_displacement(part["trajectories"], part["probabilities"], gt, ks=DEFAULT_KS, flavour=flavour,
                                  gt_valid=gt_valid)
    metrics: dict[str, Any] = {k: float(v.mean()) for k, v in per.items()}
    if all(r is not None for r in cache.map_refs):
        adapter = open_dataset(meta["dataset"], meta["dataroot"], meta[f"{split}_split"])
        poses = np.asarray(cache.poses)
        world = np.stack([agent_to_global(t, pose[:2], float(pose[2])) for t, pose in zip(part["trajectories"], poses, strict=True)])
        offroad = offroad_matrix(adapter, cache.map_refs, cache.keys, world, flavour=flavour)
        for k in DAC_KS:
            metrics[f"DAC_{k}"] = float(per_sample_dac(offroad, part["probabilities"], k).mean())
        metrics["DAC_by_rank"] = dac_by_rank(offroad, part["probabilities"], part["probabilities"].shape[1]).tolist()
    for key in ("residual_l1", "residual_linf"):
        if key in part:
            metrics[key] = float(part[key].mean())
    metrics.update(samples=int(len(cache)), split=split, flavour=flavour, method=config.method, config=config.name,
                   dataset=meta["dataset"], set_size=None if head.trajectory_set is None else int(head.trajectory_set.shape[0]))
    if ddp.main:
        write_text_atomic(Path(run_dir) / f"metrics_{split}.json", json.dumps(metrics, indent=1) + "\n")
        from bench.plots import plot_run

        plot_run(Path(run_dir), metrics)
    return metrics
