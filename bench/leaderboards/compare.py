"""`compare`: score a new method, run or submission under a table's protocol and rank it
among the table's stored leaderboard rows (`bench.leaderboards.boards`).

A candidate is scored exactly as the table's own rows are: a registered method (a baseline,
or a learned method trained through the run store from the table's profile, or from a
config file) goes through `bench.paper.tables.build_table`; a finished run through
`bench.training.evaluate_run` on its validation split; a submission file through
`bench.evaluation.submissions.evaluate_submission`. Each result becomes a leaderboard row with its
`data_id`, and is ranked only beside rows on the same data: the stored computed rows
whose block (dataset, split, data, data id) it shares, and the paper's transcribed rows
when it is on real data of the paper's split with the paper's sample count. Anything else
is kept apart in a block of its own, with a note saying why.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Sequence
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any, Final

from bench.core.bootstrap import (
    DEFAULT_RESAMPLES,
    DEFAULT_SEED,
    PairedBootstrap,
    paired_difference,
    percentile_interval,
)
from bench.core.compute import DEFAULT_COMPUTE, Compute
from bench.core.errors import BenchError, DataFormatError, UnknownNameError
from bench.core.jsonio import json_kind
from bench.core.typing import NDArrayFloat
from bench.leaderboards.boards import (
    PAPER_DATA,
    TRANSCRIBED,
    Block,
    block_key,
    blocks,
    columns,
    computed_rows,
    format_csv,
    leaderboard_path,
    ranked,
    read,
)
from bench.paper import per_sample
from bench.paper.drawing import RankingBar
from bench.paper.per_sample import RowErrors, ci_columns, from_records, matches, row_key
from bench.paper.specs import PER_SAMPLE, Row, TableSpec
from bench.paper.tables import base_record, format_rows, row_config, seed_means

YOURS: Final = "yes"
# Config fields that the table's block decides, not the candidate's config file.
BLOCK_FIELDS: Final = frozenset({"dataset", "seed", "val_split"})


@dataclass(frozen=True)
class Candidate:
    """What `compare` scores: exactly one of a registered method (optionally with a config
    file for a learned one), a finished run folder, or a submission file.

    Attributes:
        method: a registered baseline or learned method.
        config: a JSON TrainConfig file for a learned `method` (None: the table's profile).
        run: a finished run folder.
        submission: a submission file (the nuScenes challenge JSON, or an Argoverse 2 parquet
            where the suite reads them).
        label: the row's label (default: the method's name, the run's or file's name).
    """

    method: str | None = None
    config: Path | None = None
    run: Path | None = None
    submission: Path | None = None
    label: str | None = None

    def __post_init__(self) -> None:
        """Exactly one thing is compared; a config goes with a method."""
        given = [x for x in (self.method, self.run, self.submission) if x is not None]
        if len(given) != 1:
            raise BenchError("give exactly one of --method, --run or --submission")
        if self.config is not None and self.method is None:
            raise BenchError("--config goes with --method (the learned method it configures)")


@dataclass(frozen=True)
class RankedBlock:
    """One block of a comparison: its rows ranked, and a note when the candidate is not in it.

    Attributes:
        block: the stored block (or the candidate's own, when no stored rows share its data).
        ranking: (rank or None, row) from best to worst by the table's primary metric; a
            rank shared by rows the bootstrap cannot tell apart is `=<place>` (`with_uncertainty`).
        note: why the candidate's rows are not ranked here, or ''.
    """

    block: Block
    ranking: tuple[tuple[int | str | None, dict[str, str]], ...]
    note: str = ""


def _set_param(config: Any) -> str:
    """How the tables tell set-based rows apart (`size=16`, `eps=2`), '' without a set."""
    size, eps = getattr(config, "set_size", None), getattr(config, "set_epsilon_m", None)
    return f"size={size}" if size is not None else f"eps={eps:g}" if eps is not None else ""


@dataclass(frozen=True)
class Scored:
    """The candidate's rows, as leaderboard rows, and their per-sample errors.

    Attributes:
        rows: one leaderboard row per dataset block, marked as the candidate's (`yours`).
        errors: the rows' per-sample errors (`bench.paper.per_sample`), where the scorer kept them.
    """

    rows: list[dict[str, str]]
    errors: tuple[RowErrors, ...]


def _as_rows(spec: TableSpec, records: Sequence[dict[str, Any]], what: str) -> Scored:
    """Table records as leaderboard rows (formatted as the table CSVs are), marked as the
    candidate's, with their per-sample errors."""
    text = format_rows(spec, records)
    rows = computed_rows(spec, csv.DictReader(io.StringIO(text)), Path(what))
    for r in rows:
        r["yours"] = YOURS
    return Scored(rows, tuple(from_records(spec, records)))


def method_rows(
    spec: TableSpec,
    candidate: Candidate,
    datasets: Sequence[str],
    dataroots: dict[str, str | None],
    splits: dict[str, str],
    *,
    seeds: Sequence[int] | None,
    store: Path | None,
    progress: bool,
    compute: Compute = DEFAULT_COMPUTE,
) -> Scored:
    """A registered method's rows on each dataset block, computed as the table's rows are
    (a learned one trained and scored on `compute`)."""
    from bench.core.registry import LEARNED, METHODS
    from bench.paper.tables import build_table

    assert candidate.method is not None
    name = candidate.method
    if name == "run":  # the method of a trained run needs the run's folder, which --run gives
        raise BenchError("--method run scores a trained run: pass --run DIR instead")
    if name not in METHODS and name not in LEARNED:
        known = ", ".join(sorted({*METHODS, *LEARNED} - {"run"}))
        raise UnknownNameError(f"unknown method {name!r}; known: {known} (a method of your own: --register)")
    params: tuple[tuple[str, Any], ...] = ()
    if candidate.config is not None:
        from bench.training.configs import load_config

        if name not in LEARNED:
            raise BenchError(f"--config configures a learned method; {name!r} is a baseline")
        config = load_config(str(candidate.config))
        if config.method != name:
            raise BenchError(f"{candidate.config} configures {config.method!r}, not {name!r}")
        params = tuple((f.name, getattr(config, f.name)) for f in fields(config) if f.name not in BLOCK_FIELDS)
    row = Row(candidate.label or name, name, params)
    if name in LEARNED:
        row = Row(row.label, name, params, _set_param(row_config(row, datasets[0])))
    records = build_table(
        spec, datasets, dataroots, splits, seeds=seeds, store=store, progress=progress, rows=[row], compute=compute
    )
    return _as_rows(spec, records, f"compare --method {name}")


def _run_dataroot(meta: dict[str, Any], path: Path) -> str | None:
    """A run's dataroot, None when it is the embedded dataset (`path`: the run.json it comes
    from, named when its `data_identity` is not an object)."""
    from adapters.synthetic.generate import default_dataroot

    identity = meta.get("data_identity", {})
    if not isinstance(identity, dict):
        raise DataFormatError(
            f"run metadata: data_identity is a JSON {json_kind(identity)}, expected object", path=path
        )
    if identity.get("data") == "embedded":
        return None
    root = Path(meta["dataroot"]).expanduser().resolve()
    return None if root.parent == default_dataroot().resolve() else str(root)


def run_rows(spec: TableSpec, run: Path, compute: Compute = DEFAULT_COMPUTE) -> Scored:
    """A finished run's row, scored on its validation split under the table's flavour and ks,
    on `compute`."""
    from bench.core.jsonio import read_json_object
    from bench.datasets import data_id, open_dataset
    from bench.training import evaluate_run
    from bench.training.rundir import RUN_META, RunDir, read_run_config

    run_dir = RunDir(Path(run))
    meta = read_json_object(run_dir.meta, RUN_META, what="run metadata")
    config = read_run_config(run_dir.config)
    if meta["dataset"] not in {d.dataset for d in spec.datasets}:
        raise BenchError(
            f"the run is on {meta['dataset']!r}; table {spec.name} has blocks "
            f"{', '.join(d.dataset for d in spec.datasets)}",
            path=run_dir.meta,
        )
    root = _run_dataroot(meta, run_dir.meta)
    try:
        adapter = open_dataset(meta["dataset"], root, meta["val_split"])
    except BenchError as exc:  # the data run.json records: moved, or the file was edited
        raise BenchError(
            f"the validation data this run records cannot be opened: {exc.one_line()}", path=run_dir.meta
        ) from exc
    result = evaluate_run(run_dir.root, flavour=spec.flavour, ks=spec.ks, compute=compute)
    label = Row(run_dir.root.name, config.method, set_param=_set_param(config))
    record = base_record(spec, label, adapter, root, (config.seed,), data_id(adapter, root))
    record.update(seed_means(spec, [result.metrics]), samples=result.samples)
    record.update(set_size=result.details.get("set_size") or "", **{PER_SAMPLE: (result.per_sample,)})
    return _as_rows(spec, [record], str(run_dir.root))


def submission_rows(
    spec: TableSpec, submission: Path, dataset: str, dataroot: str | None, split: str | None, label: str | None
) -> Scored:
    """A submission file's row, scored against `dataset`'s split under the table's flavour and ks."""
    from bench.datasets import data_id, open_dataset
    from bench.evaluation.submissions import evaluate_submission

    block = next((d for d in spec.datasets if d.dataset == dataset), None)
    if block is None:
        raise BenchError(
            f"table {spec.name} has no {dataset} block; its blocks: {', '.join(d.dataset for d in spec.datasets)}"
        )
    split = split or (block.embedded_split if dataroot is None else block.real_split)
    adapter = open_dataset(dataset, dataroot, split)
    result = evaluate_submission(adapter, submission, flavour=spec.flavour, ks=spec.ks)
    row = Row(label or submission.name, "submission")
    record = base_record(spec, row, adapter, dataroot, (), data_id(adapter, dataroot))
    record.update(seed_means(spec, [result.metrics]), samples=result.samples, **{PER_SAMPLE: (result.per_sample,)})
    return _as_rows(spec, [record], str(submission))


def rank(spec: TableSpec, board: Sequence[dict[str, str]], mine: Sequence[dict[str, str]]) -> list[RankedBlock]:
    """The stored blocks of the candidate's datasets with its rows ranked in where they belong,
    then a block of their own for rows on data no stored row shares."""
    datasets = {r["dataset"] for r in mine}
    placed: set[int] = set()
    out = []
    stored_blocks = blocks(board)
    for block in stored_blocks:
        if block.dataset not in datasets:
            continue
        note = ""
        if block.data == PAPER_DATA:
            same_split = [r for r in mine if (r["dataset"], r["split"]) == (block.dataset, block.split)]
            joining = [r for r in same_split if r["data"] == "real" and r["samples"] == block.samples]
            if not joining:
                why = (
                    "they are on the embedded dataset"
                    if all(r["data"] == "embedded" for r in same_split)
                    else "they are on other data"
                )
                size = f"{int(block.samples):,}" if block.samples.isdigit() else "an unknown number of"
                note = (
                    f"your rows are not ranked here: {why} (the paper's {block.split} split has {size} samples; "
                    "the paper's numbers were transcribed, not recomputed)"
                )
        else:
            joining = [r for r in mine if block_key(r) == block.key]
        placed.update(id(r) for r in joining)
        out.append(RankedBlock(block, tuple(ranked([*block.rows, *joining], spec.primary)), note))
    for own in blocks(r for r in mine if id(r) not in placed):
        stored = sorted({b.data_id for b in stored_blocks if (b.dataset, b.split, b.data) == own.key[:3]})
        note = (
            "no stored row is on this data"
            + (f" (the stored {own.data} rows are on data id {', '.join(stored)}: regenerate them)" if stored else "")
            + "; shown on its own"
        )
        out.append(RankedBlock(own, tuple(ranked(own.rows, spec.primary)), note))
    # the blocks that rank the candidate first, then the others of its datasets
    return sorted(out, key=lambda rb: not any(r.get("yours") == YOURS for _, r in rb.ranking))


def _origin(row: dict[str, str]) -> str:
    """Where a row's numbers come from, in a few words."""
    if row.get("yours") == YOURS:
        return "yours (computed now)"
    if row["kind"] == TRANSCRIBED:
        source = row.get("source", "")
        if source.startswith("published by "):
            who = source.split(";")[0].removeprefix("published by ").removesuffix(" on the Argoverse test server")
            return f"published: {who}"
        return "the paper"
    return "stored (computed)"


def format_markdown(spec: TableSpec, ranking: Sequence[RankedBlock]) -> str:
    """The comparison as Markdown: one table per block, every metric column, the candidate in
    bold; with intervals (`with_uncertainty`), the primary metric's 95% interval, the paired
    difference yours - row with its interval and p-value, and why a row is not paired."""
    metrics = [c for c, _ in spec.metrics]
    p = spec.primary
    low, high = ci_columns(p)
    uncertain = any(low in r for rb in ranking for _, r in rb.ranking)
    lines = [
        f"## {spec.latex_label} ({spec.name}), ranked by {spec.primary} (lower is better; flavour {spec.flavour})",
        "",
    ]
    if uncertain:
        lines += [
            f"*Intervals: 95% paired bootstrap over the block's samples; `=n`: a place shared by rows whose "
            f"{p} difference interval contains 0 (docs/uncertainty.md).*",
            "",
        ]
    extra = [f"{p} 95% CI", f"yours - row: {p} [95% CI], p", "note"] if uncertain else []
    for rb in ranking:
        lines += [f"### {rb.block.title}", ""]
        if rb.note:
            lines += [f"*{rb.note}*", ""]
        lines.append("| " + " | ".join(["rank", "label", "set", *metrics, *extra, "samples", "from"]) + " |")
        lines.append(
            "|"
            + "|".join(["---:", "---", "---", *("---:" for _ in metrics), *("---" for _ in extra), "---:", "---"])
            + "|"
        )
        for position, row in rb.ranking:
            shown = []
            if uncertain:
                interval = f"[{row[low]}, {row[high]}]" if row.get(low) else "-"
                diff = (
                    f"{row[f'{p}_diff']} [{row[f'{p}_diff_ci_low']}, {row[f'{p}_diff_ci_high']}], "
                    f"p = {row[f'{p}_p_value']}"
                    if row.get(f"{p}_diff")
                    else ""
                )
                shown = [interval, diff, row.get("note", "")]
            cells = [
                "-" if position is None else str(position),
                row["label"],
                row["set_param"],
                *(row.get(m, "") or "-" for m in metrics),
                *shown,
                row.get("samples", ""),
                _origin(row),
            ]
            if row.get("yours") == YOURS:
                cells = [f"**{c}**" if c else c for c in cells]
            lines.append("| " + " | ".join(c.replace("|", "/") for c in cells) + " |")
        lines.append("")
    return "\n".join(lines)


def format_comparison_csv(spec: TableSpec, ranking: Sequence[RankedBlock]) -> str:
    """The comparison as CSV: `block` (its title), `rank` (`=n` where tied), `yours`, the
    leaderboard columns, then `uncertainty_columns`."""
    out = []
    for rb in ranking:
        for position, row in rb.ranking:
            out.append({**row, "block": rb.block.title, "rank": "" if position is None else position})
    return format_csv(("block", "rank", "yours", *columns(spec), *uncertainty_columns(spec)), out)


def _interval_of(row: dict[str, str], column: str) -> tuple[float, float] | None:
    low, high = ci_columns(column)
    return (float(row[low]), float(row[high])) if row.get(low) and row.get(high) else None


def ranking_panels(spec: TableSpec, ranking: Sequence[RankedBlock]) -> list[tuple[str, list[RankingBar]]]:
    """What `bench.paper.drawing.plot_ranking` draws: the blocks that rank the candidate, each with
    its ranked rows' bars (`bench.paper.drawing.RankingBar`: rank, label, primary metric, its 95%
    interval where known, whether it is the candidate's)."""
    panels = []
    for rb in ranking:
        scored = [(position, r) for position, r in rb.ranking if position is not None]
        repeated = {r["label"] for _, r in scored if sum(x["label"] == r["label"] for _, x in scored) > 1}
        rows = [
            RankingBar(
                str(position),
                f"{r['label']} ({r['set_param']})" if r["label"] in repeated else r["label"],
                float(r[spec.primary]),
                _interval_of(r, spec.primary),
                r.get("yours") == YOURS,
            )
            for position, r in scored
        ]
        if any(bar.mine for bar in rows):
            b = rb.block
            what = {"paper": "the paper's data", "embedded": "embedded data"}.get(b.data, f"real data {b.data_id}")
            panels.append((f"{b.dataset} {b.split}, {what} ({b.samples} samples)", rows))
    return panels


# Why a row has no interval (the `note` column), in the words `compare` prints.
NOT_PAIRED_TRANSCRIBED: Final = "transcribed: no per-sample errors, not paired"
NOT_PAIRED_MISSING: Final = "no per-sample errors stored: not paired"
NOT_PAIRED_STALE: Final = "its stored per-sample errors do not give its numbers: not paired"
NOT_PAIRED_OTHER: Final = "per-sample errors on other samples: not paired"
DIFF_STATS: Final = ("diff", "diff_ci_low", "diff_ci_high", "p_value")


def uncertainty_columns(spec: TableSpec) -> tuple[str, ...]:
    """The columns `with_uncertainty` adds: every metric's `_ci_low` / `_ci_high`, then its
    paired difference yours - this row (`_diff`, `_diff_ci_low`, `_diff_ci_high`, `_p_value`),
    then `note`."""
    metrics = [c for c, _ in spec.metrics]
    return (
        *(n for c in metrics for n in ci_columns(c)),
        *(f"{c}_{x}" for c in metrics for x in DIFF_STATS),
        "note",
    )


def _tie_ranks(
    ranking: Sequence[tuple[int | str | None, dict[str, str]]], tied: set[frozenset[int]]
) -> list[int | str | None]:
    """Ranks with ties: rows of equal value, or whose difference interval contains 0 (`tied`
    holds such pairs by `id`), share a place, and so does every row ranked between them; a
    shared place is `=<place>` (competition style: the next place counts the rows above)."""
    scored = [i for i, (position, _) in enumerate(ranking) if position is not None]
    reach = list(range(len(scored)))
    for a in range(len(scored)):
        for b in range(a + 1, len(scored)):
            ra, rb = ranking[scored[a]], ranking[scored[b]]
            if ra[0] == rb[0] or frozenset((id(ra[1]), id(rb[1]))) in tied:
                reach[a] = max(reach[a], b)
    out: list[int | str | None] = [None] * len(ranking)
    start = 0
    while start < len(scored):
        end, k = reach[start], start
        while k <= end:
            end, k = max(end, reach[k]), k + 1
        for m in range(start, end + 1):
            out[scored[m]] = f"={start + 1}" if end > start else start + 1
        start = end + 1
    return out


def _fmt(value: float) -> str:
    return f"{value:.4f}"


def _annotate_block(
    spec: TableSpec,
    rb: RankedBlock,
    stored: dict[tuple[str, ...], RowErrors],
    mine: dict[tuple[str, ...], RowErrors],
    resamples: int,
    seed: int,
) -> RankedBlock:
    """One block with intervals, paired differences against the candidate's row, ties and notes."""
    metrics = [c for c, _ in spec.metrics]
    rows = [dict(r) for _, r in rb.ranking]
    have: dict[int, RowErrors] = {}
    for r in rows:
        r.update(dict.fromkeys(uncertainty_columns(spec), ""))
        e = (mine if r.get("yours") == YOURS else stored).get(row_key(r))
        if r["kind"] == TRANSCRIBED:
            r["note"] = NOT_PAIRED_TRANSCRIBED
        elif e is None:
            r["note"] = NOT_PAIRED_MISSING
        elif r.get("yours") != YOURS and not matches(e, r, metrics):
            r["note"] = NOT_PAIRED_STALE
        else:
            have[id(r)] = e
    yours = [r for r in rows if r.get("yours") == YOURS and id(r) in have]
    groups: dict[tuple[str, ...], int] = {}
    for e in have.values():
        groups[e.sorted_ids] = groups.get(e.sorted_ids, 0) + 1
    tied: set[frozenset[int]] = set()
    if groups:
        ids = have[id(yours[0])].sorted_ids if yours else max(groups, key=lambda k: groups[k])
        paired = [r for r in rows if id(r) in have and have[id(r)].sorted_ids == ids]
        for r in rows:
            if id(r) in have and have[id(r)].sorted_ids != ids:
                r["note"] = NOT_PAIRED_OTHER
        boot = PairedBootstrap(len(ids), resamples=resamples, seed=seed)
        series = boot.replicates_many([have[id(r)].aligned(c) for r in paired for c in metrics])
        reps: dict[tuple[int, str], NDArrayFloat] = {}
        for i, (r, c) in enumerate((r, c) for r in paired for c in metrics):
            reps[id(r), c] = series[i]
            interval = percentile_interval(series[i])
            low, high = ci_columns(c)
            r[low], r[high] = _fmt(interval.low), _fmt(interval.high)
        reference = yours[0] if yours else None
        for r in paired:
            if reference is None or r is reference:
                continue
            for c in metrics:
                d = paired_difference(
                    reps[id(reference), c], reps[id(r), c], have[id(reference)].mean(c) - have[id(r)].mean(c)
                )
                r[f"{c}_diff"], r[f"{c}_p_value"] = _fmt(d.estimate), f"{d.p_value:.4f}"
                r[f"{c}_diff_ci_low"], r[f"{c}_diff_ci_high"] = _fmt(d.interval.low), _fmt(d.interval.high)
        for a in range(len(paired)):
            for b in range(a + 1, len(paired)):
                ra, rb_ = paired[a], paired[b]
                gap = reps[id(ra), spec.primary] - reps[id(rb_), spec.primary]
                if percentile_interval(gap).contains(0.0):
                    tied.add(frozenset((id(ra), id(rb_))))
    ranking = [(position, r) for (position, _), r in zip(rb.ranking, rows, strict=True)]
    ranks = _tie_ranks(ranking, tied)
    return RankedBlock(rb.block, tuple(zip(ranks, rows, strict=True)), rb.note)


def with_uncertainty(
    spec: TableSpec,
    ranking: Sequence[RankedBlock],
    stored: Sequence[RowErrors],
    mine: Sequence[RowErrors] = (),
    *,
    resamples: int = DEFAULT_RESAMPLES,
    seed: int = DEFAULT_SEED,
) -> list[RankedBlock]:
    """`ranking` with every computed row's 95% bootstrap interval per metric, the paired
    difference (yours - this row: estimate, interval, p-value) on each stored row beside the
    candidate's, and tied ranks (`_tie_ranks`): `stored` holds the leaderboard's per-sample
    errors, `mine` the candidate's. Each block is one `PairedBootstrap` of `resamples` redraws
    seeded by `seed`, over the samples of the candidate's row (without one, of most rows);
    rows without per-sample errors on those samples keep their place by value and say why in
    `note` (transcribed rows, rows whose errors are not stored)."""
    by_stored: dict[tuple[str, ...], RowErrors] = {e.key: e for e in stored}
    by_mine: dict[tuple[str, ...], RowErrors] = {e.key: e for e in mine}
    return [_annotate_block(spec, rb, by_stored, by_mine, resamples, seed) for rb in ranking]


def unpaired_notes(ranking: Sequence[RankedBlock]) -> list[str]:
    """One line per block that has rows `compare` could not pair, saying which and why."""
    out = []
    for rb in ranking:
        why: dict[str, list[str]] = {}
        for _, r in rb.ranking:
            if r.get("note"):
                why.setdefault(r["note"], []).append(r["label"] + (f" ({r['set_param']})" if r["set_param"] else ""))
        for note, labels in why.items():
            out.append(
                f"{rb.block.dataset} {rb.block.split} ({rb.block.data}): {len(labels)} rows {note}: {', '.join(labels)}"
            )
    return out


@dataclass(frozen=True)
class Comparison:
    """A candidate ranked among a table's stored rows.

    Attributes:
        spec: the table.
        ranking: one `RankedBlock` per block, with intervals, paired differences and ties.
        board_path: the leaderboard CSV the stored rows came from.
        notes: what the reader should know (no stored per-sample errors, rows left unpaired).
    """

    spec: TableSpec
    ranking: tuple[RankedBlock, ...]
    board_path: Path
    notes: tuple[str, ...] = ()


def stored_errors(board_path: Path, spec: TableSpec) -> tuple[list[RowErrors], str | None]:
    """The per-sample errors stored beside a leaderboard (`bench.paper.per_sample`), read (and
    checked) before any work, and the note to give once the work is done: [] and a note
    without a file."""
    path = per_sample.per_sample_path(board_path)
    if not path.is_file():
        return [], f"{path} does not exist: no stored row has per-sample errors to pair"
    return per_sample.read(path, spec), None


def score_candidate(
    spec: TableSpec,
    candidate: Candidate,
    datasets: Sequence[str] | None,
    dataroots: dict[str, str | None],
    splits: dict[str, str],
    *,
    seeds: Sequence[int] | None = None,
    store: Path | None = None,
    progress: bool = False,
    compute: Compute = DEFAULT_COMPUTE,
) -> Scored:
    """The candidate's rows under `spec`'s protocol: a method on `datasets` (default the
    table's, plus any dataset `dataroots` names), a run on its own validation split, a
    submission on the one dataset `datasets` names; learned models on `compute`."""
    if candidate.method is not None:
        chosen = spec.chosen_datasets(datasets, dataroots)
        unused = sorted((set(dataroots) | set(splits)) - set(chosen))
        if unused:
            raise BenchError(f"--dataroot/--split name {', '.join(unused)}, which --datasets leaves out")
        return method_rows(
            spec, candidate, chosen, dataroots, splits, seeds=seeds, store=store, progress=progress, compute=compute
        )
    if candidate.run is not None:
        if datasets or dataroots or splits:
            raise BenchError("--run is scored on its own validation split; drop --datasets, --dataroot and --split")
        return run_rows(spec, candidate.run, compute)
    if candidate.submission is None:
        raise BenchError("compare needs a method, a run or a submission")
    if not datasets or len(datasets) != 1:
        raise BenchError("--submission needs --datasets with the one dataset it predicts (nuscenes, argoverse2)")
    (dataset,) = datasets
    return submission_rows(
        spec, candidate.submission, dataset, dataroots.get(dataset), splits.get(dataset), candidate.label
    )


def compare(
    spec: TableSpec,
    candidate: Candidate,
    *,
    datasets: Sequence[str] | None = None,
    dataroots: dict[str, str | None] | None = None,
    splits: dict[str, str] | None = None,
    seeds: Sequence[int] | None = None,
    store: Path | None = None,
    board_path: Path | None = None,
    resamples: int = DEFAULT_RESAMPLES,
    bootstrap_seed: int = DEFAULT_SEED,
    progress: bool = False,
    compute: Compute = DEFAULT_COMPUTE,
) -> Comparison:
    """Score `candidate` as `spec`'s rows are scored (`score_candidate`) and rank it among the
    stored leaderboard's rows (`board_path`, default the stored one), with 95% bootstrap
    intervals, paired differences and ties (`with_uncertainty`, `resamples` redraws seeded by
    `bootstrap_seed`); learned models train and are scored on `compute`. The leaderboard and
    its per-sample errors are read and checked first."""
    board_path = board_path or leaderboard_path(spec)
    board = read(board_path, spec)
    stored, note = stored_errors(board_path, spec)
    mine = score_candidate(
        spec,
        candidate,
        datasets,
        dict(dataroots or {}),
        dict(splits or {}),
        seeds=seeds,
        store=store,
        progress=progress,
        compute=compute,
    )
    ranking = with_uncertainty(
        spec, rank(spec, board, mine.rows), stored, mine.errors, resamples=resamples, seed=bootstrap_seed
    )
    notes = ([note] if note else []) + unpaired_notes(ranking)
    return Comparison(spec, tuple(ranking), board_path, tuple(notes))
