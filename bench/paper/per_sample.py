"""Per-sample errors beside a table CSV, and the bootstrap intervals they give.

`trajset-bench table` writes `<table>.per_sample.npz` beside `<table>.csv`, and the stored
leaderboards keep `results/leaderboards/<table>.per_sample.npz` for their computed rows, so
`compare` can pair a new row with them sample by sample (`bench.core.bootstrap`).

Format (docs/uncertainty.md): a NumPy `.npz` (zip of `.npy` arrays, read with
`allow_pickle=False`), one entry per (row, seed, sample), columnar:

- `format` (scalar string `FORMAT`) and `table` (scalar string, the table's name);
- `label`, `set_param`, `dataset`, `split`, `data`, `data_id`: the row of each entry, as in
  the CSV (`ROW_KEY`);
- `seed` (int64): the training seed (a baseline's `--seed`);
- `sample_id`: the sample's id (`sample_ids`: its `Sample.key`, numbered where a split
  repeats a key), unique within a (row, seed);
- one float64 array per metric column of the table (`minADE5`, `MR5_2m`, ...): the value
  whose mean over samples is the column (metres; 0/1 for miss and on-road indicators).

Entries keep the order the samples were scored in, so a row's column is exactly
`bench.core.bootstrap.row_mean` of its entries (the mean over seeds of each seed's mean over
its samples: bit for bit the CSV's number before formatting; tests/paper/test_per_sample.py). The
bootstrap pairs rows by `sample_id`, in sorted order.
"""

from __future__ import annotations

import csv
import io
import zipfile
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

import numpy as np

from bench.core.atomic import write_bytes_atomic
from bench.core.bootstrap import (
    DEFAULT_RESAMPLES,
    DEFAULT_SEED,
    Interval,
    PairedBootstrap,
    percentile_interval,
    row_mean,
)
from bench.core.errors import DataFormatError, OutputError
from bench.core.outputs import check_output_file, read_marker
from bench.core.scoring import PerSample
from bench.core.typing import NDArrayFloat
from bench.paper.specs import FLOAT_FORMAT, PER_SAMPLE, TableSpec

FORMAT: Final = "trajset-bench per-sample errors 1"
SUFFIX: Final = ".per_sample.npz"
ROW_KEY: Final = ("label", "set_param", "dataset", "split", "data", "data_id")
BLOCK_KEY: Final = ("dataset", "split", "data", "data_id")
RowKey = tuple[str, str, str, str, str, str]


def ci_columns(column: str) -> tuple[str, str]:
    """The interval columns of a metric column: `<column>_ci_low`, `<column>_ci_high`."""
    return f"{column}_ci_low", f"{column}_ci_high"


@dataclass(frozen=True)
class RowErrors:
    """The per-sample errors of one computed row.

    Attributes:
        key: the row (`ROW_KEY`: label, set_param, dataset, split, data, data_id).
        seeds: the S seeds, in the row's order.
        sample_ids: the N samples' keys, in the order they were scored.
        values: by metric column, the (S, N) per-sample values (seed by sample, in
            `sample_ids` order).
    """

    key: RowKey
    seeds: tuple[int, ...]
    sample_ids: tuple[str, ...]
    values: dict[str, NDArrayFloat]

    @property
    def block(self) -> tuple[str, str, str, str]:
        """(dataset, split, data, data_id): the rows it may be paired with share it."""
        return self.key[2], self.key[3], self.key[4], self.key[5]

    @property
    def sorted_ids(self) -> tuple[str, ...]:
        """The sample ids in sorted order: the order rows are paired in."""
        return tuple(sorted(self.sample_ids))

    def aligned(self, column: str) -> NDArrayFloat:
        """(S, N) the column's values in `sorted_ids` order."""
        order = np.argsort(np.array(self.sample_ids, dtype=str), kind="stable")
        return self.values[column][:, order]

    def mean(self, column: str) -> float:
        """The column's value as the tables form it (`bench.core.bootstrap.row_mean`)."""
        return row_mean(self.values[column])


def row_key(row: Mapping[str, Any]) -> RowKey:
    """A CSV row's or record's `ROW_KEY`, as strings."""
    label, set_param, dataset, split, data, data_id = (str(row.get(c, "")) for c in ROW_KEY)
    return label, set_param, dataset, split, data, data_id


def _seeds(record: Mapping[str, Any], count: int) -> tuple[int, ...]:
    text = str(record.get("seed", ""))
    seeds = tuple(int(s) for s in text.split(";") if s.strip().lstrip("-").isdigit())
    return seeds if len(seeds) == count else tuple(range(count))


def sample_ids(keys: Sequence[str]) -> tuple[str, ...]:
    """Unique ids for samples in scoring order: each `Sample.key`, with `#n` appended to its
    n-th occurrence (n >= 2). `Sample.key` (`{agent}_{frame}`, the nuScenes challenge's
    instance key) repeats across sequences of Argoverse splits (the embedded Argoverse 1.1
    val split has 100 samples and 69 keys), and the feature caches of learned runs keep
    only the key; both score a split in its one deterministic order, so the n-th
    occurrence is the same sample in every row."""
    seen: dict[str, int] = {}
    out = []
    for k in keys:
        n = seen[k] = seen.get(k, 0) + 1
        out.append(k if n == 1 else f"{k}#{n}")
    return tuple(out)


