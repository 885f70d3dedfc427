"""This process's place in a torchrun job: rank, world size, and who prints (its device is
`bench.training.device`).

Without torchrun (no `WORLD_SIZE`, or 1) the job is one process, rank 0, and every call
here is a no-op; under torchrun every rank joins one process group (nccl on GPUs, gloo on
CPU), and rank 0 alone writes files and prints.
"""

from __future__ import annotations

import os
import sys
from dataclasses import dataclass

import torch
import torch.distributed as dist


@dataclass(frozen=True)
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


def init_distributed(device: str = "auto") -> Distributed:
    """Join the torchrun job described by the environment, if any: over nccl when this rank
    runs on a GPU (`device` is not `cpu` and CUDA is available), else over gloo."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        return Distributed()
    if not dist.is_initialized():
        on_gpu = device != "cpu" and torch.cuda.is_available()
        dist.init_process_group(backend="nccl" if on_gpu else "gloo")
    return Distributed(rank=dist.get_rank(), world=dist.get_world_size())


def log_main(msg: str, ddp: Distributed) -> None:
    """Print `msg` to stderr on rank 0."""
    if ddp.main:
        print(msg, file=sys.stderr, flush=True)


def log_status(msg: str, ddp: Distributed) -> None:
    """A preparation step (set building, caching), shown on a terminal like the progress
    bars; a redirected stderr then holds nothing but the one error line if a step fails."""
    if sys.stderr.isatty():
        log_main(msg, ddp)
