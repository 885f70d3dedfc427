"""MTP (Cui et al.) as nuscenes-devkit defines it: M modes of N 2-D points and M mode
logits from the shared trunk; its loss matches modes by final-point angle, then mean L2."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated, Literal

import torch

from methods.config import AT_LEAST_ONE, NON_NEGATIVE, Bounds, TrainConfig
from methods.head import Head
from methods.losses import mtp_loss


@dataclass(frozen=True)
class MTPConfig(TrainConfig):
    """MTP's run: `mtp_modes` regressed modes, matched to the ground truth by the angle of
    their final points when within `mtp_angle_threshold_deg` degrees (the devkit's rule),
    and a smooth-L1 regression weighed by `regression_weight` against the mode CE. No
    trajectory set, so no off-road loss."""

    method: Literal["mtp"] = "mtp"
    mtp_modes: Annotated[int, AT_LEAST_ONE] = 1
    mtp_angle_threshold_deg: Annotated[float, Bounds(0.0, 180.0)] = 5.0
    regression_weight: Annotated[float, NON_NEGATIVE] = 1.0


class MTPHead(Head):
    """M (2N) + M outputs: the modes' points (agent frame, metres), then M logits."""

    name = "mtp"
    config_class = MTPConfig
    config: MTPConfig
    needs_set = False

    @property
    def output_dim(self) -> int:
        """M (2T + 1): T agent-frame points (x, y, metres) per mode, then one logit per mode."""
        return self.config.mtp_modes * (2 * self.future_steps + 1)

    def split(self, outputs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(logits (B, M), trajectories (B, M, T, 2)) in the devkit's layout."""
        m = self.config.mtp_modes
        return outputs[:, -m:], outputs[:, :-m].reshape(outputs.shape[0], m, self.future_steps, 2)

    def loss(
        self, outputs: torch.Tensor, batch: dict[str, torch.Tensor], generator: torch.Generator | None = None
    ) -> tuple[torch.Tensor, dict[str, float]]:
        """nuscenes-devkit's MTP loss: CE on the mode matched by final-point angle (random when none is
        within `mtp_angle_threshold_deg`) + `regression_weight` x its SmoothL1; parts `ce`, `smooth_l1`."""
        logits, trajectories = self.split(outputs)
        total, ce, reg = mtp_loss(
            logits,
            trajectories,
            batch["future"],
            angle_threshold_deg=self.config.mtp_angle_threshold_deg,
            regression_weight=self.config.regression_weight,
            generator=generator,
        )
        return total, {"ce": float(ce.detach()), "smooth_l1": float(reg.detach())}

    def decode(self, outputs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The M modes as (B, M, T, 2) agent-frame metres, with the softmax of their logits."""
        logits, trajectories = self.split(outputs)
        return trajectories, torch.softmax(logits, dim=1)
