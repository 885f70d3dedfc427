"""The paper's drawings, for people who would rather look than read: the figures of
`bench.paper.figures` (drawn from the rows of their CSVs, so a PNG shows exactly the numbers
its CSV holds), the ranking bars of `compare`, and a regenerated table as a picture
(`write_table_image`: the rows a table CSV holds, beside the paper's value of each cell).
Every PNG is saved by `bench.core.png.save_png`."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from bench.core.png import save_png

if TYPE_CHECKING:
    from bench.core.typing import NDArrayAny
    from bench.inputs.raster import RasterConfig
    from bench.paper.specs import FigureSpec


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _by_label(rows: Sequence[dict[str, Any]]) -> dict[str, list[dict[str, Any]]]:
    out: dict[str, list[dict[str, Any]]] = {}
    for r in rows:
        out.setdefault(str(r["label"]), []).append(r)
    return out


def plot_grid(
    rows: Sequence[dict[str, Any]], spec: FigureSpec, x: str, columns: Sequence[str], path: Path, *, data: str = ""
) -> Path:
    """One panel per metric column: the seed mean against grid field `x`, one line per
    variant, with the min-max range over seeds shaded; `data` (which data, its id) joins the title."""
    plt = _pyplot()
    fig, axes = plt.subplots(1, len(columns), figsize=(3.3 * len(columns), 3.3), squeeze=False)
    for ax, col in zip(axes[0], columns, strict=True):
        for label, group in _by_label(rows).items():
            xs = [float(r[x]) for r in group]
            ax.plot(xs, [float(r[col]) for r in group], marker="o", label=label)
            ax.fill_between(
                xs, [float(r[f"{col}_min"]) for r in group], [float(r[f"{col}_max"]) for r in group], alpha=0.15
            )
        ax.set_xlabel(f"{x.replace('_', ' ')} (training samples)")
        ax.set_ylabel(col)
        ax.set_xscale("log")
        ax.minorticks_off()
        ticks = sorted({(float(r[x]), int(r["n_train"])) for r in rows})
        ax.set_xticks([v for v, _ in ticks])
        ax.set_xticklabels([f"{v:g}\n({n})" for v, n in ticks], fontsize=7)
    n = rows[0]["n_seeds"] if rows else 0
    axes[0][0].legend(fontsize=7)
    fig.suptitle(
        f"{spec.latex_label}: {spec.dataset} {spec.split}{data}, mean of {n} seeds (band: min-max)", fontsize=9
    )
    return save_png(fig, path)


def plot_dac_by_rank(
    rows: Sequence[dict[str, Any]], spec: FigureSpec, field: str, path: Path, *, data: str = ""
) -> Path:
    """DAC of the i-th most likely mode against i, one line per value of `field` (lambda),
    seed mean with a +-1 std band; `data` (which data, its id) joins the title."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(5, 3.4))
    groups: dict[float, list[dict[str, Any]]] = {}
    for r in rows:
        groups.setdefault(float(r[field]), []).append(r)
    for value, group in groups.items():
        ranks = [int(r["rank"]) for r in group]
        mean = [float(r["DAC"]) for r in group]
        std = [float(r["DAC_std"]) for r in group]
        ax.plot(ranks, mean, marker="o", label=f"lambda = {value:g}")
        ax.fill_between(
            ranks,
            [m - s for m, s in zip(mean, std, strict=True)],
            [m + s for m, s in zip(mean, std, strict=True)],
            alpha=0.15,
        )
    ax.set_xlabel("mode rank (1 = most likely)")
    ax.set_ylabel("DAC")
    ax.set_xticks(sorted({int(r["rank"]) for r in rows}))
    ax.legend(fontsize=8)
    n = rows[0]["n_seeds"] if rows else 0
    ax.set_title(f"{spec.latex_label}: {spec.dataset} {spec.split}{data}, mean +- std of {n} seeds", fontsize=9)
    return save_png(fig, path)


