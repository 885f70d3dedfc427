r"""A short, prepared check for a GPU machine: what the paper profile costs there.

    python -m bench.gpu_check                 # on the GPU machine; --device cpu runs it anywhere

times, at the paper geometry (the config `covernet_offroad_paper_argoverse_eps2`: ResNet-50,
400 x 400 rasters at 0.25 m/px, batch 32, CoverNet over a 1,571-trajectory set, the size
the paper reports for eps = 2 m on Argoverse, with the off-road loss):

- a training step (forward, loss, backward, SGD step), in fp32 and in bf16 autocast;
- evaluation throughput (forward passes of 64, no gradients), in fp32 and bf16;
- the DataLoader's streamed-input rate beside them (`bench.training.pipeline_check` on the
  embedded Argoverse 1.1 train split, or `--dataroot`), the rate the steps must be fed at.

The model is randomly initialised (`backbone_weights none`: the step time does not depend on
the weights, and the GPU machine needs no download), the batches are random uint8 rasters,
so only the arithmetic is measured. It prints one JSON object and records it in
`$TRAJSET_BENCH_CACHE/gpu_check.json` (or `--out`), where `table --dry-run` finds the step
time for its GPU-hours.
"""

from __future__ import annotations

import argparse
import functools
import platform
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any, Final

from bench.core.atomic import write_text_atomic
from bench.core.compute import PRECISIONS, Precision
from bench.core.errors import BenchError
from bench.core.paths import gpu_check_record
from bench.core.validate import dumps_strict

CONFIG: Final = "covernet_offroad_paper_argoverse_eps2"
PAPER_SET_SIZE: Final = 1571  # SPEC 3: [S]'s greedy cover at eps = 2 m on Argoverse
RECORD_FORMAT: Final = 1


def _synchronise(device: Any) -> None:
    import torch

    if device.type == "cuda":
        torch.cuda.synchronize(device)


def _timed(step: Callable[[], None], device: Any, warmup: int, repeats: int) -> float:
    """Mean seconds of `step` over `repeats` calls after `warmup` calls (GPU work awaited)."""
    for _ in range(warmup):
        step()
    _synchronise(device)
    started = time.perf_counter()
    for _ in range(repeats):
        step()
    _synchronise(device)
    return (time.perf_counter() - started) / repeats


def _batch(config: Any, set_size: int, batch: int, future_steps: int, generator: Any) -> dict[str, Any]:
    """A random batch of the loop's items: uint8 rasters, states, futures, on-road labels."""
    import torch

    from bench.inputs.raster import get_raster_config

    raster = get_raster_config(config.raster)
    return {
        "image": torch.randint(
            0, 256, (batch, 3, raster.height_px, raster.width_px), dtype=torch.uint8, generator=generator
        ),
        "state": torch.randn(batch, 3, generator=generator),
        "future": torch.randn(batch, future_steps, 2, generator=generator) * 10,
        "future_valid": torch.ones(batch, future_steps, dtype=torch.bool),
        "onroad": (torch.rand(batch, set_size, generator=generator) > 0.5).float(),
        "index": torch.arange(batch),
    }


def _train_step(
    trunk: Any, head: Any, optimizer: Any, scaler: Any, batch: dict[str, Any], device: Any, precision: Precision
) -> None:
    """One training step as the loop takes it: forward under autocast, fp32 loss, scaled backward."""
    from bench.training.device import autocast

    trunk.train()
    with autocast(device, precision):
        outputs = trunk(batch["image"], batch["state"])
    loss, _ = head.loss(outputs.float(), batch)
    optimizer.zero_grad(set_to_none=True)
    scaler.scale(loss).backward()
    scaler.step(optimizer)
    scaler.update()


def _forward(trunk: Any, batch: dict[str, Any], device: Any, precision: Precision) -> None:
    """One evaluation forward pass, without gradients."""
    import torch

    from bench.training.device import autocast

    trunk.eval()
    with torch.no_grad(), autocast(device, precision):
        trunk(batch["image"], batch["state"])


def measure_model(
    config: Any,
    device: Any,
    precisions: Sequence[Precision],
    *,
    set_size: int,
    steps: int,
    warmup: int,
    eval_batch: int,
) -> dict[str, Any]:
    """Training-step seconds and evaluation samples/s of `config`'s model on `device`, per precision."""
    import torch

    from bench.core.protocols import ARGOVERSE1
    from bench.inputs.trajsets import TrajectorySet
    from bench.training.device import configure_training, prepare_model
    from bench.training.model import build_model
    from methods.data import model_batch

    generator = torch.Generator().manual_seed(0)
    future_steps = ARGOVERSE1.future_steps
    trajectories = torch.randn(set_size, future_steps, 2, generator=generator).cumsum(1).numpy()
    trajectory_set = TrajectorySet(
        trajectories,
        epsilon_m=2.0,
        method="greedy",
        dataset="argoverse1",
        protocol=ARGOVERSE1.name,
        hz=ARGOVERSE1.hz,
        future_steps=future_steps,
        source_samples=set_size,
        extra={"note": "random trajectories of the paper's set size: the step time, not the set, is measured"},
    )
    configure_training(device)
    out: dict[str, Any] = {"train_step_s": {}, "train_samples_per_s": {}, "eval_samples_per_s": {}}
    for precision in precisions:
        head, trunk = build_model(config, trajectory_set, future_steps, device, pretrained=False)
        trunk = prepare_model(trunk, device)
        optimizer = torch.optim.SGD(trunk.parameters(), lr=config.lr, momentum=config.momentum)
        scaler = torch.amp.GradScaler(device.type, enabled=precision == "fp16" and device.type == "cuda")
        train = model_batch(_batch(config, set_size, config.batch_size, future_steps, generator), device)

        step = functools.partial(_train_step, trunk, head, optimizer, scaler, train, device, precision)
        seconds = _timed(step, device, warmup, steps)
        out["train_step_s"][precision] = round(seconds, 5)
        out["train_samples_per_s"][precision] = round(config.batch_size / seconds, 2)
        evaluation = model_batch(_batch(config, set_size, eval_batch, future_steps, generator), device)
        forward = functools.partial(_forward, trunk, evaluation, device, precision)
        out["eval_samples_per_s"][precision] = round(eval_batch / _timed(forward, device, warmup, steps), 2)
    return out


