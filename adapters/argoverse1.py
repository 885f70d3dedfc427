"""Argoverse 1.1 motion forecasting: our own reader (the Argoverse 1 API is not on PyPI).

Layout (FORMATS.md 1.1): `<root>/{train,val,test_obs}/data/<n>.csv`, or a lone
`<root>/data/` folder (the official forecasting sample), read as split `sample`. Maps are
optional (`<root>/map_files/`, see `adapters.argoverse1_map`): trajectory-only work runs
without them.

Each CSV is one 5 s sequence at 10 Hz; the `AGENT` track is predicted from frames 0..19
(frame 19 is the present) over frames 20..49. Positions are city-frame metres. Only
centroids are given, so headings come from 0.5 s displacements (SPEC 2.2) and boxes are
imputed as 4.5 m x 2.0 m.
"""

from __future__ import annotations

import functools
import os
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Final

import numpy as np
import pandas as pd

from adapters.argoverse1_batch import GriddedSequence, one_frame_velocity, read_batch
from adapters.argoverse1_csv import COLUMNS, arrow_csv
from adapters.argoverse1_map import load_city_map
from adapters.base import DatasetAdapter
from adapters.readers import require_file
from bench.core.drivable import DrivableRaster
from bench.core.errors import DataFormatError, MissingDataError
from bench.core.kinematics import finite_difference_state, headings_from_positions_batch
from bench.core.protocols import ARGOVERSE1, Protocol
from bench.core.schema import MapGeometry, MapRef, Sample
from bench.core.typing import NDArrayAny, NDArrayBool, NDArrayFloat, NDArrayInt
from bench.core.validate import MAX_ABS_COORD_M, bad_coordinate_rows, check_coordinates

IMPUTED_SIZE_M: Final = np.array([4.5, 2.0])
CITIES: Final = ("PIT", "MIA")


def _numeric_column(df: pd.DataFrame, col: str, path: Path) -> NDArrayFloat:
    """Column `col` as float64: empty cells and NaN / inf spellings (also `1e999`) read as
    non-finite values, for the coordinate rule to judge; any other text is an error."""
    values = pd.to_numeric(df[col], errors="coerce").to_numpy(np.float64)
    raw = df[col].to_numpy()
    for i in np.flatnonzero(np.isnan(values) & pd.notna(raw)):
        try:
            values[i] = float(str(raw[i]))
        except ValueError:
            raise DataFormatError(
                f"non-numeric {col} {str(raw[i])[:40]!r} on data row {i + 1}", dataset="argoverse1", path=path
            ) from None
    return values


def read_sequence_csv(path: Path) -> pd.DataFrame:
    """Read and validate one forecasting CSV; errors name the file and the problem.

    X and Y may hold NaN / inf (the caller applies the coordinate rule per track); a
    TIMESTAMP must be a finite number, since timestamps define the frames of every track.
    """
    require_file(path, dataset="argoverse1", what="sequence CSV")
    try:
        # round_trip: the correctly rounded double of each decimal, as pyarrow's fast path and
        # float() give it (pandas' default parser is off by one ulp on a few percent of values)
        df = pd.read_csv(
            path, dtype={"TRACK_ID": str, "OBJECT_TYPE": str, "CITY_NAME": str}, float_precision="round_trip"
        )
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError, ValueError) as exc:
        raise DataFormatError(f"malformed CSV ({exc})".splitlines()[0], dataset="argoverse1", path=path) from None
    except OSError as exc:
        raise DataFormatError(
            f"cannot read the sequence CSV ({exc.strerror})", dataset="argoverse1", path=path
        ) from None
    missing = [c for c in COLUMNS if c not in df.columns]
    if missing:
        raise DataFormatError(f"CSV lacks column(s) {', '.join(missing)}", dataset="argoverse1", path=path)
    if df.empty:
        raise DataFormatError("the CSV has a header but no data rows", dataset="argoverse1", path=path)
    for col in ("TRACK_ID", "OBJECT_TYPE", "CITY_NAME"):
        if df[col].isna().any():
            row = int(np.flatnonzero(df[col].isna().to_numpy())[0])
            raise DataFormatError(f"empty {col} on data row {row + 1}", dataset="argoverse1", path=path)
    for col in ("TIMESTAMP", "X", "Y"):
        df[col] = _numeric_column(df, col, path)
    check_coordinates(
        df[["TIMESTAMP"]].to_numpy(),
        what="TIMESTAMP column",
        rows=np.arange(1, len(df) + 1),
        columns=("TIMESTAMP",),
        dataset="argoverse1",
        path=path,
        limit=np.inf,
    )
    if (df["OBJECT_TYPE"] == "AGENT").groupby(df["TRACK_ID"]).any().sum() != 1:
        raise DataFormatError("expected exactly one AGENT track", dataset="argoverse1", path=path)
    return df


