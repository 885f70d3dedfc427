"""Argoverse 2 through av2: motion-forecasting scenarios and windows over sensor logs.

Scenarios (FORMATS.md 3): `<root>/{train,val,test}/<id>/scenario_<id>.parquet` with
`log_map_archive_<id>.json`; one sample per scenario, the focal track, native protocol
(10 Hz, 50 observed frames incl. the present at timestep 49, 60 future).

Sensor logs: `<root>/[{train,val,test}/]<log_id>/annotations[_with_ego].feather`,
`city_SE3_egovehicle.feather` and `map/log_map_archive_*.json`. Cuboids are given in the
ego frame; they are moved into the city frame with the ego pose of their timestamp. The
Argoverse 1.1 window (2 s + 3 s) slides over each log one second at a time; every moving
vehicle observed on all 50 frames of a window is one sample.

A folder that holds scenario or log folders directly (no split level) is split `sample`. With
two or more folders it is also split by folder, for training on it with no overlap: `sample_val`
holds the last folder (sorted by id), `sample_train` the others. On the two sensor logs of
av2-api's test data one log (3b3570b4, MIA) trains and the other (3bffdcff, PIT) validates.
"""

from __future__ import annotations

from collections.abc import Iterator
from functools import cached_property, lru_cache
from pathlib import Path
from typing import Any, Final, Literal

import numpy as np
import pandas as pd

from adapters.base import DatasetAdapter
from adapters.readers import ColumnKind, float_array, json_kind, read_columns, read_json, read_table
from bench.core.errors import DataFormatError, MissingDataError, MissingMapError
from bench.core.kinematics import MOVING_DISPLACEMENT_M, finite_difference_state
from bench.core.protocols import ARGOVERSE2, AV2_SENSOR_AV1_WINDOW, Protocol
from bench.core.schema import MapGeometry, MapRef, Sample
from bench.core.typing import NDArrayAny, NDArrayFloat
from bench.core.validate import bad_coordinate_rows, check_coordinates

VEHICLE_CATEGORIES: Final = frozenset(
    {
        "REGULAR_VEHICLE",
        "LARGE_VEHICLE",
        "BUS",
        "BOX_TRUCK",
        "TRUCK",
        "TRUCK_CAB",
        "VEHICULAR_TRAILER",
        "SCHOOL_BUS",
        "ARTICULATED_BUS",
        "MOTORCYCLE",
    }
)
DEFAULT_SIZE_M: Final = np.array([4.5, 2.0])
SPLITS: Final = ("train", "val", "test")
# The by-folder splits of a split-less folder (module docstring): whole scenarios or logs, so a
# train window and a val window never share a frame.
SAMPLE_SPLITS: Final = ("sample_train", "sample_val")

# Every column each table is read for (checked for presence and type by `read_columns`).
STATE_COLUMNS: Final = ("position_x", "position_y", "heading", "velocity_x", "velocity_y")
SCENARIO_COLUMNS: Final[dict[str, ColumnKind]] = {
    "track_id": "str",
    "object_type": "str",
    "object_category": "int",
    "timestep": "int",
    **dict.fromkeys(STATE_COLUMNS, "float"),
    "focal_track_id": "str",
    "start_timestamp": "float",
    "end_timestamp": "float",
    "num_timestamps": "int",
}
SCORED_CATEGORIES: Final = (2, 3)  # av2 TrackCategory SCORED_TRACK, FOCAL_TRACK
QUATERNION: Final = ("qw", "qx", "qy", "qz")
TRANSLATION: Final = ("tx_m", "ty_m", "tz_m")
ANNOTATION_VALUES: Final = (*QUATERNION, *TRANSLATION, "length_m", "width_m")
ANNOTATION_COLUMNS: Final[dict[str, ColumnKind]] = {
    "timestamp_ns": "int",
    "track_uuid": "str",
    "category": "str",
    **dict.fromkeys(ANNOTATION_VALUES, "float"),
}
POSE_COLUMNS: Final[dict[str, ColumnKind]] = {"timestamp_ns": "int", **dict.fromkeys(QUATERNION + TRANSLATION, "float")}
IDENTITY_QUATERNION: Final = np.array([1.0, 0.0, 0.0, 0.0])


