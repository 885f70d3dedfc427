"""FROZEN REFERENCE, kept only to measure against: the Argoverse 1.1 reader as it was when
issue 11 ("Real-size datasets at full speed") was filed.

This is `adapters/argoverse1.py` at commit d6259a1 (the last commit before the pyarrow fast
path, 48538b3), the all-pandas reader whose speed the issue quotes (98 sequences/s on real
CSVs). Do not use it to read data and do not improve it: it exists so that
`tests/perf/test_argoverse1_reader_perf.py` can give the reader's speed-up over the issue-time
reader in the same pytest-benchmark run, and so that `tests/adapters/test_argoverse1_reader.py` can
check that today's reader gives the same Samples as it.

Two changes to the copied code, each marked `REFERENCE:`:
- the adapter class is renamed `IssueTimeArgoverse1Adapter` (the module is not registered
  anywhere);
- `float_precision` is passed through to `pandas.read_csv` (constructor keyword, then
  `read_sequence_csv`). The issue-time reader used pandas' default float parser (`None`),
  which is off by one ulp on some decimals; today's reader gives the correctly rounded double
  of every decimal, which pandas gives with `float_precision="round_trip"`. With `round_trip`
  the Samples of the two readers must be bit-identical; the benchmark runs the default
  (`None`), the reader exactly as it was.

The modules it imports (`adapters.base`, `bench.core.*`) are today's; the per-track heading
rule it calls, `bench.core.kinematics.headings_from_positions`, is unchanged since d6259a1.
"""

from __future__ import annotations

from collections.abc import Iterator
from functools import cached_property
from pathlib import Path
from typing import Final

import numpy as np
import pandas as pd

from adapters.base import DatasetAdapter
from adapters.readers import require_file
from bench.core.drivable import DrivableRaster
from bench.core.errors import DataFormatError, MissingDataError
from bench.core.kinematics import finite_difference_state, headings_from_positions
from bench.core.protocols import ARGOVERSE1, Protocol
from bench.core.schema import MapGeometry, MapRef, Sample
from bench.core.typing import NDArrayAny, NDArrayFloat
from bench.core.validate import bad_coordinate_rows, check_coordinates

COLUMNS: Final = ("TIMESTAMP", "TRACK_ID", "OBJECT_TYPE", "X", "Y", "CITY_NAME")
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


