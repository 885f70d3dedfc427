"""The contract of a learned method's head: what the trunk outputs, its loss, and how raw
outputs become ranked trajectories. The training harness (`bench.training`), `eval --run`
and a run used as a method (`bench.training.trained`) use only this."""

from __future__ import annotations

import abc
from typing import Any, ClassVar, Final

import torch

from methods.config import TrainConfig


class Head(abc.ABC):
    """A learned method: output size, loss and decoding for one trajectory set / config.

    Args:
        config: the run's config.
        trajectory_set: (K, T, 2) agent-frame set (None for MTP), metres.
        future_steps: T.
    """

    name: ClassVar[str]
    needs_set: ClassVar[bool] = True
    # the method's frozen config class, on `methods.config.TrainConfig` (its one home)
    config_class: ClassVar[type[TrainConfig]]

    def __init__(self, config: TrainConfig, trajectory_set: torch.Tensor | None, future_steps: int) -> None:
        if self.needs_set and trajectory_set is None:
            raise ValueError(f"{self.name} needs a trajectory set")
        self.config = config
        self.trajectory_set = trajectory_set
        self.future_steps = future_steps

    @property
    @abc.abstractmethod
    def output_dim(self) -> int:
        """Raw outputs per sample."""

    @abc.abstractmethod
    def loss(
        self, outputs: torch.Tensor, batch: dict[str, torch.Tensor], generator: torch.Generator | None = None
    ) -> tuple[torch.Tensor, dict[str, float]]:
        """(loss to minimise, its named parts as floats) on a batch."""

    @abc.abstractmethod
    def decode(self, outputs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """((B, K, T, 2) agent-frame trajectories, (B, K) probabilities summing to 1)."""

    def diagnostics(self, outputs: torch.Tensor) -> dict[str, Any]:
        """Named (B,) per-sample extras for evaluation (MultiPath: residual norms, metres),
        which `bench.core.scoring.Scorer` averages over the split beside the metrics."""
        return {}


TOP_MODES: Final = 10  # metrics and DAC only look at the 10 most likely modes


def decode_top_modes(
    head: Head, outputs: torch.Tensor, k: int = TOP_MODES
) -> tuple[torch.Tensor, torch.Tensor, dict[str, Any]]:
    """The `k` most likely modes of `head.decode(outputs)`, most likely first (a stable
    sort): ((B, k, T, 2) agent-frame trajectories, (B, k) their probabilities, the head's
    diagnostics). Training's evaluation and a run used as a method both decode this way."""
    traj, probs = head.decode(outputs)
    top = torch.argsort(-probs, dim=1, stable=True)[:, : min(k, probs.shape[1])]
    rows = torch.arange(probs.shape[0], device=probs.device)[:, None]
    return traj[rows, top], probs[rows, top], head.diagnostics(outputs)