def city_yaw(ego_r: NDArrayFloat, obj_r: NDArrayFloat) -> NDArrayFloat:
    """(N,) yaw in the city frame, radians, of (N, 3, 3) object rotations `obj_r` in the ego
    frame under (N, 3, 3) ego-to-city rotations `ego_r`: the heading of the first column of
    `ego_r @ obj_r`.

    The two entries are summed elementwise in a fixed order. A BLAS matmul of the stacked
    3 x 3 matrices gave last-bit differences from run to run, with the state of the BLAS
    threads (after a large multithreaded product, for example).
    """
    c0 = ego_r[:, 0, 0] * obj_r[:, 0, 0] + ego_r[:, 0, 1] * obj_r[:, 1, 0] + ego_r[:, 0, 2] * obj_r[:, 2, 0]
    c1 = ego_r[:, 1, 0] * obj_r[:, 0, 0] + ego_r[:, 1, 1] * obj_r[:, 1, 0] + ego_r[:, 1, 2] * obj_r[:, 2, 0]
    return np.asarray(np.arctan2(c1, c0))


def sample_split(ids: list[str], split: str) -> list[str]:
    """The folder ids (sorted) of `split`: `sample_val` the last, `sample_train` the others, any
    other split all of them."""
    if split == "sample_val":
        return ids[-1:]
    if split == "sample_train":
        return ids[:-1]
    return ids


def _is_scenario_dir(d: Path) -> bool:
    return (d / f"scenario_{d.name}.parquet").is_file()


def _is_log_dir(d: Path) -> bool:
    return (d / "city_SE3_egovehicle.feather").is_file()


