"""Argoverse 2 through av2: motion-forecasting scenarios and windows over sensor logs.

Scenarios (FORMATS.md 3): `<root>/{train,val,test}/<id>/scenario_<id>.parquet` with
`log_map_archive_<id>.json`; one sample per scenario, the focal track, native protocol
(10 Hz, 50 observed frames incl. the present at timestep 49, 60 future).

Sensor logs: `<root>/[{train,val,test}/]<log_id>/annotations[_with_ego].feather`,
`city_SE3_egovehicle.feather` and `map/log_map_archive_*.json`. Cuboids are given in the
ego frame; they are moved into the city frame with the ego pose of their timestamp. The
Argoverse 1.1 window (2 s + 3 s) slides over each log one second at a time; every moving
vehicle observed on all 50 frames of a window is one sample.

A folder that holds scenario or log folders directly (no split level) is split `sample`.
"""

from __future__ import annotations

from collections.abc import Iterator
from functools import cached_property
from pathlib import Path
from typing import Final, Literal

import numpy as np
import pandas as pd

from adapters.base import DatasetAdapter
from bench.errors import DataFormatError, MissingDataError, MissingMapError
from bench.kinematics import MOVING_DISPLACEMENT_M, finite_difference_state
from bench.protocols import ARGOVERSE2, AV2_SENSOR_AV1_WINDOW, Protocol
from bench.schema import MapGeometry, MapRef, Sample
from bench.typing import NDArrayAny

VEHICLE_CATEGORIES: Final = frozenset(
    {"REGULAR_VEHICLE", "LARGE_VEHICLE", "BUS", "BOX_TRUCK", "TRUCK", "TRUCK_CAB", "VEHICULAR_TRAILER",
     "SCHOOL_BUS", "ARTICULATED_BUS", "MOTORCYCLE"}
)
DEFAULT_SIZE_M: Final = np.array([4.5, 2.0])
SPLITS: Final = ("train", "val", "test")


def _is_scenario_dir(d: Path) -> bool:
    return (d / f"scenario_{d.name}.parquet").is_file()


def _is_log_dir(d: Path) -> bool:
    return (d / "city_SE3_egovehicle.feather").is_file()