@dataclass(frozen=True)
class SequenceColumns:
    """One forecasting CSV's rows as arrays, in file order (what `iter_scene` grids).

    Attributes:
        timestamp: (R,) TIMESTAMP, seconds, finite.
        track: (R,) each row's index into `track_ids`.
        track_ids: the TRACK_IDs, sorted (the order of pandas' `groupby(sort=True)`).
        track_types: each track's OBJECT_TYPE on its first row.
        is_agent: (R,) whether the row's OBJECT_TYPE is `AGENT`.
        xy: (R, 2) X, Y city-frame metres; NaN / inf where the file says so.
        city: CITY_NAME of the first row.
    """

    timestamp: NDArrayFloat
    track: NDArrayInt
    track_ids: tuple[str, ...]
    track_types: tuple[str, ...]
    is_agent: NDArrayBool
    xy: NDArrayFloat
    city: str


def _columns(
    timestamp: NDArrayFloat,
    track_codes: NDArrayInt,
    track_values: NDArrayAny,
    type_codes: NDArrayInt,
    type_values: NDArrayAny,
    xy: NDArrayFloat,
    city: str,
) -> SequenceColumns:
    """`SequenceColumns` from factorised string columns: codes into their distinct values, given
    as (n,) object arrays of `str`."""
    n_tracks = track_values.size
    order = track_values.argsort(kind="stable")  # str comparisons, as sorted() and pandas' groupby
    rank = np.empty(n_tracks, dtype=np.int64)
    rank[order] = np.arange(n_tracks)
    first = _first_rows(track_codes, n_tracks)
    kinds = type_values.tolist()
    return SequenceColumns(
        timestamp=timestamp,
        track=rank[track_codes],
        track_ids=tuple(track_values[order].tolist()),
        track_types=tuple(type_values[type_codes[first[order]]].tolist()),
        is_agent=type_codes == (kinds.index("AGENT") if "AGENT" in kinds else -1),
        xy=xy,
        city=city,
    )


def _first_rows(codes: NDArrayInt, n_codes: int) -> NDArrayInt:
    """(n_codes,) the first row of each code 0..n_codes-1, for codes that all occur in `codes`.

    Codes numbered in order of first appearance (pyarrow's dictionary columns, pandas'
    `factorize`) first occur where the running maximum grows: one pass. Those places hold
    strictly increasing codes in [0, n_codes), so there are n_codes of them exactly when the
    numbering is by first appearance; any other numbering takes a stable sort instead.
    """
    grows = np.empty(codes.size, dtype=bool)
    grows[:1] = True
    np.greater(codes[1:], np.maximum.accumulate(codes)[:-1], out=grows[1:])
    first = grows.nonzero()[0]
    if first.size == n_codes:
        return first
    return np.asarray(np.unique(codes, return_index=True)[1], dtype=np.int64)


def _read_with_pyarrow(path: Path) -> SequenceColumns | None:
    """The fast path: pyarrow's CSV reader and vectorised columns, no pandas call. It returns None for
    any file that is not plainly well formed (a parse error, a missing column, an empty or NA-like
    string, a non-finite TIMESTAMP, not exactly one AGENT track) so that `read_sequence_csv` reads
    it again and says exactly what is wrong."""
    arrow = arrow_csv()
    try:
        data = arrow.pa.BufferReader(path.read_bytes())
        table = arrow.csv.open_csv(
            data, read_options=arrow.read_options, convert_options=arrow.convert_options
        ).read_all()
    except (arrow.pa.ArrowException, OSError, KeyError, ValueError):
        return None
    rows = table.num_rows
    if rows == 0:
        return None
    if table.column(0).num_chunks != 1:  # a file beyond one block (1 MB): one dictionary per column
        table = table.unify_dictionaries().combine_chunks()
    ts_col, track_col, type_col, x_col, y_col, city_col = (c.chunk(0) for c in table.columns)
    if ts_col.null_count or track_col.null_count or type_col.null_count or city_col.null_count:
        return None  # a missing TIMESTAMP, or a string pandas reads as missing: let it say so
    timestamp = ts_col.to_numpy()
    if not np.isfinite(timestamp).all():
        return None
    xy = np.empty((rows, 2), dtype=np.float64)
    xy[:, 0] = x_col.to_numpy(zero_copy_only=False)
    xy[:, 1] = y_col.to_numpy(zero_copy_only=False)
    out = _columns(
        timestamp,
        track_col.indices.to_numpy().astype(np.int64),
        track_col.dictionary.to_numpy(zero_copy_only=False),
        type_col.indices.to_numpy().astype(np.int64),
        type_col.dictionary.to_numpy(zero_copy_only=False),
        xy,
        city_col[0].as_py(),
    )
    agent_tracks = out.track[out.is_agent]
    if agent_tracks.size == 0 or (agent_tracks != agent_tracks[0]).any():
        return None
    return out


