"""MultiPath with trajectory-set anchors: per anchor a logit and N 2-D residuals;
predictions are anchors + residuals ranked by softmax probability."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated, Any, Literal

import torch

from methods.config import AT_LEAST_ONE, NON_NEGATIVE, POSITIVE, SetMethodConfig
from methods.head import Head
from methods.losses import multipath_loss, offroad_bce


@dataclass(frozen=True)
class MultiPathConfig(SetMethodConfig):
    """MultiPath's run: its anchors are a trajectory set (`SetMethodConfig`; default the
    first 16 picks of the greedy cover, not an epsilon cover), and its loss weighs the
    anchor residuals' smooth-L1 regression by `regression_weight` against the anchor CE.
    The off-road loss, when `offroad_lambda` > 0, scores the anchor logits as CoverNet's."""

    method: Literal["multipath"] = "multipath"
    set_epsilon_m: Annotated[float | None, POSITIVE] = None
    set_size: Annotated[int | None, AT_LEAST_ONE] = 16
    regression_weight: Annotated[float, NON_NEGATIVE] = 1.0


class MultiPathHead(Head):
    """|K| (2N + 1) outputs: |K| logits, then |K| x N x 2 residuals (agent frame, metres)."""

    name = "multipath"
    config_class = MultiPathConfig
    config: MultiPathConfig

    @property
    def output_dim(self) -> int:
        """|K| (2T + 1): one logit and T agent-frame residuals (x, y, metres) per anchor."""
        assert self.trajectory_set is not None
        return int(self.trajectory_set.shape[0]) * (2 * self.future_steps + 1)

    def split(self, outputs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(logits (B, K), residuals (B, K, T, 2))."""
        assert self.trajectory_set is not None
        k = self.trajectory_set.shape[0]
        return outputs[:, :k], outputs[:, k:].reshape(outputs.shape[0], k, self.future_steps, 2)

    def loss(
        self, outputs: torch.Tensor, batch: dict[str, torch.Tensor], generator: torch.Generator | None = None
    ) -> tuple[torch.Tensor, dict[str, float]]:
        """CE on the anchor closest to the agent-frame future (mean L2) + `regression_weight` x the SmoothL1
        of that anchor plus its residuals; parts `ce`, `smooth_l1`."""
        assert self.trajectory_set is not None
        logits, residuals = self.split(outputs)
        total, ce, reg = multipath_loss(
            logits, residuals, self.trajectory_set, batch["future"], regression_weight=self.config.regression_weight
        )
        parts = {"ce": float(ce.detach()), "smooth_l1": float(reg.detach())}
        if self.config.offroad_lambda > 0:
            omega = offroad_bce(logits, batch["onroad"], self.config.offroad_reduction)
            total = total + self.config.offroad_lambda * omega
            parts["offroad"] = float(omega.detach())
        return total, parts

    def decode(self, outputs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Anchors plus residuals as (B, K, T, 2) agent-frame metres, with the softmax of the logits; unranked."""
        assert self.trajectory_set is not None
        logits, residuals = self.split(outputs)
        return self.trajectory_set[None] + residuals, torch.softmax(logits, dim=1)

    def diagnostics(self, outputs: torch.Tensor) -> dict[str, Any]:
        """Per sample: l1 = mean |residual| over modes, points and coordinates; linf = the
        largest |residual| (SPEC 6, the paper's residuals figure)."""
        _, residuals = self.split(outputs)
        a = residuals.abs().flatten(1)
        return {"residual_l1": a.mean(1), "residual_linf": a.amax(1)}
