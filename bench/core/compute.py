"""Where and at which precision learned models run: the `--device` and `--precision` options
of `train`, `eval`, `table` and `compare`, as plain data (no torch here, so the CLI checks
them before it loads anything); `bench.training.device` turns them into torch devices and
autocast contexts."""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Final, Literal, get_args

Precision = Literal["fp32", "bf16", "fp16"]
PRECISIONS: Final = get_args(Precision)
# `auto` (a GPU when there is one, else the CPU), `cpu`, `cuda` (this rank's GPU) or `cuda:N`
DEVICE_PATTERN: Final = re.compile(r"auto|cpu|cuda(:\d+)?")
# Learned-run inference batch (samples per forward pass): large enough to fill a GPU at the
# paper geometry (ResNet-50 on 400 x 400 rasters), small enough for the CPU profiles' memory.
INFERENCE_BATCH: Final = 64


@dataclass(frozen=True)
class Compute:
    """Where learned models run.

    Attributes:
        device: `auto`, `cpu`, `cuda` or `cuda:N`.
        precision: the autocast dtype of forward passes: `fp32` (none, the bit-reproducible
            default), `bf16` or `fp16` (mixed precision; fp16 training scales the loss).
        batch_size: samples per inference forward pass.
    """

    device: str = "auto"
    precision: Precision = "fp32"
    batch_size: int = INFERENCE_BATCH

    def __post_init__(self) -> None:
        if not DEVICE_PATTERN.fullmatch(self.device):
            raise ValueError(f"device must be auto, cpu, cuda or cuda:N, got {self.device!r}")
        if self.precision not in PRECISIONS:
            raise ValueError(f"precision must be one of {', '.join(PRECISIONS)}, got {self.precision!r}")
        if self.batch_size < 1:
            raise ValueError(f"batch_size must be >= 1, got {self.batch_size}")


DEFAULT_COMPUTE: Final = Compute()  # a GPU when there is one, else the CPU; fp32
