"""What both Argoverse 1.1 readers share: a sequence CSV's columns and the pyarrow options each
file is read with.

The per-file reader (`adapters.argoverse1`) and the batch reader (`adapters.argoverse1_batch`)
both parse with these options, so they live below both: neither reader imports the other's
privates.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any, Final

COLUMNS: Final = ("TIMESTAMP", "TRACK_ID", "OBJECT_TYPE", "X", "Y", "CITY_NAME")  # a sequence CSV's, in order


@dataclass(frozen=True)
class ArrowCsv:
    """pyarrow's CSV module and the options every sequence CSV is read with, built once per
    process (a forked worker inherits them).

    Attributes:
        pa: the `pyarrow` module.
        csv: the `pyarrow.csv` module.
        read_options: one thread per file (the streaming reader over the file's bytes, which
            is faster on a sequence-sized file than the threaded one and leaves the other cores
            to `--workers`).
        convert_options: the `COLUMNS` in that order, TIMESTAMP, X, Y as float64, the others
            dictionary-encoded as they are parsed (codes in order of first appearance); a cell
            that pandas reads as missing (its parser's `STR_NA_VALUES`: empty, `NA`, `nan`,
            `None`, ...) is null, so a float reads as NaN as in pandas and a null string sends
            the file to the diagnosing reader.
    """

    pa: Any
    csv: Any
    read_options: Any
    convert_options: Any


@functools.cache
def arrow_csv() -> ArrowCsv:
    """The `ArrowCsv` of this process (pyarrow is imported on first use, not with the module)."""
    import pyarrow as pa
    from pandas._libs.parsers import STR_NA_VALUES  # type: ignore[import-not-found]  # the set pandas reads as missing
    from pyarrow import csv as pacsv

    types = {"TIMESTAMP": pa.float64(), "X": pa.float64(), "Y": pa.float64()}
    types.update(dict.fromkeys(("TRACK_ID", "OBJECT_TYPE", "CITY_NAME"), pa.dictionary(pa.int32(), pa.string())))
    return ArrowCsv(
        pa=pa,
        csv=pacsv,
        read_options=pacsv.ReadOptions(use_threads=False),
        convert_options=pacsv.ConvertOptions(
            column_types=types,
            include_columns=list(COLUMNS),
            null_values=sorted(STR_NA_VALUES),
            strings_can_be_null=True,
        ),
    )