class Argoverse2Adapter(DatasetAdapter):
    """Argoverse 2 scenarios or sensor logs (detected from the folder contents)."""

    name = "argoverse2"
    splits = (*SPLITS, "sample", *SAMPLE_SPLITS)
    has_maps = True  # a scenario's map archive, or a sensor log's map/
    submission_format = "av2-parquet"  # scenarios only: a sensor log's split is refused when scored from one
    default_flavour = "av2"  # the AV2 leaderboard's: minADE of the min-FDE mode, brier-minFDE
    embedded = True
    open_options = frozenset()

    def __init__(self, dataroot: Path | str, split: str | None = None) -> None:
        super().__init__(dataroot, split)
        if not self.scene_ids():
            raise MissingDataError(
                "no scenario_<id>.parquet or sensor-log folders found", dataset=self.name, path=self._split_dir()
            )

    def available_splits(self) -> tuple[str, ...]:
        """`train`, `val`, `test` folders present; a dataroot holding scenario or log folders directly is `sample`."""
        found = tuple(s for s in SPLITS if (self.dataroot / s).is_dir())
        if not found:
            folders = sum(1 for d in self.dataroot.iterdir() if d.is_dir() and (_is_scenario_dir(d) or _is_log_dir(d)))
            return ("sample", *SAMPLE_SPLITS) if folders >= 2 else ("sample",) if folders else ()
        return found

    def _split_dir(self) -> Path:
        return self.dataroot if self.split in ("sample", *SAMPLE_SPLITS) else self.dataroot / self.split

    def split_folder(self) -> Path:
        """The folder whose children are the split's scenario or log folders (the dataroot for `sample`)."""
        return self._split_dir()

    def no_samples_hint(self) -> str:
        """Sensor logs: no moving vehicle observed on every frame of a window; scenarios: no focal track."""
        if self.source == "sensor":
            return "no moving vehicle is observed on every frame of a window"
        return "no scenario has a focal track"

    @cached_property
    def source(self) -> Literal["scenarios", "sensor"]:
        """`scenarios` (motion forecasting) or `sensor` (sensor-dataset logs)."""
        dirs = sorted(d for d in self._split_dir().iterdir() if d.is_dir())
        return (
            "sensor"
            if any(_is_log_dir(d) for d in dirs) and not any(_is_scenario_dir(d) for d in dirs)
            else "scenarios"
        )

    @property
    def protocol(self) -> Protocol:
        """`ARGOVERSE2` (10 Hz, 5 s observed, 6 s future) for scenarios; for sensor logs
        `AV2_SENSOR_AV1_WINDOW` (the Argoverse 1.1 window, 2 s + 3 s, one window per second)."""
        return AV2_SENSOR_AV1_WINDOW if self.source == "sensor" else ARGOVERSE2

    def scene_ids(self) -> list[str]:
        """Names of the split's scenario folders (or sensor-log folders, by `source`), sorted."""
        check = _is_log_dir if self.source == "sensor" else _is_scenario_dir
        ids = sorted(d.name for d in self._split_dir().iterdir() if d.is_dir() and check(d))
        return sample_split(ids, self.split)

    def iter_scene(self, scene_id: str) -> Iterator[Sample]:
        """A scenario's one focal-track sample, or every window's moving vehicles of a sensor log (city frame)."""
        if self.source == "sensor":
            yield from self._iter_log(self._split_dir() / scene_id)
        else:
            yield self._scenario_sample(self._split_dir() / scene_id)

    # -- motion-forecasting scenarios -------------------------------------------------------
    def _scenario_sample(self, folder: Path) -> Sample:
        """The focal track's sample of one scenario (parquet read by `read_table`).

        Rows are named by their 0-based index in the table. A bad position, heading or
        velocity of the focal track or of a scored track is an error; a bad position or
        heading of any other track makes that timestep missing (counted).
        """
        path = folder / f"scenario_{folder.name}.parquet"
        cols, codes, ids, kinds, focal_id = self._scenario_columns(path)
        if not cols["timestep"].size:
            raise DataFormatError("scenario table has no rows", dataset=self.name, path=path)
        p = self.protocol
        h, t = p.history_steps, p.future_steps
        n_steps = h + t
        step = cols["timestep"]
        values = np.column_stack([cols[c] for c in STATE_COLUMNS])
        inside = (step >= 0) & (step < n_steps)
        focal_code = np.flatnonzero(ids == focal_id)
        scored = (codes == focal_code[0] if focal_code.size else np.zeros(codes.shape, bool)) | np.isin(
            cols["object_category"], SCORED_CATEGORIES
        )
        first_bad = np.flatnonzero(scored & inside & bad_coordinate_rows(values))
        if first_bad.size:
            labels = np.array([f"{i} (timestep {s})" for i, s in enumerate(step)], dtype=object)
            rows = scored & inside & (codes == codes[first_bad[0]])
            role = "focal" if ids[codes[first_bad[0]]] == focal_id else "scored"
            check_coordinates(
                values[rows],
                what=f"{role} track {ids[codes[first_bad[0]]]}",
                rows=labels[rows],
                columns=STATE_COLUMNS,
                dataset=self.name,
                path=path,
            )
        dropped = inside & bad_coordinate_rows(values[:, :3])  # position, heading: what neighbours use
        self.note_bad_neighbour_frames(folder.name, int(dropped.sum()))
        good = inside & ~dropped
        n = len(ids)
        xy = np.zeros((n, n_steps, 2))
        heading = np.zeros((n, n_steps))
        vel = np.zeros((n, n_steps, 2))
        valid = np.zeros((n, n_steps), bool)
        xy[codes[good], step[good]] = values[good, 0:2]
        heading[codes[good], step[good]] = values[good, 2]
        vel[codes[good], step[good]] = values[good, 3:5]
        valid[codes[good], step[good]] = True
        where_focal = np.flatnonzero(ids == focal_id)
        if not where_focal.size:
            raise DataFormatError(f"focal track {focal_id!r} not among the tracks", dataset=self.name, path=path)
        f = int(where_focal[0])
        if not valid[f, h - 1]:
            raise DataFormatError("focal track is not observed at the present timestep", dataset=self.name, path=path)
        state = finite_difference_state(xy[f, :h], heading[f, :h], valid[f, :h], p.hz, p.stride_steps)
        others = [i for i in range(n) if i != f and valid[i, :h].any()]
        start_ns, end_ns = (float(cols[c][0]) for c in ("start_timestamp", "end_timestamp"))
        check_coordinates(
            np.array([[start_ns, end_ns]]),
            what="scenario timestamps",
            rows=[0],
            columns=("start_timestamp", "end_timestamp"),
            dataset=self.name,
            path=path,
            limit=np.inf,
        )
        num = int(cols["num_timestamps"][0])
        # av2 interpolates the timestamps linearly from start to end over num_timestamps.
        present_ns = start_ns + (end_ns - start_ns) * (h - 1) / (num - 1) if num >= h and num > 1 else 0.0
        map_path = folder / f"log_map_archive_{folder.name}.json"
        return Sample(
            dataset=self.name,
            split=self.split,
            protocol=p.name,
            scene_id=folder.name,
            agent_id=focal_id,
            frame_id=str(h - 1),
            timestamp_s=present_ns * 1e-9,
            hz=p.hz,
            agent_category=str(kinds[f]),
            agent_size_m=DEFAULT_SIZE_M,
            history_xy=xy[f, :h],
            history_heading=heading[f, :h],
            history_velocity=vel[f, :h],
            history_valid=valid[f, :h],
            future_xy=xy[f, h:],
            future_valid=valid[f, h:],
            speed_mps=float(np.hypot(*vel[f, h - 1])),
            accel_mps2=state.accel_mps2,
            yaw_rate_radps=state.yaw_rate_radps,
            neighbour_ids=tuple(str(ids[o]) for o in others),
            neighbour_categories=tuple(str(kinds[o]) for o in others),
            neighbour_xy=xy[others, :h],
            neighbour_heading=heading[others, :h],
            neighbour_valid=valid[others, :h],
            neighbour_size_m=np.tile(DEFAULT_SIZE_M, (len(others), 1)),
            map_ref=MapRef("argoverse2", str(map_path), folder.name),
        )

    def _scenario_columns(self, path: Path) -> tuple[dict[str, NDArrayAny], NDArrayAny, NDArrayAny, NDArrayAny, str]:
        """The scenario table (`read_table`, checked): its numeric `SCENARIO_COLUMNS` as numpy
        arrays, each row's track code, the sorted track ids the codes index, each track's
        `object_type` (from its first row) and the focal track id (from the first row).

        Strings stay in arrow (only one per track becomes a Python string); arrow sorts them
        by code point, as pandas' `factorize(sort=True)` does. A table with dictionary-encoded
        columns is read through `read_columns`, its tracks numbered in the order pandas gives
        its categoricals, as before.
        """
        import pyarrow as pa
        import pyarrow.compute as pc

        table = read_table(path, SCENARIO_COLUMNS, dataset=self.name, what="scenario parquet")
        numeric = {c: kind for c, kind in SCENARIO_COLUMNS.items() if kind != "str"}
        if not any(pa.types.is_dictionary(table.schema.field(c).type) for c in SCENARIO_COLUMNS):
            cols = {
                c: np.asarray(table.column(c).to_numpy(), dtype=np.int64 if kind == "int" else np.float64)
                for c, kind in numeric.items()
            }
            track = table.column("track_id")
            unique = pc.unique(track)
            ids_arrow = pc.take(unique, pc.array_sort_indices(unique))
            codes = np.asarray(pc.index_in(track, value_set=ids_arrow).to_numpy(), dtype=np.int64)
            first = np.unique(codes, return_index=True)[1]
            kinds = np.asarray(table.column("object_type").take(first).to_pylist(), dtype=object)
            focal_id = str(table.column("focal_track_id")[0].as_py()) if table.num_rows else ""
            return cols, codes, np.asarray(ids_arrow.to_pylist(), dtype=object), kinds, focal_id
        df = table.to_pandas()
        codes, ids = pd.factorize(df["track_id"], sort=True)
        cols = {c: df[c].to_numpy(np.int64 if kind == "int" else np.float64) for c, kind in numeric.items()}
        kinds = df["object_type"].to_numpy(object)[np.unique(codes, return_index=True)[1]]
        focal_id = str(df["focal_track_id"].iloc[0]) if len(df) else ""
        return cols, np.asarray(codes, dtype=np.int64), np.asarray(ids, dtype=object), kinds, focal_id

    # -- sensor-dataset logs ----------------------------------------------------------------
    def _ego_poses(self, log_dir: Path, times: NDArrayAny) -> tuple[NDArrayFloat, NDArrayFloat]:
        """(F, 3, 3) rotations and (F, 3) translations of the ego pose at each of `times`.

        Every track of a frame is moved into the city frame with its ego pose, so a bad pose
        at a used timestamp is an error naming `city_SE3_egovehicle.feather` and the row.
        """
        from av2.geometry.geometry import quat_to_mat

        path = log_dir / "city_SE3_egovehicle.feather"
        poses = read_columns(path, POSE_COLUMNS, dataset=self.name, what="ego-pose feather")
        pose_ts = poses["timestamp_ns"].to_numpy(np.int64)
        last_row = {int(ts): i for i, ts in enumerate(pose_ts)}
        if missing := [int(ts) for ts in times if int(ts) not in last_row]:
            raise DataFormatError(f"no ego pose for annotation timestamp {missing[0]}", dataset=self.name, path=path)
        rows = np.array([last_row[int(ts)] for ts in times], dtype=np.int64)
        values = poses[list(QUATERNION + TRANSLATION)].to_numpy(np.float64)[rows]
        check_coordinates(
            values,
            what="ego pose",
            rows=[f"{r} (timestamp_ns {pose_ts[r]})" for r in rows],
            columns=QUATERNION + TRANSLATION,
            dataset=self.name,
            path=path,
        )
        if (zero := np.flatnonzero(np.linalg.norm(values[:, :4], axis=1) == 0)).size:
            raise DataFormatError(
                f"ego pose, row {rows[zero[0]]}: zero rotation quaternion", dataset=self.name, path=path
            )
        return quat_to_mat(values[:, :4]), values[:, 4:7]

    def _iter_log(self, log_dir: Path) -> Iterator[Sample]:
        """Windows over one sensor log: every moving vehicle observed on all frames is a sample.

        A bad annotation row (position, rotation or size non-finite or beyond 1e6, or a zero
        rotation quaternion) is an error when it falls in a window where its track would be
        predicted (a vehicle observed on every frame but the bad ones, unless its good end
        points show it is not moving), and a missing frame (counted) anywhere else. Rows are
        named by their 0-based index in the table.
        """
        from av2.geometry.geometry import quat_to_mat

        ann_path = next(
            (log_dir / n for n in ("annotations_with_ego.feather", "annotations.feather") if (log_dir / n).is_file()),
            None,
        )
        if ann_path is None:
            raise MissingDataError("no annotations.feather in the log", dataset=self.name, path=log_dir)
        ann = read_columns(ann_path, ANNOTATION_COLUMNS, dataset=self.name, what="annotations feather")
        if ann.empty:
            raise DataFormatError("annotation table has no rows", dataset=self.name, path=ann_path)
        ann_ts = ann["timestamp_ns"].to_numpy(np.int64)
        times = np.unique(ann_ts)
        frame = np.searchsorted(times, ann_ts)
        ego_r, ego_t = self._ego_poses(log_dir, times)
        values = ann[list(ANNOTATION_VALUES)].to_numpy(np.float64)
        bad = bad_coordinate_rows(values) | ~np.any(values[:, :4], axis=1)  # a zero quaternion is no rotation
        quat = np.where(bad[:, None], IDENTITY_QUATERNION, values[:, :4])
        obj_t = np.where(bad[:, None], 0.0, values[:, 4:7])
        city_xyz = np.einsum("nij,nj->ni", ego_r[frame], obj_t) + ego_t[frame]
        yaw = city_yaw(ego_r[frame], quat_to_mat(quat))

        n_frames = times.size
        codes, track_ids = pd.factorize(ann["track_uuid"], sort=True)
        n_tracks = len(track_ids)
        xy = np.zeros((n_tracks, n_frames, 2))
        head = np.zeros((n_tracks, n_frames))
        valid = np.zeros((n_tracks, n_frames), bool)
        bad_cell = np.zeros((n_tracks, n_frames), bool)
        row_of = np.full((n_tracks, n_frames), -1, dtype=np.int64)
        good = ~bad
        xy[codes[good], frame[good]] = city_xyz[good, :2]
        head[codes[good], frame[good]] = yaw[good]
        valid[codes[good], frame[good]] = True
        bad_cell[codes[bad], frame[bad]] = True
        row_of[codes, frame] = np.arange(len(ann))
        cats = ann["category"].to_numpy()[np.unique(codes, return_index=True)[1]]
        names = np.array([str(t) for t in track_ids], dtype=object)  # once, not per sample
        cat_names = np.array([str(c) for c in cats], dtype=object)
        medians = ann[good].groupby(codes[good])[["length_m", "width_m"]].median().reindex(range(n_tracks))
        sizes = np.where(np.isnan(medians.to_numpy(np.float64)), DEFAULT_SIZE_M, medians.to_numpy(np.float64))
        self.note_bad_neighbour_frames(log_dir.name, int(bad_cell.sum()))

        p = self.protocol
        h, t = p.history_steps, p.future_steps
        map_ref = MapRef("argoverse2", str(log_dir / "map"), log_dir.name)
        vehicle = np.isin(cats, list(VEHICLE_CATEGORIES))
        for present in range(h - 1, n_frames - t, max(1, p.window_stride_steps)):
            lo, hi = present - h + 1, present + t + 1
            full = valid[:, lo:hi].all(1)
            disp = np.linalg.norm(xy[:, hi - 1] - xy[:, lo], axis=-1)
            # Vehicles kept out of this window only by bad rows would have been predicted unless
            # their (good) end points show them parked: a bad value there is never skipped.
            for a in np.flatnonzero(vehicle & ~full & (valid | bad_cell)[:, lo:hi].all(1)):
                if valid[a, lo] and valid[a, hi - 1] and disp[a] < MOVING_DISPLACEMENT_M:
                    continue
                rows = row_of[a, lo:hi][bad_cell[a, lo:hi]]
                what, labels = f"{cats[a]} track {track_ids[a]}", [f"{r} (timestamp_ns {ann_ts[r]})" for r in rows]
                check_coordinates(
                    values[rows], what=what, rows=labels, columns=ANNOTATION_VALUES, dataset=self.name, path=ann_path
                )
                raise DataFormatError(
                    f"{what}, row {labels[0]}: rotation is the zero quaternion", dataset=self.name, path=ann_path
                )
            agents = np.flatnonzero(full & (disp >= MOVING_DISPLACEMENT_M) & vehicle)
            present_tracks = np.flatnonzero(valid[:, lo : present + 1].any(1))
            for a in agents:
                others = present_tracks[present_tracks != a]
                state = finite_difference_state(
                    xy[a, lo : present + 1], head[a, lo : present + 1], valid[a, lo : present + 1], p.hz, p.stride_steps
                )
                hist = xy[a, lo : present + 1]
                vel = np.zeros_like(hist)
                vel[1:] = np.diff(hist, axis=0) * p.hz
                yield Sample(
                    dataset=self.name,
                    split=self.split,
                    protocol=p.name,
                    scene_id=log_dir.name,
                    agent_id=str(track_ids[a]),
                    frame_id=str(int(times[present])),
                    timestamp_s=float(times[present]) * 1e-9,
                    hz=p.hz,
                    agent_category=str(cats[a]),
                    agent_size_m=sizes[a],
                    history_xy=hist,
                    history_heading=head[a, lo : present + 1],
                    history_velocity=vel,
                    history_valid=valid[a, lo : present + 1],
                    future_xy=xy[a, present + 1 : hi],
                    future_valid=valid[a, present + 1 : hi],
                    speed_mps=state.speed_mps,
                    accel_mps2=state.accel_mps2,
                    yaw_rate_radps=state.yaw_rate_radps,
                    neighbour_ids=tuple(names[others]),
                    neighbour_categories=tuple(cat_names[others]),
                    neighbour_xy=xy[others, lo : present + 1],
                    neighbour_heading=head[others, lo : present + 1],
                    neighbour_valid=valid[others, lo : present + 1],
                    neighbour_size_m=sizes[others],
                    map_ref=map_ref,
                )

    # -- maps -------------------------------------------------------------------------------
    def load_map(self, ref: MapRef) -> MapGeometry:
        """The map JSON a sample names (the scenario's archive or the log's `map/`), city-frame metres."""
        return load_av2_map(Path(ref.path))


