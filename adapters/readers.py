"""Reading dataset files: the one place where a bad file becomes a one-line error naming it.

Every adapter reads its tables through these helpers, so each class of broken file is
refused the same way whichever dataset it belongs to:

- a path that is missing, or a folder where a file belongs (`require_file`);
- JSON that is not UTF-8, truncated or malformed, or not the container expected
  (`read_json`, `read_prediction_scenes`);
- a parquet / feather table without a column the reader uses, or with a column of the
  wrong type (`read_columns`: every column an adapter reads is listed there);
- arrays from pickles or JSON of the wrong shape or a non-numeric type (`float_array`).

Unlike the suite's own files (`bench.core.jsonio.read_json`), dataset JSON may spell NaN or
Infinity the way Python's `json` writes them: such values are read, and the coordinate rule
of the adapter that reads them (`bench.core.validate`) decides whether they are an error or a
missing frame.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any, Final, Literal

import numpy as np
import pandas as pd

from bench.core.errors import DataFormatError
from bench.core.jsonio import JsonType, check_fields
from bench.core.jsonio import json_kind as json_kind
from bench.core.jsonio import read_json as read_json_value
from bench.core.jsonio import require_file as require_file
from bench.core.typing import NDArrayFloat

ColumnKind = Literal["float", "int", "str", "bool"]
"""What a table column must hold: `float` admits integer columns too (read as float64)."""

CHALLENGE_TOKEN: Final = re.compile(r"[0-9a-f]{32}_[0-9a-f]{32}")
"""`{instance_token}_{sample_token}`: nuScenes tokens are 32 lowercase hex digits."""


def read_json(path: Path, *, dataset: str, what: str = "JSON file") -> Any:
    """The JSON value in the dataset file `path` (`bench.core.jsonio`, NaN tokens admitted)."""
    return read_json_value(path, what=what, dataset=dataset, allow_non_finite=True)


def check_records(
    records: Any, fields: Mapping[str, JsonType], *, what: str, dataset: str, path: Path
) -> list[dict[str, Any]]:
    """`records` (a parsed JSON table) when it is an array of objects holding `fields` of the
    right JSON types (`bench.core.jsonio.check_fields`: `float` is any JSON number, `int` an
    integer, a bool neither); else `DataFormatError` naming the file and the first bad record."""
    if not isinstance(records, list):
        raise DataFormatError(
            f"{what} holds a JSON {json_kind(records)}; expected an array of records", dataset=dataset, path=path
        )
    required = frozenset(fields)
    for i, rec in enumerate(records):
        if not isinstance(rec, dict):
            raise DataFormatError(
                f"{what}: record {i} is a JSON {json_kind(rec)}, expected an object", dataset=dataset, path=path
            )
        # every missing field at once, in its own words; then check_fields finds none missing
        if not required <= rec.keys():
            missing = ", ".join(sorted(required - rec.keys()))
            raise DataFormatError(f"{what}: record {i} lacks {missing}", dataset=dataset, path=path)
        check_fields(rec, fields, what=f"{what}: record {i}", dataset=dataset, path=path)
    return records


def read_prediction_scenes(path: Path, *, dataset: str) -> dict[str, list[str]]:
    """A nuScenes challenge split file: `{scene_name: ["{instance}_{sample}", ...]}`.

    Refuses, naming the file and the entry, anything but an object of arrays of
    `{instance}_{sample}` strings (two 32-hex-digit tokens).
    """
    data = read_json(path, dataset=dataset, what="prediction-scenes file")
    if not isinstance(data, dict):
        raise DataFormatError(
            f'holds a JSON {json_kind(data)}; expected an object {{scene_name: ["{{instance}}_{{sample}}", ...]}}',
            dataset=dataset,
            path=path,
        )
    for scene, tokens in data.items():
        if not isinstance(tokens, list):
            raise DataFormatError(
                f"scene {scene!r} maps to a JSON {json_kind(tokens)}, expected an array of "
                '"{instance}_{sample}" strings',
                dataset=dataset,
                path=path,
            )
        for i, token in enumerate(tokens):
            if not isinstance(token, str):
                raise DataFormatError(
                    f"scene {scene!r}, entry {i} is a JSON {json_kind(token)}, expected an "
                    '"{instance}_{sample}" string',
                    dataset=dataset,
                    path=path,
                )
            if not CHALLENGE_TOKEN.fullmatch(token):
                raise DataFormatError(
                    f"scene {scene!r}, entry {i}: token {token[:80]!r} is not "
                    '"{instance}_{sample}" (two 32-hex-digit tokens)',
                    dataset=dataset,
                    path=path,
                )
    return data


def _column_ok(dtype: Any, kind: ColumnKind) -> bool:
    import pyarrow as pa

    if pa.types.is_dictionary(dtype):
        dtype = dtype.value_type
    if kind == "float":
        return bool(pa.types.is_floating(dtype) or pa.types.is_integer(dtype))
    if kind == "int":
        return bool(pa.types.is_integer(dtype))
    if kind == "bool":
        return bool(pa.types.is_boolean(dtype))
    return bool(pa.types.is_string(dtype) or pa.types.is_large_string(dtype))


def read_table(path: Path, columns: Mapping[str, ColumnKind], *, dataset: str, what: str) -> Any:
    """The `columns` of the parquet or feather table `path` as a pyarrow Table, each checked
    for presence and type, and `int`, `bool` and `str` columns for null entries.

    Of a parquet file only the listed columns are read (it stores each column apart); a
    feather table is read whole and the listed columns kept.
    """
    import pyarrow as pa
    import pyarrow.feather as feather
    import pyarrow.parquet as pq

    require_file(path, dataset=dataset, what=what)
    try:
        if path.suffix == ".parquet":
            parquet = pq.ParquetFile(path)
            names = set(parquet.schema_arrow.names)  # built anew on every access
            present = [c for c in columns if c in names]
            table = parquet.read(columns=present, use_threads=False)
        else:
            # Read whole, as before (a feather's schema comes with its table here).
            table = feather.read_table(path)
            present = [c for c in columns if c in table.column_names]
            table = table.select(present)
    except (pa.ArrowException, OSError, ValueError) as exc:
        message = str(exc).replace(str(path), "the file").splitlines()[0] if str(exc) else type(exc).__name__
        raise DataFormatError(f"unreadable {what} ({message})", dataset=dataset, path=path) from None
    missing = [c for c in columns if c not in present]
    if missing:
        raise DataFormatError(
            f"{what} lacks column{'s' if len(missing) > 1 else ''} {', '.join(missing)}", dataset=dataset, path=path
        )
    for name, want in columns.items():
        dtype = table.schema.field(name).type
        if not _column_ok(dtype, want):
            raise DataFormatError(f"{what} column {name} holds {dtype}, expected {want}", dataset=dataset, path=path)
        if want != "float" and table.column(name).null_count:
            raise DataFormatError(
                f"{what} column {name} has {table.column(name).null_count} empty entries", dataset=dataset, path=path
            )
    return table


def read_columns(path: Path, columns: Mapping[str, ColumnKind], *, dataset: str, what: str) -> pd.DataFrame:
    """The `columns` of the parquet or feather table `path`, each checked for presence and type.

    `what` names the table in messages (`scenario parquet`). Integer columns read as `float`
    come back as float64; null entries in an `int`, `bool` or `str` column are refused (they
    have no value a reader could use).
    """
    table = read_table(path, columns, dataset=dataset, what=what)
    frame: pd.DataFrame = table.select(list(columns)).to_pandas()
    for name, want in columns.items():
        if want == "float":
            frame[name] = frame[name].astype(np.float64)
    return frame


def float_array(
    value: Any,
    shape: Sequence[int | None | tuple[int, ...]],
    *,
    what: str | Callable[[], str],
    dataset: str,
    path: Path,
) -> NDArrayFloat:
    """`value` as a float64 array of `shape` (None = any length, a tuple = one of those lengths).

    Raises `DataFormatError` naming `what` when `value` is ragged, not numeric (strings,
    booleans, None, objects) or of another shape. `what` may be a function that gives the
    name, called only for an error (a reader that names rows by a lookup does it only then).
    """
    if callable(what):
        try:
            return _float_array(value, shape, what="", dataset=dataset, path=path)
        except DataFormatError:
            return _float_array(value, shape, what=what(), dataset=dataset, path=path)
    return _float_array(value, shape, what=what, dataset=dataset, path=path)


def _float_array(
    value: Any, shape: Sequence[int | None | tuple[int, ...]], *, what: str, dataset: str, path: Path
) -> NDArrayFloat:
    try:
        arr = np.asarray(value)
    except ValueError:  # numpy refuses ragged nested lists
        raise DataFormatError(f"{what} is a ragged array", dataset=dataset, path=path) from None
    if arr.dtype.kind not in "iuf":
        raise DataFormatError(f"{what} is not numeric (holds {arr.dtype})", dataset=dataset, path=path)
    ok = arr.ndim == len(shape) and all(
        s is None or (arr.shape[i] in s if isinstance(s, tuple) else arr.shape[i] == s) for i, s in enumerate(shape)
    )
    if not ok:
        parts = ["N" if s is None else "|".join(map(str, s)) if isinstance(s, tuple) else str(s) for s in shape]
        want = "(" + ", ".join(parts) + ("," if len(parts) == 1 else "") + ")"
        raise DataFormatError(f"{what} has shape {arr.shape}, expected {want}", dataset=dataset, path=path)
    return np.asarray(arr, dtype=np.float64)
