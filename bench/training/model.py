"""The model of a config: a learned method's head (`methods.head.Head`) on the shared trunk."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from bench.core.registry import get_learned
from bench.inputs.trajsets import TrajectorySet
from bench.training.device import prepare_model
from methods.config import TrainConfig
from methods.trunk import Trunk, trunk_config


def build_model(
    config: TrainConfig,
    ts: TrajectorySet | None,
    future_steps: int,
    device: torch.device | None = None,
    *,
    pretrained: bool = True,
) -> tuple[Any, Trunk]:
    """(head, trunk) with the trunk seeded from the config, on `device` (default CPU);
    `ts` is the run's agent-frame trajectory set (metres; None for MTP), `future_steps` the
    protocol's T; `pretrained=False` skips the backbone weights file (weights that are
    loaded next)."""
    device = device or torch.device("cpu")
    set_tensor = None if ts is None else torch.tensor(np.array(ts.trajectories), dtype=torch.float32, device=device)
    head = get_learned(config.method)(config, set_tensor, future_steps)
    trunk = Trunk(trunk_config(config, pretrained=pretrained), head.output_dim)  # seeded with config.seed
    return head, trunk.to(device)


def describe_model(config: TrainConfig, head: Any) -> str:
    """The model a config builds, for messages about weights that do not fit it."""
    return (
        f"config {config.name!r} ({config.method}, backbone {config.backbone}, hidden {config.hidden}, "
        f"{head.output_dim} outputs)"
    )


def place_model(head: Any, trunk: Trunk, device: torch.device) -> Trunk:
    """The trunk on `device` for inference (eval mode; channels_last on a GPU) and the head's
    trajectory set moved beside it; returns the trunk."""
    if getattr(head, "trajectory_set", None) is not None:
        head.trajectory_set = head.trajectory_set.to(device)
    return prepare_model(trunk, device).eval()
