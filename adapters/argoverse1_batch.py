"""Many Argoverse 1.1 forecasting CSVs read at once: one pyarrow parse of their rows, then
the gridding, the agent's checks and every track's headings vectorised over the whole batch.

pyarrow's CSV reader costs about 165 us a call before it reads a byte, and each numpy step of
the per-file reader costs microseconds whatever its size: on an 80 KB sequence those fixed
costs were most of the time. Here they are paid once per batch.

The files' rows are parsed as one CSV, a boundary row between two files (`_parse`). A file
comes back as None, for the caller to read alone with `adapters.argoverse1.read_sequence`
(which gives the same Sample or names the file and the problem), unless it is plainly well
formed: the exact header; no quote; no null, no non-finite value and no X / Y beyond the
coordinate limit; timestamps in order and never zero (np.unique may keep either sign of a
zero); at least the protocol's frames; exactly one AGENT track, whose first row says AGENT and
which is observed on every protocol frame; a known city where maps are present. Every file of a
batch pyarrow cannot parse comes back as None. The Samples are bit for bit those of the
per-file reader (`tests/adapters/test_argoverse1_batch.py`: the embedded and real files, and batches
mixing good files with every kind of damaged one).
"""

from __future__ import annotations

import functools
import threading
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Final

import numpy as np

from adapters.argoverse1_csv import COLUMNS, arrow_csv
from bench.core.kinematics import headings_from_positions_batch
from bench.core.protocols import Protocol
from bench.core.typing import NDArrayBool, NDArrayFloat
from bench.core.validate import MAX_ABS_COORD_M

HEADER: Final = (",".join(COLUMNS) + "\n").encode()


def one_frame_velocity(xy: NDArrayFloat, hz: float) -> NDArrayFloat:
    """(..., H, 2) velocities, m/s: each frame's difference from the one before, times the rate
    `hz`; 0 at the first frame."""
    velocity = np.zeros_like(xy)
    velocity[..., 1:, :] = (xy[..., 1:, :] - xy[..., :-1, :]) * hz
    return velocity


@dataclass(frozen=True)
class GriddedSequence:
    """One sequence's sample fields, on the protocol's frames (arrays may be views into the
    batch's arrays; positions city-frame metres, headings radians, velocities m/s).

    Attributes:
        agent_id: TRACK_ID of the AGENT track.
        city: CITY_NAME of the file's first row.
        timestamp_s: TIMESTAMP of the present (last observed) frame, seconds.
        track_xy: (1 + M, H, 2) the agent's history, then each neighbour seen in the history
            (TRACK_ID order); 0 where a frame is missing.
        track_valid: (1 + M, H) which of those frames are observed.
        track_heading: (1 + M, H) their headings (`headings_from_positions_batch`).
        history_velocity: (H, 2) the agent's one-frame differences times the rate (row 0 is 0).
        future_xy: (T, 2) the agent's future positions.
        future_valid: (T,) all True (a batch file has every agent frame).
        neighbour_ids: the M neighbours' TRACK_IDs.
        neighbour_types: their OBJECT_TYPEs (each track's first row).
    """

    agent_id: str
    city: str
    timestamp_s: float
    track_xy: NDArrayFloat
    track_valid: NDArrayBool
    track_heading: NDArrayFloat
    history_velocity: NDArrayFloat
    future_xy: NDArrayFloat
    future_valid: NDArrayBool
    neighbour_ids: tuple[str, ...]
    neighbour_types: tuple[str, ...]


def read_batch(
    datas: Sequence[bytes], protocol: Protocol, cities: tuple[str, ...] | None
) -> list[GriddedSequence | None]:
    """Each file's `GriddedSequence` from its bytes, or None where it must be read alone.

    Args:
        datas: the files' bytes, in order.
        protocol: cuts the history (H frames) and future (T frames); its stride gives headings.
        cities: the CITY_NAMEs a file may name (maps present), or None for any.
    """
    out: list[GriddedSequence | None] = [None] * len(datas)
    files = [i for i, d in enumerate(datas) if d.startswith(HEADER) and b'"' not in d]
    if not files:
        return out
    table = _parse([datas[i] for i in files])
    if table is None:
        return out
    for k, seq in enumerate(_grid(table, len(files), protocol, cities)):
        out[files[k]] = seq
    return out