def _keyed(results: Sequence[PerSample | None]) -> list[tuple[tuple[str, ...], PerSample]]:
    """The (sample ids, values) of each seed's result; [] when one has no keyed values."""
    out = []
    for r in results:
        if r is None or r.keys is None:
            return []
        out.append((sample_ids(r.keys), r))
    return out


def from_records(spec: TableSpec, records: Iterable[Mapping[str, Any]]) -> list[RowErrors]:
    """The per-sample errors of `bench.paper.tables.build_table` records (their `PER_SAMPLE`
    results, one per seed), in the first seed's scoring order; a record without keyed
    per-sample values is left out."""
    out = []
    for record in records:
        keyed = _keyed(record.get(PER_SAMPLE) or ())
        if not keyed:
            continue
        ids = keyed[0][0]
        position = {k: i for i, k in enumerate(ids)}
        values: dict[str, list[NDArrayFloat]] = {c: [] for c, _ in spec.metrics}
        for keys, result in keyed:
            if len(keys) != len(ids) or set(keys) != set(ids):
                raise DataFormatError(f"row {record.get('label')!r} was scored on other samples at another seed")
            # another seed scored in another order is put in the first seed's order
            order = None if keys == ids else np.argsort([position[k] for k in keys], kind="stable")
            for column, key in spec.metrics:
                v = np.asarray(result.values[key], dtype=np.float64)
                values[column].append(v if order is None else v[order])
        stacked = {c: np.stack(v) for c, v in values.items()}
        out.append(RowErrors(row_key(record), _seeds(record, len(keyed)), ids, stacked))
    return out


def per_sample_path(csv_path: Path) -> Path:
    """`<stem>.per_sample.npz` beside a table CSV `<stem>.csv`."""
    return csv_path.with_name(csv_path.stem + SUFFIX)


def encode(table: str, columns: Sequence[str], rows: Sequence[RowErrors]) -> bytes:
    """The `.npz` bytes of `rows` (module docstring)."""
    entries: dict[str, list[Any]] = {c: [] for c in (*ROW_KEY, "seed", "sample_id")}
    numbers: dict[str, list[NDArrayFloat]] = {c: [] for c in columns}
    for r in rows:
        s, n = len(r.seeds), len(r.sample_ids)
        for c, v in zip(ROW_KEY, r.key, strict=True):
            entries[c] += [v] * (s * n)
        entries["seed"] += [seed for seed in r.seeds for _ in range(n)]
        entries["sample_id"] += list(r.sample_ids) * s
        for c in columns:
            numbers[c].append(r.values[c].reshape(-1))
    arrays: dict[str, Any] = {"format": np.array(FORMAT), "table": np.array(table)}
    for c, listed in entries.items():
        arrays[c] = np.array(listed, dtype=np.int64) if c == "seed" else np.array(listed, dtype=str)
    for c, parts in numbers.items():
        arrays[c] = np.concatenate(parts) if parts else np.zeros(0)
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    return buf.getvalue()


def write(path: Path, table: str, columns: Sequence[str], rows: Sequence[RowErrors]) -> None:
    """Write `rows` to `path` atomically."""
    write_bytes_atomic(path, encode(table, columns, rows))


def _is_per_sample(path: Path) -> bool:
    """Whether `path` is a per-sample file of the suite (its `format` says so)."""
    try:
        with np.load(path, allow_pickle=False) as npz:
            return "format" in npz.files and str(npz["format"]) == FORMAT
    except (OSError, ValueError, zipfile.BadZipFile, EOFError):
        return False


def check_output(path: Path, *, dataroots: Sequence[Path | str | None] = ()) -> None:
    """Refuse a per-sample path that would replace a file the suite did not write."""
    check_output_file(path, dataroots=dataroots)
    if path.exists() and read_marker(path.parent) != "tables" and not _is_per_sample(path):
        raise OutputError(
            "exists and is not a trajset-bench per-sample file; the suite replaces only its own files", path=path
        )