def plot_qualitative(
    image: NDArrayAny,
    raster: RasterConfig,
    ground_truth: NDArrayAny,
    panels: Sequence[tuple[str, float, Sequence[tuple[NDArrayAny, float, bool]]]],
    sample_key: str,
    path: Path,
    *,
    data: str = "",
) -> Path:
    """One panel per model: the input raster with its top modes (agent frame -> pixels of
    `raster`), green on-road and red off-road, line width by probability, and the ground
    truth dashed in blue; `data` (which data, its id) joins the title."""
    from bench.inputs.raster import Rasterizer

    plt = _pyplot()
    to_px = Rasterizer(raster).agent_to_pixel
    fig, axes = plt.subplots(1, len(panels), figsize=(3.6 * len(panels), 3.9), squeeze=False)
    for ax, (label, dac, modes) in zip(axes[0], panels, strict=True):
        ax.imshow(image)
        top = max((p for _, p, _ in modes), default=1.0) or 1.0
        for rank, (traj, prob, onroad) in enumerate(modes, start=1):
            px = to_px(traj)
            colour = "lime" if onroad else "red"
            ax.plot(px[:, 0], px[:, 1], color=colour, linewidth=0.8 + 2.5 * prob / top)
            ax.annotate(f"{rank}: {prob:.2f}", px[-1], color=colour, fontsize=6)
        gt = to_px(ground_truth)
        ax.plot(gt[:, 0], gt[:, 1], color="deepskyblue", linestyle="--", linewidth=1.2)
        ax.set_title(f"{label}\ntop-{len(modes)} DAC {dac:.2f}", fontsize=8)
        ax.set_axis_off()
    fig.suptitle(
        f"fig:image-examples, sample {sample_key}{data} (green on-road, red off-road, dashed blue: ground truth)",
        fontsize=8,
        y=1.0,
    )
    return save_png(fig, path)


def plot_sets(sets: Sequence[tuple[str, NDArrayAny]], spec: FigureSpec, path: Path, *, data: str = "") -> Path:
    """One panel per trajectory set, every member in the agent frame (x right, y forward),
    metres; `data` (which data, its id) joins the title."""
    plt = _pyplot()
    fig, axes = plt.subplots(1, len(sets), figsize=(3.6 * len(sets), 4.2), squeeze=False)
    for ax, (label, trajectories) in zip(axes[0], sets, strict=True):
        for traj in trajectories:
            ax.plot(traj[:, 0], traj[:, 1], linewidth=0.7, alpha=0.8)
        ax.plot([0], [0], marker="^", color="black")
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel("x (m, right)")
        ax.set_ylabel("y (m, forward)")
        ax.set_title(f"{label}: {len(trajectories)} trajectories", fontsize=9)
    fig.suptitle(f"{spec.latex_label}: {spec.dataset} {spec.split} futures{data}", fontsize=9)
    return save_png(fig, path)


@dataclass(frozen=True)
class RankingBar:
    """One bar of `plot_ranking`.

    Attributes:
        rank: the row's place (`=n` where it shares it with rows it cannot be told from).
        label: the row's label.
        value: its metric (the table's unit).
        interval: its 95% bootstrap interval (low, high), None where unknown.
        mine: whether it is the candidate's row.
    """

    rank: str
    label: str
    value: float
    interval: tuple[float, float] | None
    mine: bool