# Between two files' rows: a row whose TRACK_ID no sequence has (were one to, the count of
# boundaries would be off and the batch read file by file), so each file's rows are those
# between two boundaries whatever its lines hold.
BOUNDARY_ID: Final = "trajset-bench:file-boundary"
_BOUNDARY: Final = f"\n0,{BOUNDARY_ID},{BOUNDARY_ID},0,0,{BOUNDARY_ID}\n".encode()


def _parse(datas: list[bytes]) -> Any:
    """The files' rows, with a boundary row between files, as one pyarrow table (one chunk per
    column), or None where pyarrow cannot read them all.

    pyarrow reads them as the per-file reader does, but with quoting off, so that no line can
    change how another is read (an open quote would): each file's rows come out as they would
    alone. The files hold no quote (`read_batch` leaves those out). OBJECT_TYPE and CITY_NAME
    are plain strings here (a dictionary costs more than the few lookups `_grid` makes).
    """
    arrow = arrow_csv()
    body = _joined(datas)
    # one block for the whole batch: one dictionary, no chunks to unify
    read_options = arrow.csv.ReadOptions(use_threads=False, block_size=len(body) + 1)
    try:
        table = arrow.csv.open_csv(
            arrow.pa.BufferReader(arrow.pa.py_buffer(body)),
            read_options=read_options,
            parse_options=arrow.csv.ParseOptions(quote_char=False),
            convert_options=_convert_options(),
        ).read_all()
    except (arrow.pa.ArrowException, ValueError):
        return None
    if table.num_rows == 0:
        return None
    if table.column(0).num_chunks != 1:
        table = table.unify_dictionaries().combine_chunks()
    return table


_scratch = threading.local()


def _joined(datas: list[bytes]) -> memoryview:
    """`HEADER`, then the files' rows with `_BOUNDARY` between files, written into this thread's
    scratch buffer (kept between batches and grown as needed: a fresh buffer of a batch's size
    costs a page fault every 4 KB, about a tenth of the parse). Valid until the next call; the
    table pyarrow parses from it holds copies of the values, not views of the bytes."""
    size = len(HEADER) + sum(len(d) - len(HEADER) for d in datas) + len(_BOUNDARY) * (len(datas) - 1)
    buffer: bytearray | None = getattr(_scratch, "buffer", None)
    if buffer is None or len(buffer) < size:
        buffer = bytearray(max(size, 2 * len(buffer) if buffer is not None else size))
        _scratch.buffer = buffer
    view = memoryview(buffer)
    view[: len(HEADER)] = HEADER
    at = len(HEADER)
    for i, data in enumerate(datas):
        if i:
            view[at : at + len(_BOUNDARY)] = _BOUNDARY
            at += len(_BOUNDARY)
        rows = len(data) - len(HEADER)
        view[at : at + rows] = memoryview(data)[len(HEADER) :]
        at += rows
    return view[:at]


@functools.cache
def _convert_options() -> Any:
    """The per-file reader's pyarrow conversion options, with OBJECT_TYPE and CITY_NAME as
    plain strings."""
    arrow = arrow_csv()
    options = arrow.convert_options
    types = dict(zip(options.column_types.keys(), options.column_types.values(), strict=True))
    types.update(dict.fromkeys(("OBJECT_TYPE", "CITY_NAME"), arrow.pa.string()))
    return arrow.csv.ConvertOptions(
        column_types=types,
        include_columns=options.include_columns,
        null_values=options.null_values,
        strings_can_be_null=True,
    )


