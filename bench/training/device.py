"""`bench.core.compute.Compute` on torch: the device a process runs on, its autocast
context, and the GPU practice of training and inference (pinned memory with non-blocking
copies, channels_last, cudnn.benchmark for training on a GPU).

The CPU path stays bit-reproducible: fp32, no cudnn autotuning, deterministic kernels.
"""

from __future__ import annotations

import contextlib
import os
from typing import TypeVar

import torch

from bench.core.compute import Precision
from bench.core.errors import BenchError

ModuleT = TypeVar("ModuleT", bound=torch.nn.Module)

AUTOCAST_DTYPES: dict[Precision, torch.dtype] = {"bf16": torch.bfloat16, "fp16": torch.float16}


def resolve_device(name: str = "auto") -> torch.device:
    """The torch device `name` names: `auto` is this rank's GPU (LOCAL_RANK under torchrun)
    when CUDA is available, else the CPU; `cuda` is this rank's GPU; `cuda:N` GPU N.

    Raises:
        BenchError: a GPU is asked for and CUDA is not available, or N is not a GPU here.
    """
    if name == "cpu" or (name == "auto" and not torch.cuda.is_available()):
        return torch.device("cpu")
    if not torch.cuda.is_available():
        raise BenchError(f"--device {name}: CUDA is not available here (torch {torch.__version__}); use --device cpu")
    index = int(name.partition(":")[2] or os.environ.get("LOCAL_RANK", "0"))
    if index >= torch.cuda.device_count():
        raise BenchError(f"--device {name}: this machine has {torch.cuda.device_count()} CUDA device(s)")
    torch.cuda.set_device(index)
    return torch.device("cuda", index)


def autocast(device: torch.device, precision: Precision) -> contextlib.AbstractContextManager[object]:
    """The mixed-precision context of forward passes under `precision` (none for fp32)."""
    if precision == "fp32":
        return contextlib.nullcontext()
    return torch.autocast(device_type=device.type, dtype=AUTOCAST_DTYPES[precision])


def prepare_model(model: ModuleT, device: torch.device) -> ModuleT:
    """`model` on `device` (moved in place, and returned), in channels_last memory format on
    a GPU (faster convolutions on tensor cores); the CPU keeps the default layout and its
    bit-exact kernels."""
    model.to(device)
    if device.type == "cuda":
        model.to(memory_format=torch.channels_last)
    return model


def configure_training(device: torch.device) -> None:
    """Deterministic kernels everywhere (a warning where a GPU kernel has none), and cuDNN
    autotuning on a GPU, where training is not bit-reproducible anyway."""
    os.environ.setdefault("CUBLAS_WORKSPACE_CONFIG", ":4096:8")  # cuBLAS needs it for deterministic kernels
    torch.use_deterministic_algorithms(True, warn_only=device.type != "cpu")
    torch.backends.cudnn.benchmark = device.type == "cuda"