def _map_file(path: Path) -> Path:
    """The map JSON a MapRef names: the file itself, or the one archive in a log's `map/`."""
    if path.is_dir():
        files = sorted(path.glob("log_map_archive_*.json"))
        if not files:
            raise MissingMapError("no log_map_archive_*.json in the map folder", dataset="argoverse2", path=path)
        if len(files) > 1:
            raise DataFormatError(
                f"{len(files)} log_map_archive_*.json files in the map folder, expected one",
                dataset="argoverse2",
                path=path,
            )
        path = files[0]
    if not path.exists():
        raise MissingMapError("map file is missing", dataset="argoverse2", path=path)
    return path


def _points(value: Any, what: str, path: Path, at_least: int) -> NDArrayFloat:
    """A list of `{x, y, z}` vertices as (N, 3) city metres (z 0 when absent), checked for
    type, count and range."""
    if not isinstance(value, list) or not all(isinstance(v, dict) and {"x", "y"} <= set(v) for v in value):
        raise DataFormatError(f"{what} is not a list of {{x, y, z}} vertices", dataset="argoverse2", path=path)
    xyz = float_array(
        [[v["x"], v["y"], v.get("z", 0.0)] for v in value], (None, 3), what=what, dataset="argoverse2", path=path
    )
    if len(xyz) < at_least:
        raise DataFormatError(
            f"{what} has {len(xyz)} vertices, expected at least {at_least}", dataset="argoverse2", path=path
        )
    check_coordinates(
        xyz,
        what=what,
        rows=[f"{i} (vertex)" for i in range(len(xyz))],
        columns=("x", "y", "z"),
        dataset="argoverse2",
        path=path,
    )
    return xyz