def _grid(table: Any, n_files: int, protocol: Protocol, cities: tuple[str, ...] | None) -> list[GriddedSequence | None]:
    """Every file's `GriddedSequence` from the batch table (`n_files` files' rows, in order,
    between boundary rows)."""
    import pyarrow.compute as pc

    ts_col, track_col, type_col, x_col, y_col, city_col = (c.chunk(0) for c in table.columns)
    track_names = track_col.dictionary.to_numpy(zero_copy_only=False)
    indices = track_col.indices
    track_code = (indices.fill_null(0) if indices.null_count else indices).to_numpy()  # a null's row is bad
    boundary_code = np.flatnonzero(track_names == BOUNDARY_ID)
    if boundary_code.size:
        is_boundary = track_code == boundary_code[0]
        if indices.null_count:
            is_boundary &= indices.is_valid().to_numpy(zero_copy_only=False)
    else:
        is_boundary = np.zeros(track_code.size, dtype=bool)
    file_of_row = np.cumsum(is_boundary)
    if int(file_of_row[-1]) != n_files - 1:
        return [None] * n_files
    timestamp = ts_col.to_numpy(zero_copy_only=False)
    x = x_col.to_numpy(zero_copy_only=False)
    y = y_col.to_numpy(zero_copy_only=False)

    # rows the batch does not read: a file holding one is read alone
    with np.errstate(invalid="ignore"):
        bad_row = ~((np.abs(x) <= MAX_ABS_COORD_M) & (np.abs(y) <= MAX_ABS_COORD_M) & np.isfinite(timestamp))
        bad_row |= timestamp == 0.0
        # timestamps out of order (within a file: a boundary row's 0 is not compared)
        bad_row[1:] |= (timestamp[1:] < timestamp[:-1]) & ~is_boundary[:-1]
    for col in (ts_col, track_col, type_col, city_col):
        if col.null_count:
            bad_row |= col.is_null().to_numpy(zero_copy_only=False)
    bad_row &= ~is_boundary
    bad_file = np.bincount(file_of_row[bad_row], minlength=n_files) > 0
    bad_file |= np.bincount(file_of_row[~is_boundary], minlength=n_files) == 0  # no row
    keep = ~(bad_file[file_of_row] | is_boundary)
    is_agent_row = pc.fill_null(pc.equal(type_col, "AGENT"), False).to_numpy(zero_copy_only=False)
    row_of = keep.nonzero()[0]  # each kept row's row in the table
    if row_of.size < keep.size:
        file_of_row, timestamp, x, y, track_code, is_agent_row = (
            a[keep] for a in (file_of_row, timestamp, x, y, track_code, is_agent_row)
        )
    n_rows = file_of_row.size
    if n_rows == 0:
        return [None] * n_files
    present = ~bad_file  # files with rows left
    file_start = np.searchsorted(file_of_row, np.arange(n_files))

    # tracks: one per (file, TRACK_ID), numbered by file, then TRACK_ID in str order
    n_names = track_names.size
    order = track_names.argsort(kind="stable")
    rank = np.empty(n_names, dtype=np.int64)
    rank[order] = np.arange(n_names)
    slot = file_of_row * n_names + rank[track_code]
    occupied = np.zeros(n_files * n_names, dtype=bool)
    occupied[slot] = True
    track_slot = occupied.nonzero()[0]
    track_of_row = (np.cumsum(occupied) - 1)[slot]
    n_tracks = track_slot.size
    track_file = track_slot // n_names
    track_name = track_names[order[track_slot % n_names]]
    first_row = np.full(n_tracks, n_rows, dtype=np.int64)
    np.minimum.at(first_row, track_of_row, np.arange(n_rows))
    first_is_agent = is_agent_row[first_row]

    # frames: each file's distinct timestamps in order (rows are in order: checked above)
    new_time = np.empty(n_rows, dtype=bool)
    new_time[0] = True
    np.not_equal(timestamp[1:], timestamp[:-1], out=new_time[1:])
    new_time[1:] |= file_of_row[1:] != file_of_row[:-1]
    time_of_row = np.cumsum(new_time) - 1
    time_first_row = new_time.nonzero()[0]
    first_time = np.zeros(n_files, dtype=np.int64)
    first_time[present] = time_of_row[file_start[present]]
    n_times = np.bincount(file_of_row[time_first_row], minlength=n_files)
    frame = time_of_row - first_time[file_of_row]

    h, needed = protocol.history_steps, protocol.history_steps + protocol.future_steps
    ok_file = present & (n_times >= needed)
    cell = track_of_row * needed + frame
    gx, gy = np.zeros(n_tracks * needed), np.zeros(n_tracks * needed)
    valid = np.zeros(n_tracks * needed, dtype=bool)
    if (frame < needed).all():
        gx[cell], gy[cell], valid[cell] = x, y, True
    else:
        used = frame < needed
        gx[cell[used]], gy[cell[used]], valid[cell[used]] = x[used], y[used], True
    grid = np.stack((gx.reshape(n_tracks, needed), gy.reshape(n_tracks, needed)), axis=-1)
    valid = valid.reshape(n_tracks, needed)

    # the AGENT track: the only track of its file with an AGENT row, whose first row says AGENT
    # and which is observed on every protocol frame
    has_agent_row = np.zeros(n_tracks, dtype=bool)
    has_agent_row[track_of_row[is_agent_row]] = True
    ok_file &= np.bincount(track_file[has_agent_row], minlength=n_files) == 1
    agent = np.zeros(n_files, dtype=np.int64)
    agent[track_file[has_agent_row]] = has_agent_row.nonzero()[0]
    ok_file &= first_is_agent[agent] & valid[agent].all(axis=1)
    file_city: list[str] = [""] * n_files
    for f, name in zip(
        present.nonzero()[0].tolist(), _strings(city_col.take(row_of[file_start[present]])), strict=True
    ):
        file_city[f] = name
        if cities is not None and name not in cities:
            ok_file[f] = False

    # per file: the agent, then every other track seen in the history, in TRACK_ID order
    is_agent = np.zeros(n_tracks, dtype=bool)
    is_agent[agent[ok_file]] = True
    picked = ((valid[:, :h].any(axis=1) | is_agent) & ok_file[track_file]).nonzero()[0]
    picked = picked[np.argsort(track_file[picked] * 2 + ~is_agent[picked], kind="stable")]
    track_xy = grid[picked, :h]
    track_valid = valid[picked, :h]
    headings = headings_from_positions_batch(track_xy, track_valid, protocol.stride_steps)
    offsets = np.concatenate(([0], np.cumsum(np.bincount(track_file[picked], minlength=n_files)))).tolist()

    agents_ok = agent[ok_file]
    velocity = one_frame_velocity(grid[agents_ok, :h], protocol.hz)
    future_xy = grid[agents_ok, h:needed]
    future_valid = valid[agents_ok, h:needed]
    present_time = timestamp[time_first_row[first_time[ok_file] + h - 1]].tolist()
    names = track_name[picked].tolist()
    types = _strings(type_col.take(row_of[first_row[picked]]))

    out: list[GriddedSequence | None] = [None] * n_files
    for j, f in enumerate(ok_file.nonzero()[0].tolist()):
        a, b = offsets[f], offsets[f + 1]
        out[f] = GriddedSequence(
            agent_id=names[a],
            city=file_city[f],
            timestamp_s=present_time[j],
            track_xy=track_xy[a:b],
            track_valid=track_valid[a:b],
            track_heading=headings[a:b],
            history_velocity=velocity[j],
            future_xy=future_xy[j],
            future_valid=future_valid[j],
            neighbour_ids=tuple(names[a + 1 : b]),
            neighbour_types=tuple(types[a + 1 : b]),
        )
    return out


def _strings(column: Any) -> list[str]:
    """A pyarrow string array as a list of `str` (through numpy: many times faster than
    `to_pylist` on these)."""
    return list(column.to_numpy(zero_copy_only=False).tolist())
