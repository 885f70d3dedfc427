"""Losses and label assignment, vectorised over the batch (no per-sample loops).

Shapes: B samples, K set trajectories / anchors / modes, T future points, agent frame,
metres. Definitions follow the paper and SPEC 4; nuscenes-devkit's `ConstantLatticeLoss`
and `MTPLoss` (per-sample loops) are the cross-check references in the tests.
"""

from __future__ import annotations

import math

import torch
from torch.nn import functional as F


def set_distances(trajectories: torch.Tensor, ground_truth: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(B, K) mean m_k and max M_k pointwise L2 between (K, T, 2) or (B, K, T, 2)
    trajectories and (B, T, 2) ground truth."""
    diff = trajectories - ground_truth[:, None]
    d = torch.sqrt((diff * diff).sum(-1))
    return d.mean(-1), d.amax(-1)


def closest_index(trajectories: torch.Tensor, ground_truth: torch.Tensor) -> torch.Tensor:
    """(B,) k* = argmin_k m_k (the first on ties), CoverNet's positive / MultiPath's anchor."""
    mean, _ = set_distances(trajectories, ground_truth)
    return mean.argmin(dim=1)


def covernet_ce(logits: torch.Tensor, trajectory_set: torch.Tensor, ground_truth: torch.Tensor) -> torch.Tensor:
    """Cross-entropy against the closest set member by mean L2, batch mean."""
    return F.cross_entropy(logits, closest_index(trajectory_set, ground_truth))


def weighted_ce(logits: torch.Tensor, weights: torch.Tensor) -> torch.Tensor:
    """H = -sum_k w_k log softmax(x)_k, batch mean; `weights` (B, K) rows sum to 1."""
    return -(weights * F.log_softmax(logits, dim=1)).sum(1).mean()


def wce_weights(mean_l2: torch.Tensor, max_l2: torch.Tensor, *, variant: str, tau_m: float,
                delta0_m: float = 0.01) -> torch.Tensor:
    """(B, K) weights of the paper's weighted CE: w_k ~ 1 / max(d_k, delta0) on
    K_close = {k : d_k <= tau}, 0 elsewhere, normalised; d = M (`max`) or m (`mean`).
    An empty K_close falls back to one-hot on k* = argmin m (SPEC 4)."""
    if variant not in ("max", "mean"):
        raise ValueError(f"WCE variant must be 'max' or 'mean', got {variant!r}")
    d = max_l2 if variant == "max" else mean_l2
    close = d <= tau_m
    raw = torch.where(close, 1.0 / d.clamp_min(delta0_m), torch.zeros_like(d))
    onehot = F.one_hot(mean_l2.argmin(1), d.shape[1]).to(d.dtype)
    empty = ~close.any(1, keepdim=True)
    w = torch.where(empty, onehot, raw)
    return w / w.sum(1, keepdim=True)


def avoid_nearby_weights(mean_l2: torch.Tensor, max_l2: torch.Tensor, *, radius_m: float = 2.0,
                         normalize: bool = True) -> torch.Tensor:
    """(B, K) "Avoid Nearby" weights: 1 for k*, 0 for the others within `radius_m` (by M_k),
    1/|K| for the rest; normalised to sum 1 unless `normalize` is False."""
    k = mean_l2.shape[1]
    best = mean_l2.argmin(1)
    w = torch.where(max_l2 <= radius_m, torch.zeros_like(max_l2), torch.full_like(max_l2, 1.0 / k))
    w = w.scatter(1, best[:, None], 1.0)
    return w / w.sum(1, keepdim=True) if normalize else w


def offroad_bce(logits: torch.Tensor, onroad: torch.Tensor, reduction: str = "sum") -> torch.Tensor:
    """Omega = sum over k of BCE(sigmoid(x_k), r_k) on the classification logits, batch mean
    (`mean` over k instead is an ablation, SPEC 8.3)."""
    per = F.binary_cross_entropy_with_logits(logits, onroad, reduction="none")
    if reduction == "sum":
        return per.sum(1).mean()
    if reduction == "mean":
        return per.mean()
    raise ValueError(f"off-road reduction must be 'sum' or 'mean', got {reduction!r}")


def multipath_loss(logits: torch.Tensor, residuals: torch.Tensor, anchors: torch.Tensor, ground_truth: torch.Tensor,
                   *, regression_weight: float = 1.0) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(total, CE, SmoothL1): CE on k* = argmin_k m(anchor_k) plus SmoothL1 (beta 1, mean) of
    anchor_k* + residual_k* against the ground truth. `residuals` (B, K, T, 2)."""
    best = closest_index(anchors, ground_truth)
    ce = F.cross_entropy(logits, best)
    rows = torch.arange(logits.shape[0], device=logits.device)
    predicted = anchors[best] + residuals[rows, best]
    reg = F.smooth_l1_loss(predicted, ground_truth)
    return ce + regression_weight * reg, ce, reg


def mtp_best_mode(trajectories: torch.Tensor, ground_truth: torch.Tensor, angle_threshold_deg: float,
                  generator: torch.Generator | None = None) -> torch.Tensor:
    """(B,) nuscenes-devkit's MTP matching: among modes whose final point is within
    `angle_threshold_deg` of the ground truth's final point (as vectors from the agent),
    the lowest mean L2; a uniformly random mode when none is."""
    last, gt_last = trajectories[:, :, -1], ground_truth[:, None, -1]
    dot = (last * gt_last).sum(-1)
    norms = last.norm(dim=-1) * gt_last.norm(dim=-1)
    cos = (dot / norms.clamp_min(1e-30)).clamp(-1.0, 1.0)
    angle = torch.rad2deg(torch.acos(cos))
    angle = torch.where(torch.isclose(norms, torch.zeros_like(norms), atol=1e-9), torch.zeros_like(angle), angle)
    ok = angle <= angle_threshold_deg
    mean_l2 = (trajectories - ground_truth[:, None]).norm(dim=-1).mean(-1)
    best = torch.where(ok, mean_l2, torch.full_like(mean_l2, math.inf)).argmin(1)
    random_mode = torch.randint(0, trajectories.shape[1], (trajectories.shape[0],), generator=generator,
                                device=trajectories.device)
    return torch.where(ok.any(1), best, random_mode)


def mtp_loss(logits: torch.Tensor, trajectories: torch.Tensor, ground_truth: torch.Tensor, *,
             angle_threshold_deg: float = 5.0, regression_weight: float = 1.0,
             generator: torch.Generator | None = None) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(total, CE, SmoothL1) of MTP: CE on the matched mode + SmoothL1 (mean per sample,
    then batch mean) of that mode against the ground truth. `trajectories` (B, M, T, 2)."""
    best = mtp_best_mode(trajectories.detach(), ground_truth, angle_threshold_deg, generator)
    rows = torch.arange(logits.shape[0], device=logits.device)
    reg = F.smooth_l1_loss(trajectories[rows, best], ground_truth)
    ce = F.cross_entropy(logits, best)
    return ce + regression_weight * reg, ce, reg