class Argoverse2Adapter(DatasetAdapter):
    """Argoverse 2 scenarios or sensor logs (detected from the folder contents)."""

    name = "argoverse2"
    splits = (*SPLITS, "sample")

    def __init__(self, dataroot: Path | str, split: str | None = None) -> None:
        super().__init__(dataroot, split)
        if not self.scene_ids():
            raise MissingDataError(
                "no scenario_<id>.parquet or sensor-log folders found", dataset=self.name, path=self._split_dir()
            )

    def available_splits(self) -> tuple[str, ...]:
        found = tuple(s for s in SPLITS if (self.dataroot / s).is_dir())
        if not found and any(_is_scenario_dir(d) or _is_log_dir(d) for d in self.dataroot.iterdir() if d.is_dir()):
            return ("sample",)
        return found

    def _split_dir(self) -> Path:
        return self.dataroot if self.split == "sample" else self.dataroot / self.split

    @cached_property
    def source(self) -> Literal["scenarios", "sensor"]:
        """`scenarios` (motion forecasting) or `sensor` (sensor-dataset logs)."""
        dirs = sorted(d for d in self._split_dir().iterdir() if d.is_dir())
        return "sensor" if any(_is_log_dir(d) for d in dirs) and not any(_is_scenario_dir(d) for d in dirs) else "scenarios"

    @property
    def protocol(self) -> Protocol:
        return AV2_SENSOR_AV1_WINDOW if self.source == "sensor" else ARGOVERSE2

    def scene_ids(self) -> list[str]:
        check = _is_log_dir if self.source == "sensor" else _is_scenario_dir
        return sorted(d.name for d in self._split_dir().iterdir() if d.is_dir() and check(d))

    def iter_scene(self, scene_id: str) -> Iterator[Sample]:
        if self.source == "sensor":
            yield from self._iter_log(self._split_dir() / scene_id)
        else:
            yield self._scenario_sample(self._split_dir() / scene_id)

    # -- motion-forecasting scenarios -------------------------------------------------------
    def _scenario_sample(self, folder: Path) -> Sample:
        from av2.datasets.motion_forecasting.scenario_serialization import (
            load_argoverse_scenario_parquet,
        )

        path = folder / f"scenario_{folder.name}.parquet"
        try:
            scenario = load_argoverse_scenario_parquet(path)
        except Exception as exc:  # noqa: BLE001 - pyarrow and av2 raise many types for bad files
            raise DataFormatError(f"unreadable scenario parquet ({type(exc).__name__}: {exc})".splitlines()[0], dataset=self.name, path=path) from None
        p = self.protocol
        h, t = p.history_steps, p.future_steps
        n_steps = h + t

        def dense(track: object) -> tuple[NDArrayAny, NDArrayAny, NDArrayAny, NDArrayAny]:
            xy = np.zeros((n_steps, 2))
            heading = np.zeros(n_steps)
            vel = np.zeros((n_steps, 2))
            valid = np.zeros(n_steps, bool)
            for st in track.object_states:  # type: ignore[attr-defined]
                if 0 <= st.timestep < n_steps:
                    xy[st.timestep] = st.position
                    heading[st.timestep] = st.heading
                    vel[st.timestep] = st.velocity
                    valid[st.timestep] = True
            return xy, heading, vel, valid

        focal = [tr for tr in scenario.tracks if tr.track_id == scenario.focal_track_id]
        if not focal:
            raise DataFormatError(f"focal track {scenario.focal_track_id!r} not among the tracks", dataset=self.name, path=path)
        xy, heading, vel, valid = dense(focal[0])
        if not valid[h - 1]:
            raise DataFormatError("focal track is not observed at the present timestep", dataset=self.name, path=path)
        state = finite_difference_state(xy[:h], heading[:h], valid[:h], p.hz, p.stride_steps)
        others = [(tr, *dense(tr)) for tr in scenario.tracks if tr.track_id != scenario.focal_track_id]
        others = [o for o in others if o[4][:h].any()]
        map_path = folder / f"log_map_archive_{folder.name}.json"
        ts = np.asarray(scenario.timestamps_ns, dtype=np.float64)
        return Sample(
            dataset=self.name,
            split=self.split,
            protocol=p.name,
            scene_id=folder.name,
            agent_id=str(scenario.focal_track_id),
            frame_id=str(h - 1),
            timestamp_s=float(ts[h - 1]) * 1e-9 if ts.size >= h else 0.0,
            hz=p.hz,
            agent_category=str(focal[0].object_type.value),
            agent_size_m=DEFAULT_SIZE_M,
            history_xy=xy[:h],
            history_heading=heading[:h],
            history_velocity=vel[:h],
            history_valid=valid[:h],
            future_xy=xy[h:],
            future_valid=valid[h:],
            speed_mps=float(np.hypot(*vel[h - 1])),
            accel_mps2=state.accel_mps2,
            yaw_rate_radps=state.yaw_rate_radps,
            neighbour_ids=tuple(str(o[0].track_id) for o in others),
            neighbour_categories=tuple(str(o[0].object_type.value) for o in others),
            neighbour_xy=np.stack([o[1][:h] for o in others]) if others else np.zeros((0, h, 2)),
            neighbour_heading=np.stack([o[2][:h] for o in others]) if others else np.zeros((0, h)),
            neighbour_valid=np.stack([o[4][:h] for o in others]) if others else np.zeros((0, h), bool),
            neighbour_size_m=np.tile(DEFAULT_SIZE_M, (len(others), 1)),
            map_ref=MapRef("argoverse2", str(map_path), folder.name),
        )

    # -- sensor-dataset logs ----------------------------------------------------------------
    def _iter_log(self, log_dir: Path) -> Iterator[Sample]:
        from av2.geometry.geometry import quat_to_mat
        from av2.utils.io import read_city_SE3_ego

        ann_path = next((log_dir / n for n in ("annotations_with_ego.feather", "annotations.feather") if (log_dir / n).is_file()), None)
        if ann_path is None:
            raise MissingDataError("no annotations.feather in the log", dataset=self.name, path=log_dir)
        try:
            ann = pd.read_feather(ann_path)
            poses = read_city_SE3_ego(log_dir)
        except Exception as exc:  # noqa: BLE001 - pyarrow raises many types for bad files
            raise DataFormatError(f"unreadable feather ({type(exc).__name__}: {exc})".splitlines()[0], dataset=self.name, path=log_dir) from None
        needed = {"timestamp_ns", "track_uuid", "category", "length_m", "width_m", "qw", "qx", "qy", "qz", "tx_m", "ty_m"}
        if missing := needed - set(ann.columns):
            raise DataFormatError(f"annotations lack column(s) {', '.join(sorted(missing))}", dataset=self.name, path=ann_path)
        times = np.sort(ann["timestamp_ns"].unique())
        if missing_pose := [int(t) for t in times if int(t) not in poses]:
            raise DataFormatError(f"no ego pose for annotation timestamp {missing_pose[0]}", dataset=self.name, path=log_dir / "city_SE3_egovehicle.feather")
        frame = np.searchsorted(times, ann["timestamp_ns"].to_numpy())
        ego_r = np.stack([poses[int(t)].rotation for t in times])[frame]
        ego_t = np.stack([poses[int(t)].translation for t in times])[frame]
        obj_r = quat_to_mat(ann[["qw", "qx", "qy", "qz"]].to_numpy(np.float64))
        city_xyz = np.einsum("nij,nj->ni", ego_r, ann[["tx_m", "ty_m", "tz_m"]].to_numpy(np.float64)) + ego_t
        city_r = ego_r @ obj_r
        yaw = np.arctan2(city_r[:, 1, 0], city_r[:, 0, 0])

        n_frames = times.size
        track_ids = sorted(ann["track_uuid"].unique())
        index = {tid: i for i, tid in enumerate(track_ids)}
        rows = ann["track_uuid"].map(index).to_numpy()
        xy = np.zeros((len(track_ids), n_frames, 2))
        head = np.zeros((len(track_ids), n_frames))
        valid = np.zeros((len(track_ids), n_frames), bool)
        xy[rows, frame] = city_xyz[:, :2]
        head[rows, frame] = yaw
        valid[rows, frame] = True
        cats = ann.groupby("track_uuid")["category"].first().reindex(track_ids).to_numpy()
        sizes = ann.groupby("track_uuid")[["length_m", "width_m"]].median().reindex(track_ids).to_numpy()

        p = self.protocol
        h, t = p.history_steps, p.future_steps
        map_dir = log_dir / "map"
        map_ref = MapRef("argoverse2", str(map_dir), log_dir.name)
        for present in range(h - 1, n_frames - t, max(1, p.window_stride_steps)):
            lo, hi = present - h + 1, present + t + 1
            full = valid[:, lo:hi].all(1)
            disp = np.linalg.norm(xy[:, hi - 1] - xy[:, lo], axis=-1)
            agents = np.flatnonzero(full & (disp >= MOVING_DISPLACEMENT_M) & np.isin(cats, list(VEHICLE_CATEGORIES)))
            present_tracks = np.flatnonzero(valid[:, lo : present + 1].any(1))
            for a in agents:
                others = present_tracks[present_tracks != a]
                state = finite_difference_state(xy[a, lo : present + 1], head[a, lo : present + 1], valid[a, lo : present + 1], p.hz, p.stride_steps)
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
                    neighbour_ids=tuple(str(track_ids[o]) for o in others),
                    neighbour_categories=tuple(str(cats[o]) for o in others),
                    neighbour_xy=xy[others, lo : present + 1],
                    neighbour_heading=head[others, lo : present + 1],
                    neighbour_valid=valid[others, lo : present + 1],
                    neighbour_size_m=sizes[others],
                    map_ref=map_ref,
                )

    # -- maps -------------------------------------------------------------------------------
    def load_map(self, ref: MapRef) -> MapGeometry:
        return load_av2_map(Path(ref.path))