def measure_streamed(config: Any, dataroot: str | None, steps: int) -> dict[str, Any]:
    """The streamed-input DataLoader's rate (`bench.training.pipeline_check`), samples/s."""
    from bench.datasets import open_dataset
    from bench.inputs.trajsets import build_trajectory_set
    from bench.training.pipeline_check import run_pipeline, streamed_dataset

    config = replace(config, inputs="streamed")
    adapter = open_dataset(config.dataset, dataroot, config.train_split or "train")
    trajectory_set = build_trajectory_set(
        adapter.samples(), adapter.protocol, dataset=adapter.name, **config.set_build_options()
    )
    dataset = streamed_dataset(config, adapter, trajectory_set)
    batch = min(config.batch_size, len(dataset))
    result = run_pipeline(dataset, batch_size=batch, workers=config.workers, seed=0, steps=steps)
    return {
        "streamed_samples_per_s": result["samples_per_s"],
        "streamed_split": f"{adapter.name} {adapter.split} ({'embedded' if dataroot is None else 'real'})",
        "streamed_workers": config.workers,
    }


def run_check(
    *,
    device_name: str = "auto",
    precisions: Sequence[Precision] = ("fp32", "bf16"),
    steps: int = 20,
    warmup: int = 3,
    eval_batch: int = 64,
    streamed_steps: int = 20,
    dataroot: str | None = None,
    config_name: str = CONFIG,
    overrides: dict[str, Any] | None = None,
    set_size: int = PAPER_SET_SIZE,
) -> dict[str, Any]:
    """Every figure of the check (see the module docstring), as one JSON-ready record."""
    import torch

    from bench.training.configs import load_config
    from bench.training.device import resolve_device

    device = resolve_device(device_name)
    config = load_config(config_name, backbone_weights="none", **(overrides or {}))
    record: dict[str, Any] = {
        "format": RECORD_FORMAT,
        "gpu": torch.cuda.get_device_name(device) if device.type == "cuda" else None,
        "device": str(device),
        "cpu": platform.processor() or platform.machine(),
        "torch": torch.__version__,
        "cuda": torch.version.cuda,
        "config": config.name,
        "backbone": config.backbone,
        "raster": config.raster,
        "batch": config.batch_size,
        "set_size": set_size,
        "steps": steps,
        "date": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    record.update(
        measure_model(config, device, precisions, set_size=set_size, steps=steps, warmup=warmup, eval_batch=eval_batch)
    )
    if streamed_steps > 0:
        record.update(measure_streamed(config, dataroot, streamed_steps))
    return record


def main(argv: Sequence[str] | None = None) -> int:
    """The command line (see the module docstring)."""
    p = argparse.ArgumentParser(prog="python -m bench.gpu_check", description=__doc__.split("\n\n")[0])
    p.add_argument("--device", default="auto", help="auto (default), cpu, cuda or cuda:N")
    p.add_argument(
        "--precisions", default="fp32,bf16", help=f"comma-separated, of {', '.join(PRECISIONS)} (default fp32,bf16)"
    )
    p.add_argument("--steps", type=int, default=20, help="timed training steps and forward passes (default 20)")
    p.add_argument("--warmup", type=int, default=3, help="untimed steps first (default 3; cuDNN autotunes here)")
    p.add_argument("--eval-batch", type=int, default=64, help="samples per evaluation forward pass (default 64)")
    p.add_argument("--streamed-steps", type=int, default=20, help="DataLoader batches to time (0: skip; default 20)")
    p.add_argument("--dataroot", default=None, help="Argoverse 1.1 root for the streamed rate (default: embedded)")
    p.add_argument("--config", default=CONFIG, help=f"the training config timed (default {CONFIG})")
    p.add_argument(
        "--out", type=Path, default=None, help="record the JSON here (default $TRAJSET_BENCH_CACHE/gpu_check.json)"
    )
    args = p.parse_args(argv)
    try:
        precisions = [x.strip() for x in args.precisions.split(",") if x.strip()]
        bad = [x for x in precisions if x not in PRECISIONS]
        if bad or not precisions:
            raise BenchError(f"--precisions takes {', '.join(PRECISIONS)}, got {args.precisions!r}")
        if min(args.steps, args.eval_batch) < 1 or min(args.warmup, args.streamed_steps) < 0:
            raise BenchError("--steps and --eval-batch must be >= 1, --warmup and --streamed-steps >= 0")
        record = run_check(
            device_name=args.device,
            precisions=precisions,
            steps=args.steps,
            warmup=args.warmup,
            eval_batch=args.eval_batch,
            streamed_steps=args.streamed_steps,
            dataroot=args.dataroot,
            config_name=args.config,
        )
        out = args.out or gpu_check_record()
        text = dumps_strict(record, indent=1) + "\n"
        write_text_atomic(out, text)
    except BenchError as exc:
        print(f"gpu_check: error: {exc.one_line()}", file=sys.stderr)
        return 2
    sys.stdout.write(text)
    print(f"gpu_check: recorded in {out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