def read_sequence_csv(path: Path, float_precision: str | None = None) -> pd.DataFrame:
    """Read and validate one forecasting CSV; errors name the file and the problem.

    X and Y may hold NaN / inf (the caller applies the coordinate rule per track); a
    TIMESTAMP must be a finite number, since timestamps define the frames of every track.
    """
    require_file(path, dataset="argoverse1", what="sequence CSV")
    try:
        # REFERENCE: float_precision passed through (None at issue time)
        df = pd.read_csv(
            path, dtype={"TRACK_ID": str, "OBJECT_TYPE": str, "CITY_NAME": str}, float_precision=float_precision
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


class IssueTimeArgoverse1Adapter(DatasetAdapter):  # REFERENCE: renamed from Argoverse1Adapter
    """Argoverse 1.1 forecasting sequences as agent-centric samples (one per CSV), read as at issue time."""

    name = "argoverse1"
    splits = ("train", "val", "test_obs", "sample")

    def __init__(
        self,
        dataroot: Path | str,
        split: str | None = None,
        protocol: Protocol = ARGOVERSE1,
        *,
        float_precision: str | None = None,  # REFERENCE: added, see the module docstring
    ) -> None:
        self._protocol = protocol
        self._float_precision = float_precision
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

    def split_folder(self) -> Path:
        """The folder of the split's sequence CSVs: `<root>/<split>/data`, or `<root>/data` for `sample`."""
        return self._data_dir()

    def no_samples_hint(self) -> str:
        """Here a split comes out empty only when its data folder holds no sequence CSV."""
        return "no sequence CSV in the folder"

    def scene_ids(self) -> list[str]:
        """CSV stems of the split's data folder: numeric names in numeric order, then any others by name."""
        stems = [p.stem for p in self._data_dir().glob("*.csv")]
        return sorted(stems, key=lambda s: (0, int(s), s) if s.isdigit() else (1, 0, s))

    @cached_property
    def map_dir(self) -> Path | None:
        """`<root>/map_files` (or `<root>/../map_files`) when present."""
        for candidate in (self.dataroot / "map_files", self.dataroot.parent / "map_files"):
            if candidate.is_dir():
                return candidate
        return None

    def iter_scene(self, scene_id: str) -> Iterator[Sample]:
        """The one sample of `<scene_id>.csv`: the AGENT track in city-frame metres, present at the last observed
        frame, headings from 0.5 s displacements, boxes imputed as 4.5 m x 2.0 m."""
        path = self._data_dir() / f"{scene_id}.csv"
        df = read_sequence_csv(path, self._float_precision)  # REFERENCE: float_precision
        p = self.protocol
        times = np.sort(df["TIMESTAMP"].unique())
        needed = p.history_steps + p.future_steps
        if times.size < needed:
            raise DataFormatError(
                f"{times.size} timestamps, the protocol needs {needed} ({p.history_steps} observed + {p.future_steps} future)",
                dataset=self.name,
                path=path,
            )
        frame = np.searchsorted(times, df["TIMESTAMP"].to_numpy())
        city = str(df["CITY_NAME"].iloc[0])
        if self.map_dir is not None and city not in CITIES:
            raise DataFormatError(
                f"CITY_NAME {city[:40]!r} is not one of {', '.join(CITIES)}", dataset=self.name, path=path
            )
        map_ref = MapRef("argoverse1", str(self.map_dir), city) if self.map_dir is not None else None
        h = p.history_steps
        # The AGENT track is predicted: a bad X / Y on one of its frames is an error naming the
        # row. In any other track the row is dropped (that frame reads as missing) and counted.
        xy_all = df[["X", "Y"]].to_numpy(np.float64)
        bad = bad_coordinate_rows(xy_all)
        is_agent = (df["OBJECT_TYPE"] == "AGENT").to_numpy()
        used = is_agent & (frame < needed)
        check_coordinates(
            xy_all[used],
            what=f"AGENT track {df['TRACK_ID'][is_agent].iloc[0]}",
            rows=[f"{i + 1} (frame {f})" for i, f in zip(np.flatnonzero(used), frame[used], strict=True)],
            columns=("X", "Y"),
            dataset=self.name,
            path=path,
        )
        self.note_bad_neighbour_frames(scene_id, int((bad & ~is_agent).sum()))
        tracks: dict[str, tuple[str, NDArrayAny, NDArrayAny]] = {}
        for track_id, rows in df.groupby("TRACK_ID", sort=True):
            good = rows.index[~bad[rows.index]]
            xy = np.full((times.size, 2), np.nan)
            xy[frame[good], 0] = rows.loc[good, "X"].to_numpy()
            xy[frame[good], 1] = rows.loc[good, "Y"].to_numpy()
            tracks[str(track_id)] = (str(rows["OBJECT_TYPE"].iloc[0]), xy, ~np.isnan(xy[:, 0]))
        agent_id = next(t for t, (kind, _, _) in tracks.items() if kind == "AGENT")
        _, axy, avalid = tracks[agent_id]
        if not avalid[: h + p.future_steps].all():
            raise DataFormatError("the AGENT track has missing frames", dataset=self.name, path=path)
        hist_xy = axy[:h]
        heading = headings_from_positions(hist_xy, avalid[:h], p.stride_steps)
        state = finite_difference_state(hist_xy, heading, avalid[:h], p.hz, p.stride_steps)
        vel = np.zeros_like(hist_xy)
        vel[1:] = np.diff(hist_xy, axis=0) * p.hz
        others = [(t, kind, xy, valid) for t, (kind, xy, valid) in tracks.items() if t != agent_id and valid[:h].any()]
        n_xy = np.stack([np.nan_to_num(xy[:h]) for _, _, xy, _ in others]) if others else np.zeros((0, h, 2))
        n_valid = np.stack([valid[:h] for *_, valid in others]) if others else np.zeros((0, h), bool)
        n_heading = (
            np.stack([headings_from_positions(x, v, p.stride_steps) for x, v in zip(n_xy, n_valid, strict=True)])
            if others
            else np.zeros((0, h))
        )
        yield Sample(
            dataset=self.name,
            split=self.split,
            protocol=p.name,
            scene_id=scene_id,
            agent_id=agent_id,
            frame_id=str(h - 1),
            timestamp_s=float(times[h - 1]),
            hz=p.hz,
            agent_category="AGENT",
            agent_size_m=IMPUTED_SIZE_M,
            history_xy=hist_xy,
            history_heading=heading,
            history_velocity=vel,
            history_valid=avalid[:h],
            future_xy=axy[h : h + p.future_steps],
            future_valid=avalid[h : h + p.future_steps],
            speed_mps=state.speed_mps,
            accel_mps2=state.accel_mps2,
            yaw_rate_radps=state.yaw_rate_radps,
            neighbour_ids=tuple(t for t, *_ in others),
            neighbour_categories=tuple(kind for _, kind, *_ in others),
            neighbour_xy=n_xy,
            neighbour_heading=n_heading,
            neighbour_valid=n_valid,
            neighbour_size_m=np.tile(IMPUTED_SIZE_M, (len(others), 1)),
            map_ref=map_ref,
        )

    def load_map(self, ref: MapRef) -> MapGeometry:
        """The city's lane centrelines from `map_files/` (`adapters.argoverse1_map`), city-frame metres."""
        from adapters.argoverse1_map import load_city_map

        return load_city_map(Path(ref.path), ref.name).geometry

    def drivable_raster(self, ref: MapRef) -> DrivableRaster:
        """The city's own 1 m drivable raster, looked up with points rounded to whole metres."""
        from adapters.argoverse1_map import load_city_map

        return load_city_map(Path(ref.path), ref.name).drivable