def read_sequence(path: Path) -> SequenceColumns:
    """Read and validate one forecasting CSV: pyarrow's reader for a well-formed file,
    `read_sequence_csv` (pandas, with errors naming the file, row and problem) otherwise."""
    fast = _read_with_pyarrow(path)
    if fast is not None:
        return fast
    df = read_sequence_csv(path)
    track_codes, track_values = pd.factorize(df["TRACK_ID"], sort=False)
    type_codes, type_values = pd.factorize(df["OBJECT_TYPE"], sort=False)
    return _columns(
        df["TIMESTAMP"].to_numpy(np.float64),
        track_codes.astype(np.int64),
        np.array([str(v) for v in track_values], dtype=object),
        type_codes.astype(np.int64),
        np.array([str(v) for v in type_values], dtype=object),
        df[["X", "Y"]].to_numpy(np.float64),
        str(df["CITY_NAME"].iloc[0]),
    )


BATCH_FILES: Final = 64  # files parsed together: pyarrow's fixed cost per call is paid once for them
BATCH_BYTES: Final = 4 << 20  # and at most about this much CSV in memory at once


class Argoverse1Adapter(DatasetAdapter):
    """Argoverse 1.1 forecasting sequences as agent-centric samples (one per CSV)."""

    name = "argoverse1"
    splits = ("train", "val", "test_obs", "sample")
    pool_chunk_scenes = 4 * BATCH_FILES  # a `--workers` task: a few batches, to amortise its round trip
    submission_format = None
    default_flavour = "paper"
    embedded = True
    open_options = frozenset()

    def __init__(self, dataroot: Path | str, split: str | None = None, protocol: Protocol = ARGOVERSE1) -> None:
        self._protocol = protocol
        super().__init__(dataroot, split)
        if self.split == "test_obs":
            raise MissingDataError(
                "test_obs has no future to score (ground truth is hidden); use train, val or sample",
                dataset=self.name,
                path=self.dataroot / "test_obs",
            )

    @property
    def protocol(self) -> Protocol:
        """`ARGOVERSE1` (10 Hz, 2 s observed incl. the present, 3 s future) unless another was given."""
        return self._protocol

    def available_splits(self) -> tuple[str, ...]:
        """`train`, `val`, `test_obs` where `<split>/data/` exists; a lone `<root>/data/` is split `sample`."""
        found = tuple(s for s in self.splits[:3] if (self.dataroot / s / "data").is_dir())
        if not found and (self.dataroot / "data").is_dir():
            return ("sample",)
        return found

    def _data_dir(self) -> Path:
        return self.dataroot / "data" if self.split == "sample" else self.dataroot / self.split / "data"

    @functools.cached_property
    def _folder(self) -> Path:
        """`_data_dir()`, built once (path arithmetic costs more than a small file's parsing step)."""
        return self._data_dir()

    def split_folder(self) -> Path:
        """The folder of the split's sequence CSVs: `<root>/<split>/data`, or `<root>/data` for `sample`."""
        return self._data_dir()

    def extra_source_files(self) -> list[Path]:
        """The map files, whose presence gives the samples their map reference."""
        return sorted(p for p in self.map_dir.iterdir() if p.is_file()) if self.map_dir is not None else []

    def no_samples_hint(self) -> str:
        """Here a split comes out empty only when its data folder holds no sequence CSV."""
        return "no sequence CSV in the folder"

    def scene_ids(self) -> list[str]:
        """CSV stems of the split's data folder: numeric names in numeric order, then any others by name."""
        # one scandir, no Path per file: Path.glob and .stem took 0.15 s on 40,000 files, a
        # serial step ahead of a `--workers` pool; the names `glob("*.csv")` gives, stemmed as
        # `Path.stem` does (".csv" alone has no suffix)
        try:
            with os.scandir(self._data_dir()) as entries:
                names = [e.name for e in entries if e.name.endswith(".csv")]
        except (FileNotFoundError, NotADirectoryError, PermissionError):
            names = []
        stems = [n if n == ".csv" else n[:-4] for n in names]
        return sorted(stems, key=lambda s: (0, int(s), s) if s.isdigit() else (1, 0, s))

    @property
    def has_maps(self) -> bool:
        """Whether `map_files/` is present: the maps are optional, and without them no sample has a map."""
        return self.map_dir is not None

    @functools.cached_property
    def map_dir(self) -> Path | None:
        """`<root>/map_files` (or `<root>/../map_files`) when present."""
        for candidate in (self.dataroot / "map_files", self.dataroot.parent / "map_files"):
            if candidate.is_dir():
                return candidate
        return None

    def iter_scene(self, scene_id: str) -> Iterator[Sample]:
        """The one sample of `<scene_id>.csv`: the AGENT track in city-frame metres, present at the last observed
        frame, headings from 0.5 s displacements, boxes imputed as 4.5 m x 2.0 m."""
        yield self._sample(scene_id, self._grid_alone(scene_id))

    def read_scenes(self, scene_ids: Sequence[str]) -> Iterator[tuple[str, list[Sample]]]:
        """Each scene's sample, as `iter_scene` gives it, from batches of files parsed and gridded
        together (`adapters.argoverse1_batch`); a file the batch cannot read is read alone, in its
        turn, and its error raised there."""
        cities = CITIES if self.map_dir is not None else None
        chunk: list[str] = []
        datas: list[bytes] = []
        size = 0
        for i, scene_id in enumerate(scene_ids):
            try:
                datas.append((self._folder / f"{scene_id}.csv").read_bytes())
            except OSError:
                datas.append(b"")  # read alone, which names the file and the problem
            chunk.append(scene_id)
            size += len(datas[-1])
            if len(chunk) < BATCH_FILES and size < BATCH_BYTES and i + 1 < len(scene_ids):
                continue
            for sid, gridded in zip(chunk, read_batch(datas, self.protocol, cities), strict=True):
                if gridded is None:
                    yield sid, list(self.iter_scene(sid))
                else:
                    self.note_bad_neighbour_frames(sid, 0)
                    yield sid, [self._sample(sid, gridded)]
            chunk, datas, size = [], [], 0

    def _grid_alone(self, scene_id: str) -> GriddedSequence:
        """`<scene_id>.csv` read and gridded on its own (`read_sequence`), any file: a neighbour's
        bad X / Y drops that row (counted in the bad-neighbour-frame note), and everything else
        wrong is an error naming the file."""
        path = self._folder / f"{scene_id}.csv"
        seq = read_sequence(path)
        p = self.protocol
        times = np.unique(seq.timestamp)
        needed = p.history_steps + p.future_steps
        if times.size < needed:
            raise DataFormatError(
                f"{times.size} timestamps, the protocol needs {needed} ({p.history_steps} observed + {p.future_steps} future)",
                dataset=self.name,
                path=path,
            )
        city = seq.city
        if self.map_dir is not None and city not in CITIES:
            raise DataFormatError(
                f"CITY_NAME {city[:40]!r} is not one of {', '.join(CITIES)}", dataset=self.name, path=path
            )
        h = p.history_steps
        frame = np.searchsorted(times, seq.timestamp)
        # (track, frame) positions, 0 where a track has no good row; `valid` says which are observed
        grid = np.zeros((len(seq.track_ids), times.size, 2))
        valid = np.zeros(grid.shape[:2], dtype=bool)
        # The AGENT track is predicted: a bad X / Y on one of its frames is an error naming the
        # row. In any other track the row is dropped (that frame reads as missing) and counted.
        # (The max of |X|, |Y| is NaN where any is NaN: the test is False for every bad file.)
        if np.abs(seq.xy).max() <= MAX_ABS_COORD_M:
            grid[seq.track, frame] = seq.xy
            valid[seq.track, frame] = True
            bad_neighbour_frames = 0
        else:
            bad = bad_coordinate_rows(seq.xy)
            used = seq.is_agent & (frame < needed)
            if bad[used].any():
                agent_rows = np.flatnonzero(seq.is_agent)
                check_coordinates(
                    seq.xy[used],
                    what=f"AGENT track {seq.track_ids[seq.track[agent_rows[0]]]}",
                    rows=[f"{i + 1} (frame {f})" for i, f in zip(np.flatnonzero(used), frame[used], strict=True)],
                    columns=("X", "Y"),
                    dataset=self.name,
                    path=path,
                )
            good = ~bad
            grid[seq.track[good], frame[good]] = seq.xy[good]
            valid[seq.track[good], frame[good]] = True
            bad_neighbour_frames = int((bad & ~seq.is_agent).sum())
        self.note_bad_neighbour_frames(scene_id, bad_neighbour_frames)
        if "AGENT" not in seq.track_types:
            raise DataFormatError("the AGENT track's first row has another OBJECT_TYPE", dataset=self.name, path=path)
        agent = seq.track_types.index("AGENT")
        avalid = valid[agent]
        if not avalid[:needed].all():
            raise DataFormatError("the AGENT track has missing frames", dataset=self.name, path=path)
        # the agent (row 0) and every neighbour seen in the history, with their headings in one
        # batched pass (each track's are its own: the same floats as alone)
        valid_h = valid[:, :h]
        seen = valid_h.any(axis=1)
        seen[agent] = False
        others = np.flatnonzero(seen)
        tracks = np.concatenate(([agent], others))
        track_xy = grid[tracks, :h]
        other_ids = others.tolist()
        return GriddedSequence(
            agent_id=seq.track_ids[agent],
            city=city,
            timestamp_s=float(times[h - 1]),
            track_xy=track_xy,
            track_valid=valid_h[tracks],
            track_heading=headings_from_positions_batch(track_xy, valid_h[tracks], p.stride_steps),
            history_velocity=one_frame_velocity(track_xy[0], p.hz),
            future_xy=grid[agent, h:needed],
            future_valid=avalid[h:needed],
            neighbour_ids=tuple(map(seq.track_ids.__getitem__, other_ids)),
            neighbour_types=tuple(map(seq.track_types.__getitem__, other_ids)),
        )

    def _sample(self, scene_id: str, seq: GriddedSequence) -> Sample:
        """The Sample of a gridded sequence (`_grid_alone` or a batch's)."""
        p = self.protocol
        h = p.history_steps
        hist_xy, heading, hist_valid = seq.track_xy[0], seq.track_heading[0], seq.track_valid[0]
        state = finite_difference_state(hist_xy, heading, hist_valid, p.hz, p.stride_steps)
        m = len(seq.neighbour_ids)
        return Sample(
            dataset=self.name,
            split=self.split,
            protocol=p.name,
            scene_id=scene_id,
            agent_id=seq.agent_id,
            frame_id=str(h - 1),
            timestamp_s=seq.timestamp_s,
            hz=p.hz,
            agent_category="AGENT",
            agent_size_m=IMPUTED_SIZE_M,
            history_xy=hist_xy,
            history_heading=heading,
            history_velocity=seq.history_velocity,
            history_valid=hist_valid,
            future_xy=seq.future_xy,
            future_valid=seq.future_valid,
            speed_mps=state.speed_mps,
            accel_mps2=state.accel_mps2,
            yaw_rate_radps=state.yaw_rate_radps,
            neighbour_ids=seq.neighbour_ids,
            neighbour_categories=seq.neighbour_types,
            neighbour_xy=seq.track_xy[1:],
            neighbour_heading=seq.track_heading[1:],
            neighbour_valid=seq.track_valid[1:],
            neighbour_size_m=np.repeat(IMPUTED_SIZE_M[None], m, axis=0),
            map_ref=MapRef("argoverse1", str(self.map_dir), seq.city) if self.map_dir is not None else None,
        )

    def load_map(self, ref: MapRef) -> MapGeometry:
        """The city's lane centrelines from `map_files/` (`adapters.argoverse1_map`), city-frame metres."""
        return load_city_map(Path(ref.path), ref.name).geometry

    def drivable_raster(self, ref: MapRef) -> DrivableRaster:
        """The city's own 1 m drivable raster, looked up with points rounded to whole metres."""
        return load_city_map(Path(ref.path), ref.name).drivable
