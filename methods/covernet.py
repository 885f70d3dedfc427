"""CoverNet: classification over a fixed trajectory set, with the paper's off-road loss
and weighted cross-entropy variants. Predictions are the set ranked by softmax probability."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated, Final, Literal, get_args

import torch

from methods.config import POSITIVE, SetMethodConfig
from methods.head import Head
from methods.losses import (
    avoid_nearby_weights,
    covernet_ce,
    offroad_bce,
    set_distances,
    wce_weights,
    weighted_ce,
)

CeWeighting = Literal["none", "wce_max", "wce_mean", "avoid_nearby"]
CE_WEIGHTINGS: Final = get_args(CeWeighting)


@dataclass(frozen=True)
class CoverNetConfig(SetMethodConfig):
    """CoverNet's run: the set (`SetMethodConfig`, default the greedy 2 m cover) and its
    cross-entropy.

    Attributes:
        ce_weighting: `none` (CoverNet's hard CE on the closest member), `wce_max` / `wce_mean`
            (the paper's weighted CE over members within `wce_tau_m` metres of the ground truth
            by max / mean point distance, with `wce_delta0_m` the distance floor) or
            `avoid_nearby` (members within `avoid_radius_m` metres are not penalised;
            `avoid_normalize` renormalises the rest).
    """

    method: Literal["covernet"] = "covernet"
    ce_weighting: CeWeighting = "none"
    wce_tau_m: Annotated[float, POSITIVE] = 1000.0
    wce_delta0_m: Annotated[float, POSITIVE] = 0.01
    avoid_radius_m: Annotated[float, POSITIVE] = 2.0
    avoid_normalize: bool = True


class CoverNetHead(Head):
    """|K| logits; L = CE (or a weighted CE) + lambda * Omega."""

    name = "covernet"
    config_class = CoverNetConfig
    config: CoverNetConfig

    @property
    def output_dim(self) -> int:
        """|K|: one logit per member of the trajectory set."""
        assert self.trajectory_set is not None
        return int(self.trajectory_set.shape[0])

    def classification_loss(self, logits: torch.Tensor, future: torch.Tensor) -> torch.Tensor:
        """The configured CE variant (`none` = CoverNet's hard CE)."""
        c = self.config
        assert self.trajectory_set is not None
        if c.ce_weighting == "none":
            return covernet_ce(logits, self.trajectory_set, future)
        mean_l2, max_l2 = set_distances(self.trajectory_set, future)
        if c.ce_weighting == "avoid_nearby":
            w = avoid_nearby_weights(mean_l2, max_l2, radius_m=c.avoid_radius_m, normalize=c.avoid_normalize)
        else:
            w = wce_weights(
                mean_l2, max_l2, variant=c.ce_weighting.removeprefix("wce_"), tau_m=c.wce_tau_m, delta0_m=c.wce_delta0_m
            )
        return weighted_ce(logits, w)

    def loss(
        self, outputs: torch.Tensor, batch: dict[str, torch.Tensor], generator: torch.Generator | None = None
    ) -> tuple[torch.Tensor, dict[str, float]]:
        """The configured CE against the agent-frame future, plus `offroad_lambda` x the off-road BCE
        against `batch["onroad"]` when lambda > 0; parts `ce` (and `offroad`)."""
        ce = self.classification_loss(outputs, batch["future"])
        parts = {"ce": float(ce.detach())}
        total = ce
        if self.config.offroad_lambda > 0:
            omega = offroad_bce(outputs, batch["onroad"], self.config.offroad_reduction)
            total = ce + self.config.offroad_lambda * omega
            parts["offroad"] = float(omega.detach())
        return total, parts

    def decode(self, outputs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The fixed set (agent frame, metres) for every sample, with the softmax of the logits; unranked."""
        assert self.trajectory_set is not None
        probs = torch.softmax(outputs, dim=1)
        return self.trajectory_set.expand(outputs.shape[0], -1, -1, -1), probs