def plot_ranking(panels: Sequence[tuple[str, Sequence[RankingBar]]], metric: str, title: str, path: Path) -> Path:
    """A comparison as bars: one panel per block (its title, then its bars from best to
    worst, each labelled with its rank), `metric` on the x axis (lower is better), 95%
    intervals as error bars where known, the candidate's bars highlighted."""
    plt = _pyplot()
    heights = [max(1, len(rows)) for _, rows in panels] or [1]
    fig, axes = plt.subplots(
        len(heights),
        1,
        figsize=(7.5, 0.9 + 0.28 * sum(heights) + 0.5 * len(heights)),
        gridspec_kw={"height_ratios": heights},
        squeeze=False,
    )
    for ax, (block, rows) in zip(axes[:, 0], panels, strict=True):
        bars = list(rows)[::-1]
        values = [b.value for b in bars]
        ax.barh(range(len(bars)), values, color=["tab:orange" if b.mine else "tab:gray" for b in bars])
        for i, b in enumerate(bars):
            if b.interval is not None:
                low, high = b.interval
                ax.errorbar(
                    b.value, i, xerr=[[b.value - low], [high - b.value]], color="black", capsize=2, linewidth=0.8
                )
        ax.set_yticks(range(len(bars)))
        ax.set_yticklabels([f"{b.rank}  {b.label}" for b in bars], fontsize=7)
        for i, b in enumerate(bars):
            ax.text(b.interval[1] if b.interval else b.value, i, f" {b.value:.3g}", va="center", fontsize=6)
        ax.set_title(block, fontsize=7, loc="left")
        ax.tick_params(axis="x", labelsize=7)
    axes[-1][0].set_xlabel(
        f"{metric} (lower is better; orange: yours; bars: 95% bootstrap interval; =n: tied place)", fontsize=8
    )
    fig.suptitle(title, fontsize=9)
    return save_png(fig, path)


# Columns drawn from a table CSV: the row's identity, then its metric columns in CSV order.
IDENTITY_COLUMNS = ("label", "set_size")


def table_cells(
    rows: Sequence[Mapping[str, str]], metric_columns: Sequence[str], paper: Mapping[tuple[str, str, str], float]
) -> dict[str, list[list[str]]]:
    """Per dataset, the drawn cells of each row: label, set size, then each metric as
    `ours` or `ours (paper)` when the paper has the cell; `paper` is keyed by (label,
    dataset, column)."""
    blocks: dict[str, list[list[str]]] = {}
    for row in rows:
        cells = [row["label"], row.get("set_size", "")]
        for column in metric_columns:
            ours = row[column]
            theirs = paper.get((row["label"], row["dataset"], column))
            cells.append(ours if theirs is None else f"{ours} ({theirs:.2f})")
        blocks.setdefault(f"{row['dataset']} ({row['data']} {row['split']})", []).append(cells)
    return blocks


def write_table_image(
    path: Path,
    title: str,
    rows: Sequence[Mapping[str, str]],
    metric_columns: Sequence[str],
    paper: Mapping[tuple[str, str, str], float] | None = None,
) -> Path:
    """Draw the table CSV's `rows` (as `bench.paper.tables.read_csv` returns them) to a PNG at
    `path`, written atomically; metric columns are in the CSV's units (metres, rates)."""
    plt = _pyplot()
    blocks = table_cells(rows, metric_columns, paper or {})
    header = ["method", "|K|", *metric_columns]
    heights = [len(b) + 1 for b in blocks.values()]
    fig, axes = plt.subplots(
        len(blocks),
        1,
        figsize=(8.5, 0.24 * (sum(heights) + 2 * len(blocks)) + 0.6),
        squeeze=False,
        gridspec_kw={"height_ratios": heights},
    )
    widths = [0.3, 0.06, *[0.64 / len(metric_columns)] * len(metric_columns)]
    for ax, (name, cells) in zip(axes[:, 0], blocks.items(), strict=True):
        ax.axis("off")
        ax.set_title(name, fontsize=9, loc="left")
        drawn = ax.table(
            cellText=cells, colLabels=header, colWidths=widths, bbox=(0.0, 0.0, 1.0, 1.0), cellLoc="center"
        )
        drawn.auto_set_font_size(False)
        drawn.set_fontsize(8)
        for (r, _), cell in drawn.get_celld().items():
            if r == 0:
                cell.set_text_props(weight="bold")
                cell.set_facecolor("#e8e8e8")
    note = "cells: ours (the paper's, where it reports the cell); metres for minADE/minFDE, rates for MR"
    fig.suptitle(f"{title}\n{note}", fontsize=9)
    return save_png(fig, path)


def paper_lookup(cells: Sequence[Any]) -> dict[tuple[str, str, str], float]:
    """(label, dataset, column) -> the paper's value, from `bench.paper.tables.paper_cells`."""
    return {(c.label, c.dataset, c.column): c.paper for c in cells}
