"""A learned method added the way a researcher adds one: this module plus one registry line.

Soft-label CoverNet: the same classifier over a fixed trajectory set as CoverNet, trained
towards a soft target instead of the one closest member: softmax(-m_k / temperature_m) over
the members' mean pointwise distances m_k (metres, agent frame) to the ground truth. It
exists to show the path (README, "Adding a method"); it is not a method of the paper.

Register it with one line in `bench.core.registry.LEARNED`:

    "soft_cover": "examples.soft_cover:SoftCoverHead",
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated, Literal

import torch

from methods.config import POSITIVE, SetMethodConfig
from methods.head import Head
from methods.losses import set_distances


@dataclass(frozen=True)
class SoftCoverConfig(SetMethodConfig):
    """Soft-label CoverNet's run: the set (`SetMethodConfig`) and the target's temperature,
    metres."""

    method: Literal["soft_cover"] = "soft_cover"
    temperature_m: Annotated[float, POSITIVE] = 1.0


class SoftCoverHead(Head):
    """|K| logits over the set; loss: cross-entropy against softmax(-m_k / temperature_m)."""

    name = "soft_cover"
    config_class = SoftCoverConfig
    config: SoftCoverConfig

    @property
    def output_dim(self) -> int:
        """One logit per set member."""
        assert self.trajectory_set is not None
        return int(self.trajectory_set.shape[0])

    def loss(
        self, outputs: torch.Tensor, batch: dict[str, torch.Tensor], generator: torch.Generator | None = None
    ) -> tuple[torch.Tensor, dict[str, float]]:
        """Soft-target cross-entropy (part `ce`), averaged over the batch."""
        assert self.trajectory_set is not None
        mean_l2, _ = set_distances(self.trajectory_set, batch["future"])
        target = torch.softmax(-mean_l2 / self.config.temperature_m, dim=1)
        ce = -(target * torch.log_softmax(outputs, dim=1)).sum(1).mean()
        return ce, {"ce": float(ce.detach())}

    def decode(self, outputs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The set's (B, K, T, 2) agent-frame trajectories with their softmax probabilities."""
        assert self.trajectory_set is not None
        return self.trajectory_set.expand(outputs.shape[0], -1, -1, -1), torch.softmax(outputs, dim=1)