def read(path: Path, spec: TableSpec) -> list[RowErrors]:
    """The rows of a per-sample file of table `spec`; anything else is refused by name."""
    try:
        npz = np.load(path, allow_pickle=False)
    except FileNotFoundError:
        raise DataFormatError("per-sample file does not exist", path=path) from None
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        raise DataFormatError(f"not a per-sample .npz ({exc})", path=path) from None
    columns = [c for c, _ in spec.metrics]
    with npz:
        try:
            if "format" not in npz.files or "table" not in npz.files or str(npz["format"]) != FORMAT:
                raise DataFormatError(f"not a per-sample file: it has no format {FORMAT!r}", path=path)
            if str(npz["table"]) != spec.name:
                raise DataFormatError(
                    f"holds per-sample errors of table {str(npz['table'])!r}, not {spec.name}", path=path
                )
            missing = [c for c in (*ROW_KEY, "seed", "sample_id", *columns) if c not in npz.files]
            if missing:
                raise DataFormatError(f"not a per-sample file of {spec.name}: it lacks {', '.join(missing)}", path=path)
            arrays = {c: npz[c] for c in (*ROW_KEY, "seed", "sample_id", *columns)}
        except ValueError as exc:  # an object array, which allow_pickle=False refuses
            raise DataFormatError(f"unreadable array ({exc})", path=path) from None
    m = arrays["sample_id"].shape
    bad = [c for c, a in arrays.items() if a.shape != m or a.ndim != 1]
    if bad:
        raise DataFormatError(f"column {bad[0]} has shape {arrays[bad[0]].shape}, expected {m}", path=path)
    kinds = {**dict.fromkeys((*ROW_KEY, "sample_id"), "U"), "seed": "i", **dict.fromkeys(columns, "f")}
    wrong = [c for c, kind in kinds.items() if arrays[c].dtype.kind != kind and arrays[c].size]
    if wrong:
        raise DataFormatError(f"column {wrong[0]} holds {arrays[wrong[0]].dtype}, not the format's type", path=path)
    numbers = {c: arrays[c].astype(np.float64) for c in columns}
    for c, a in numbers.items():
        if not np.isfinite(a).all():
            raise DataFormatError(f"column {c} holds a non-finite value", path=path)
    groups: dict[tuple[str, ...], dict[int, list[int]]] = {}
    keys = zip(*(arrays[c].astype(str).tolist() for c in ROW_KEY), strict=True)
    for i, (k, s) in enumerate(zip(keys, arrays["seed"].tolist(), strict=True)):
        groups.setdefault(k, {}).setdefault(int(s), []).append(i)
    out = []
    for k, by_seed in groups.items():
        ids = None
        values: dict[str, list[NDArrayFloat]] = {c: [] for c in columns}
        for s, idx in by_seed.items():
            these = tuple(arrays["sample_id"][idx].astype(str).tolist())
            if len(set(these)) != len(these) or (ids is not None and these != ids):
                raise DataFormatError(
                    f"row {k[0]!r} on {k[2]} has repeated sample ids, or other samples than at its first seed, "
                    f"at seed {s}",
                    path=path,
                )
            ids = these
            for c in columns:
                values[c].append(numbers[c][idx])
        assert ids is not None
        key: RowKey = (k[0], k[1], k[2], k[3], k[4], k[5])
        out.append(RowErrors(key, tuple(by_seed), ids, {c: np.stack(v) for c, v in values.items()}))
    return out


def matches(errors: RowErrors, row: Mapping[str, str], columns: Sequence[str]) -> bool:
    """Whether the per-sample errors give the row's stored (formatted) numbers."""
    return all(FLOAT_FORMAT.format(errors.mean(c)) == row.get(c, "") for c in columns)


def intervals(
    rows: Sequence[RowErrors],
    columns: Sequence[str],
    *,
    resamples: int = DEFAULT_RESAMPLES,
    seed: int = DEFAULT_SEED,
) -> dict[RowKey, dict[str, Interval]]:
    """Each row's 95% bootstrap interval per column; rows of one block on the same samples
    share one `PairedBootstrap`, so the intervals are paired."""
    out: dict[RowKey, dict[str, Interval]] = {}
    groups: dict[tuple[tuple[str, ...], tuple[str, ...]], list[RowErrors]] = {}
    for r in rows:
        groups.setdefault((r.block, r.sorted_ids), []).append(r)
    for (_, ids), group in groups.items():
        boot = PairedBootstrap(len(ids), resamples=resamples, seed=seed)
        series = [r.aligned(c) for r in group for c in columns]
        reps = iter(boot.replicates_many(series))
        for r in group:
            out[r.key] = {c: percentile_interval(next(reps)) for c in columns}
    return out


def add_interval_columns(
    spec: TableSpec,
    text: str,
    rows: Sequence[RowErrors],
    *,
    resamples: int = DEFAULT_RESAMPLES,
    seed: int = DEFAULT_SEED,
) -> str:
    """A table CSV's `text` with `<metric>_ci_low` / `_ci_high` (95%, `intervals`) after its
    existing columns, which keep their text; a row without per-sample errors gets ''."""
    columns = [c for c, _ in spec.metrics]
    found = intervals(rows, columns, resamples=resamples, seed=seed)
    reader = csv.reader(io.StringIO(text))
    header = next(reader)
    extra = [name for c in columns for name in ci_columns(c)]
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow([*header, *extra])
    for values in reader:
        got = found.get(row_key(dict(zip(header, values, strict=True))), {})
        cells = [
            FLOAT_FORMAT.format(getattr(got[c], end)) if c in got else "" for c in columns for end in ("low", "high")
        ]
        writer.writerow([*values, *cells])
    return buf.getvalue()