def load_av2_map(path: Path) -> MapGeometry:
    """A scenario's `log_map_archive_<id>.json` or a sensor log's `map/` folder as geometry."""
    from av2.map.map_api import ArgoverseStaticMap

    if path.is_dir():
        if not list(path.glob("log_map_archive_*.json")):
            raise MissingMapError("no log_map_archive_*.json in the map folder", dataset="argoverse2", path=path)
        loader = lambda: ArgoverseStaticMap.from_map_dir(path, build_raster=False)  # noqa: E731
    else:
        if not path.is_file():
            raise MissingMapError("map file is missing", dataset="argoverse2", path=path)
        loader = lambda: ArgoverseStaticMap.from_json(path)  # noqa: E731
    try:
        static_map = loader()  # type: ignore[no-untyped-call]
    except Exception as exc:  # noqa: BLE001 - av2 raises KeyError/ValueError/JSONDecodeError for bad maps
        raise DataFormatError(f"unreadable map ({type(exc).__name__}: {exc})".splitlines()[0], dataset="argoverse2", path=path) from None
    return MapGeometry(
        drivable_areas=tuple(da.xyz[:, :2] for _, da in sorted(static_map.vector_drivable_areas.items())),
        lane_centerlines=tuple(
            static_map.get_lane_segment_centerline(lid)[:, :2] for lid in sorted(static_map.vector_lane_segments)
        ),
        crossings=tuple(pc.polygon[:, :2] for _, pc in sorted(static_map.vector_pedestrian_crossings.items())),
    )
