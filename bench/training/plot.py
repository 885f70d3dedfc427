"""A run's plots, written next to its metrics: the training loss per epoch and DAC by mode
rank (`plot_run`), for people who would rather look than read."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from bench.core.png import save_png

LOSS_KEYS = ("loss", "ce", "offroad", "smooth_l1")


def _finite(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def plot_run(run_dir: Path, metrics: dict[str, Any], log: list[dict[str, Any]]) -> list[Path]:
    """Write `plots/loss.png` (from the epoch records of log.jsonl, read and checked by
    `bench.training.read_training_log`; values that are missing or not finite are left out)
    and `plots/dac_by_rank_<split>.png` (when DAC was measured); returns the files written."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir = Path(run_dir) / "plots"
    written: list[Path] = []
    if log:
        fig, ax = plt.subplots(figsize=(5, 3.2))
        for key in sorted({k for r in log for k in r} & set(LOSS_KEYS)):
            points = [(r["epoch"] + 1, r[key]) for r in log if _finite(r.get(key))]
            ax.plot([e for e, _ in points], [v for _, v in points], marker="o", label=key)
        from matplotlib.ticker import MaxNLocator

        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.set_xlabel("epoch")
        ax.set_ylabel("training loss (epoch mean)")
        ax.set_title(f"{metrics['config']} ({metrics['method']}, {metrics['dataset']})", fontsize=9)
        ax.legend(fontsize=8)
        written.append(save_png(fig, out_dir / "loss.png"))
    if "DAC_by_rank" in metrics:
        fig, ax = plt.subplots(figsize=(5, 3.2))
        ranks = list(range(1, len(metrics["DAC_by_rank"]) + 1))
        ax.bar(ranks, metrics["DAC_by_rank"], color="tab:blue")
        ax.set_xlabel("mode rank (1 = most likely)")
        ax.set_ylabel("DAC")
        ax.set_ylim(0, 1.05)
        ax.set_xticks(ranks)
        ax.set_title(
            f"DAC by mode rank, {metrics['dataset']} {metrics['split']} ({metrics['samples']} samples)", fontsize=9
        )
        written.append(save_png(fig, out_dir / f"dac_by_rank_{metrics['split']}.png"))
    return written
