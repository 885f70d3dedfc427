"""The one implementation of the displacement and drivable-area metrics, vectorised.

All inputs are batched: B samples, K modes, T future frames, global or agent frame (the
same frame for predictions and ground truth), metres. Modes are ranked by probability with a
stable descending sort; a sample with fewer than k valid modes is scored on the modes it has,
as nuscenes-devkit does (so single-mode methods give the same value for every k).

Named flavours (README, "Metric definitions"):

- `paper` (default for every table): minADE_k = min over the top-k modes of their ADE;
  a sample misses when every top-k mode has max pointwise error > 2 m.
- `nuscenes_devkit`: as `paper`, but a mode misses at max pointwise error >= 2 m.
- `argoverse1`: the mode with the lowest FDE among the top-k is selected; minADE_k is *its*
  ADE, minFDE_k its FDE; a miss is minFDE_k > 2 m.
- `av2`: per-mode ADE and FDE minimised independently; a miss is minFDE_k > 2 m.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Final, Literal

import numpy as np

from bench.errors import UnknownNameError
from bench.typing import NDArrayBool, NDArrayFloat, NDArrayInt


@dataclass(frozen=True)
class MetricFlavour:
    """How minADE_k and MissRate_k are defined.

    Attributes:
        name: registry key.
        ade_rule: `min` (minimum ADE over top-k) or `of_min_fde` (ADE of the min-FDE mode).
        miss_rule: `max_gt` (all modes max error > d), `max_ge` (all modes max error >= d),
            `fde_gt` (minFDE > d).
        miss_threshold_m: d, metres.
    """

    name: str
    ade_rule: Literal["min", "of_min_fde"]
    miss_rule: Literal["max_gt", "max_ge", "fde_gt"]
    miss_threshold_m: float = 2.0


FLAVOURS: Final[dict[str, MetricFlavour]] = {
    f.name: f
    for f in (
        MetricFlavour("paper", "min", "max_gt"),
        MetricFlavour("nuscenes_devkit", "min", "max_ge"),
        MetricFlavour("argoverse1", "of_min_fde", "fde_gt"),
        MetricFlavour("av2", "min", "fde_gt"),
    )
}
DEFAULT_KS: Final = (1, 5, 10)


def get_flavour(name: str) -> MetricFlavour:
    """Look a metric flavour up by name; an unknown name lists the known ones."""
    try:
        return FLAVOURS[name]
    except KeyError:
        raise UnknownNameError(f"unknown metric flavour {name!r}; known: {', '.join(FLAVOURS)}") from None


def rank_modes(probabilities: NDArrayFloat, mode_valid: NDArrayBool | None = None) -> NDArrayInt:
    """(B, K) rank of each mode (0 = most likely), stable among ties; invalid modes last."""
    probs = np.where(mode_valid, probabilities, -np.inf) if mode_valid is not None else probabilities
    order = np.argsort(-probs, axis=1, kind="stable")
    ranks = np.empty_like(order)
    np.put_along_axis(ranks, order, np.arange(order.shape[1])[None, :].repeat(order.shape[0], 0), axis=1)
    return ranks.astype(np.int64)


@dataclass(frozen=True)
class ModeErrors:
    """Per-mode errors, metres: ade, fde, max_error are (B, K)."""

    ade: NDArrayFloat
    fde: NDArrayFloat
    max_error: NDArrayFloat


def mode_errors(
    trajectories: NDArrayFloat, ground_truth: NDArrayFloat, gt_valid: NDArrayBool | None = None
) -> ModeErrors:
    """Per-mode ADE, FDE and max pointwise error.

    Args:
        trajectories: (B, K, T, 2) predictions.
        ground_truth: (B, T, 2) ground truth.
        gt_valid: (B, T) observed ground-truth frames (default: all); ADE averages over them,
            FDE uses the last one.
    """
    pred = np.asarray(trajectories, dtype=np.float64)
    gt = np.asarray(ground_truth, dtype=np.float64)
    if pred.ndim != 4 or gt.ndim != 3 or pred.shape[0] != gt.shape[0] or pred.shape[2:] != gt.shape[1:]:
        raise ValueError(f"expected trajectories (B, K, T, 2) and ground truth (B, T, 2), got {pred.shape} and {gt.shape}")
    dist = np.linalg.norm(pred - gt[:, None], axis=-1)  # (B, K, T)
    if gt_valid is None:
        return ModeErrors(dist.mean(-1), dist[..., -1], dist.max(-1))
    valid = np.asarray(gt_valid, dtype=bool)
    count = np.maximum(valid.sum(-1), 1)[:, None]
    ade = np.where(valid[:, None], dist, 0.0).sum(-1) / count
    last = (valid.shape[1] - 1 - np.argmax(valid[:, ::-1], axis=1))[:, None, None]
    fde = np.take_along_axis(dist, np.broadcast_to(last, dist.shape[:2] + (1,)), axis=-1)[..., 0]
    max_error = np.where(valid[:, None], dist, -np.inf).max(-1)
    return ModeErrors(ade, fde, max_error)


def per_sample_metrics(
    errors: ModeErrors,
    probabilities: NDArrayFloat,
    k: int,
    flavour: MetricFlavour,
    mode_valid: NDArrayBool | None = None,
) -> dict[str, NDArrayFloat]:
    """(B,) minADE_k, minFDE_k and miss indicator for each sample."""
    ranks = rank_modes(probabilities, mode_valid)
    in_top = ranks < k
    if mode_valid is not None:
        in_top &= mode_valid
    fde = np.where(in_top, errors.fde, np.inf)
    min_fde = fde.min(1)
    if flavour.ade_rule == "min":
        min_ade = np.where(in_top, errors.ade, np.inf).min(1)
    else:
        best = np.argmin(fde, axis=1)[:, None]
        min_ade = np.take_along_axis(errors.ade, best, axis=1)[:, 0]
    d = flavour.miss_threshold_m
    if flavour.miss_rule == "fde_gt":
        miss = min_fde > d
    else:
        worst = np.where(in_top, errors.max_error, np.inf)
        miss = np.all(worst >= d, axis=1) if flavour.miss_rule == "max_ge" else np.all(worst > d, axis=1)
    return {"minADE": min_ade, "minFDE": min_fde, "miss": miss.astype(np.float64)}


def per_sample_displacement(
    trajectories: NDArrayFloat,
    probabilities: NDArrayFloat,
    ground_truth: NDArrayFloat,
    *,
    ks: Sequence[int] = DEFAULT_KS,
    flavour: str | MetricFlavour = "paper",
    gt_valid: NDArrayBool | None = None,
    mode_valid: NDArrayBool | None = None,
) -> dict[str, NDArrayFloat]:
    """(B,) `minADE_k`, `minFDE_k` and `MissRate_k_d` (0/1) per sample; see
    `displacement_metrics` for the arguments."""
    fl = get_flavour(flavour) if isinstance(flavour, str) else flavour
    errors = mode_errors(trajectories, ground_truth, gt_valid)
    d = fl.miss_threshold_m
    d_name = str(int(d)) if float(d).is_integer() else str(d)
    probs = np.asarray(probabilities, dtype=np.float64)
    out: dict[str, NDArrayFloat] = {}
    for k in ks:
        per = per_sample_metrics(errors, probs, k, fl, mode_valid)
        out[f"minADE_{k}"] = per["minADE"]
        out[f"minFDE_{k}"] = per["minFDE"]
        out[f"MissRate_{k}_{d_name}"] = per["miss"]
    return out


def displacement_metrics(
    trajectories: NDArrayFloat,
    probabilities: NDArrayFloat,
    ground_truth: NDArrayFloat,
    *,
    ks: Sequence[int] = DEFAULT_KS,
    flavour: str | MetricFlavour = "paper",
    gt_valid: NDArrayBool | None = None,
    mode_valid: NDArrayBool | None = None,
) -> dict[str, float]:
    """Mean minADE_k, minFDE_k and MissRate_{k,d} over the batch.

    Args:
        trajectories: (B, K, T, 2) predictions.
        probabilities: (B, K) mode probabilities (only their order matters).
        ground_truth: (B, T, 2).
        ks: the k values.
        flavour: a `MetricFlavour` or its name.
        gt_valid: (B, T) observed ground-truth frames.
        mode_valid: (B, K) which modes exist (for batches padded to a common K).

    Returns:
        `minADE_k`, `minFDE_k`, `MissRate_k_d` (d in whole metres when integral) per k, and
        `samples`.
    """
    per = per_sample_displacement(
        trajectories, probabilities, ground_truth, ks=ks, flavour=flavour, gt_valid=gt_valid, mode_valid=mode_valid
    )
    out = {name: float(values.mean()) for name, values in per.items()}
    out["samples"] = float(np.asarray(ground_truth).shape[0])
    return out


def per_sample_dac(
    offroad: NDArrayBool, probabilities: NDArrayFloat, k: int, mode_valid: NDArrayBool | None = None
) -> NDArrayFloat:
    """(B,) drivable-area compliance over the top-k modes: (n - n_offroad) / n with
    n = min(k, #modes) (Argoverse / the paper). `offroad` is (B, K)."""
    ranks = rank_modes(probabilities, mode_valid)
    in_top = ranks < k
    if mode_valid is not None:
        in_top &= mode_valid
    n = in_top.sum(1)
    on = (in_top & ~np.asarray(offroad, dtype=bool)).sum(1)
    return np.asarray(on / np.maximum(n, 1), dtype=np.float64)


def drivable_area_compliance(
    offroad: NDArrayBool, probabilities: NDArrayFloat, k: int, mode_valid: NDArrayBool | None = None
) -> float:
    """DAC over the top-k modes, `per_sample_dac` averaged over samples."""
    return float(np.mean(per_sample_dac(offroad, probabilities, k, mode_valid)))


def dac_by_rank(offroad: NDArrayBool, probabilities: NDArrayFloat, max_rank: int) -> NDArrayFloat:
    """(max_rank,) DAC of the i-th most likely mode, i = 1..max_rank (the paper's Fig. 6)."""
    ranks = rank_modes(probabilities)
    return np.array([1.0 - float(offroad[ranks == i].mean()) if (ranks == i).any() else np.nan for i in range(max_rank)])