def _records(data: dict[str, Any], key: str, path: Path, required: bool = True) -> list[dict[str, Any]]:
    """The records of one map layer (`{id: {"id": int, ...}}`), sorted by their integer id."""
    if key not in data:
        if required:
            raise DataFormatError(f"map lacks {key!r}", dataset="argoverse2", path=path)
        return []
    layer = data[key]
    if not isinstance(layer, dict) or not all(isinstance(v, dict) for v in layer.values()):
        raise DataFormatError(
            f"{key} is a JSON {json_kind(layer)}, expected an object of records", dataset="argoverse2", path=path
        )
    for k, record in layer.items():
        if not isinstance(record.get("id"), int) or isinstance(record.get("id"), bool):
            raise DataFormatError(f"{key} record {k[:40]!r} has no integer id", dataset="argoverse2", path=path)
    return sorted(layer.values(), key=lambda r: int(r["id"]))


@lru_cache(maxsize=8)
def load_av2_map(path: Path) -> MapGeometry:
    """A scenario's `log_map_archive_<id>.json` or a sensor log's `map/` folder as geometry.

    Read with `read_json`; every polygon and boundary is checked (a list of at least 3 / 2
    vertices, numeric, finite, within 1e6 m), so a broken map is one line naming the file
    and the record. Lane centrelines are av2's midpoints of the two lane boundaries.
    """
    from av2.geometry.interpolate import NUM_CENTERLINE_INTERP_PTS, compute_midpoint_line

    path = _map_file(path)
    data = read_json(path, dataset="argoverse2", what="map JSON")
    if not isinstance(data, dict):
        raise DataFormatError(
            f"map JSON holds a JSON {json_kind(data)}, not an object", dataset="argoverse2", path=path
        )
    # av2's DrivableArea repeats the first vertex at the end; kept, so geometry matches av2's.
    areas = tuple(
        np.vstack([ring, ring[:1]])[:, :2]
        for ring in (
            _points(r.get("area_boundary"), f"drivable area {r['id']}", path, 3)
            for r in _records(data, "drivable_areas", path)
        )
    )
    lanes = []
    for r in _records(data, "lane_segments", path):
        left = _points(r.get("left_lane_boundary"), f"lane segment {r['id']} left boundary", path, 2)
        right = _points(r.get("right_lane_boundary"), f"lane segment {r['id']} right boundary", path, 2)
        centre, _ = compute_midpoint_line(
            left_ln_boundary=left, right_ln_boundary=right, num_interp_pts=NUM_CENTERLINE_INTERP_PTS
        )
        lanes.append(np.asarray(centre, dtype=np.float64)[:, :2])
    crossings = []
    for r in _records(data, "pedestrian_crossings", path, required=False):
        e1 = _points(r.get("edge1"), f"pedestrian crossing {r['id']} edge1", path, 2)
        e2 = _points(r.get("edge2"), f"pedestrian crossing {r['id']} edge2", path, 2)
        crossings.append(np.array([e1[0], e1[-1], e2[-1], e2[0], e1[0]])[:, :2])  # av2's PedestrianCrossing.polygon
    return MapGeometry(drivable_areas=areas, lane_centerlines=tuple(lanes), crossings=tuple(crossings))
