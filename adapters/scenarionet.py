"""ScenarioNet scenario pickles (the converted form UniTraj and others train on).

Each `*.pkl` is one scenario: `metadata` (dataset, map, `sample_rate` s, `ts`), `tracks`
(per object id: `type`, `state` with `position` (T, 3), `heading` (T,), `velocity` (T, 2),
`valid` (T,), and `metadata.type`, the source dataset's category) and `map_features`.
Files are read with the restricted unpickler (numpy and builtins only).

nuScenes-origin scenes were resampled from the 2 Hz keyframes to 10 Hz, so the nuScenes
protocol is applied on the real keyframes (every 5th step from the first): moving vehicles
with the full 1 s history and 6 s future. With `prediction_scenes` (the challenge's
`prediction_scenes.json`) only the challenge's instance tokens of each scene are predicted;
the pickles carry no sample tokens, so the keyframes are those where the protocol's window
fits. Split names are the nuScenes challenge's (scene lists from nuscenes-devkit) or `all`.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from functools import cached_property
from pathlib import Path
from typing import Any, Final

import numpy as np

from adapters.base import DatasetAdapter
from bench.errors import DataFormatError, MissingDataError
from bench.kinematics import MOVING_DISPLACEMENT_M, finite_difference_state
from bench.protocols import NUSCENES_CHALLENGE, Protocol
from bench.safe_pickle import safe_load_pickle
from bench.schema import MapGeometry, MapRef, Sample

NUSCENES_KEYFRAME_EVERY: Final = 5
SKIP_FILES: Final = frozenset({"dataset_summary.pkl", "dataset_mapping.pkl"})
CHALLENGE_SPLITS: Final = ("mini_train", "mini_val", "train", "train_val", "val")


def challenge_scene_names(split: str) -> set[str]:
    """Scene names of a nuScenes prediction-challenge split (devkit's hard-coded lists)."""
    from nuscenes.utils.splits import create_splits_scenes

    scenes = create_splits_scenes()
    if split == "train":
        return set(scenes["train"][200:])
    if split == "train_val":
        return set(scenes["train"][:200])
    return set(scenes[split])


class ScenarioNetAdapter(DatasetAdapter):
    """ScenarioNet pickles; nuScenes-origin scenes under the nuScenes challenge protocol."""

    name = "scenarionet"
    splits = ("all", *CHALLENGE_SPLITS)

    def __init__(self, dataroot: Path | str, split: str | None = None, prediction_scenes: Path | str | None = None) -> None:
        super().__init__(dataroot, split)
        self._challenge: dict[str, list[str]] | None = None
        if prediction_scenes is not None:
            path = Path(prediction_scenes)
            if not path.is_file():
                raise MissingDataError("prediction_scenes.json does not exist", dataset=self.name, path=path)
            try:
                data = json.loads(path.read_text())
            except (json.JSONDecodeError, UnicodeDecodeError) as exc:
                raise DataFormatError(f"malformed JSON ({exc})", dataset=self.name, path=path) from None
            if not isinstance(data, dict):
                raise DataFormatError("expected a JSON object {scene_name: [instance_sample, ...]}", dataset=self.name, path=path)
            self._challenge = data

    def default_split(self) -> str:
        return "all"

    @property
    def protocol(self) -> Protocol:
        return NUSCENES_CHALLENGE

    @cached_property
    def _files(self) -> dict[str, Path]:
        files = {}
        for f in sorted(self.dataroot.glob("*.pkl")):
            if f.name in SKIP_FILES:
                continue
            files[f.stem] = f
        if not files:
            raise MissingDataError("no scenario .pkl files", dataset=self.name, path=self.dataroot)
        return files

    def _scene_name(self, scenario_id: str) -> str:
        # ScenarioNet names nuScenes files sd_nuscenes_<version>_<scene-name>.pkl.
        return scenario_id.rsplit("_", 1)[-1]

    def scene_ids(self) -> list[str]:
        ids = list(self._files)
        if self.split != "all":
            wanted = challenge_scene_names(self.split)
            ids = [i for i in ids if self._scene_name(i) in wanted]
        return ids

    def _load(self, scenario_id: str) -> dict[str, Any]:
        path = self._files[scenario_id]
        data = safe_load_pickle(path, dataset=self.name)
        if not isinstance(data, dict) or not {"metadata", "tracks"} <= set(data):
            raise DataFormatError("not a ScenarioNet scenario (needs 'metadata' and 'tracks')", dataset=self.name, path=path)
        return data

    def iter_scene(self, scene_id: str) -> Iterator[Sample]:
        path = self._files[scene_id]
        data = self._load(scene_id)
        meta = data["metadata"]
        if str(meta.get("dataset", "")) != "nuscenes":
            raise DataFormatError(
                f"scenario from {meta.get('dataset')!r}; only nuScenes-origin scenes have a protocol here", dataset=self.name, path=path
            )
        p = self.protocol
        scene_name = str(meta.get("scenario_id", meta.get("id", scene_id)))
        allowed = None
        if self._challenge is not None:
            allowed = {key.split("_")[0] for key in self._challenge.get(scene_name, [])}
        try:
            tracks = {
                str(tid): (
                    str(tr["type"]),
                    str(tr.get("metadata", {}).get("type", tr["type"])),
                    np.asarray(tr["state"]["position"], dtype=np.float64)[::NUSCENES_KEYFRAME_EVERY, :2],
                    np.asarray(tr["state"]["heading"], dtype=np.float64).reshape(-1)[::NUSCENES_KEYFRAME_EVERY],
                    np.asarray(tr["state"]["valid"]).astype(bool).reshape(-1)[::NUSCENES_KEYFRAME_EVERY],
                    np.array([np.nanmax(np.asarray(tr["state"].get("length", [4.5]), dtype=np.float64)),
                              np.nanmax(np.asarray(tr["state"].get("width", [2.0]), dtype=np.float64))]),
                )
                for tid, tr in sorted(data["tracks"].items())
            }
            ts = np.asarray(meta["ts"], dtype=np.float64)[::NUSCENES_KEYFRAME_EVERY]
        except (KeyError, TypeError, ValueError, IndexError) as exc:
            raise DataFormatError(f"track arrays malformed ({type(exc).__name__}: {exc})", dataset=self.name, path=path) from None
        h, t = p.history_steps, p.future_steps
        map_ref = MapRef("scenarionet", str(path), str(meta.get("map", "")))
        ids = list(tracks)
        for present in range(h - 1, ts.size - t):
            lo, hi = present - h + 1, present + t + 1
            for aid in ids:
                kind, category, xy, heading, valid, size = tracks[aid]
                if kind != "VEHICLE" or aid == str(meta.get("sdc_id", "ego")):
                    continue
                if allowed is not None and aid not in allowed:
                    continue
                if not valid[lo:hi].all() or np.linalg.norm(xy[hi - 1] - xy[lo]) < MOVING_DISPLACEMENT_M:
                    continue
                hist = xy[lo : present + 1]
                state = finite_difference_state(hist, heading[lo : present + 1], valid[lo : present + 1], p.hz, p.stride_steps)
                vel = np.zeros_like(hist)
                vel[1:] = np.diff(hist, axis=0) * p.hz
                others = [o for o in ids if o != aid and tracks[o][4][lo : present + 1].any()]
                yield Sample(
                    dataset=self.name,
                    split=self.split,
                    protocol=p.name,
                    scene_id=scene_name,
                    agent_id=aid,
                    frame_id=str(present * NUSCENES_KEYFRAME_EVERY),
                    timestamp_s=float(ts[present]),
                    hz=p.hz,
                    agent_category=category,
                    agent_size_m=size,
                    history_xy=hist,
                    history_heading=heading[lo : present + 1],
                    history_velocity=vel,
                    history_valid=valid[lo : present + 1],
                    future_xy=xy[present + 1 : hi],
                    future_valid=valid[present + 1 : hi],
                    speed_mps=state.speed_mps,
                    accel_mps2=state.accel_mps2,
                    yaw_rate_radps=state.yaw_rate_radps,
                    neighbour_ids=tuple(others),
                    neighbour_categories=tuple(tracks[o][1] for o in others),
                    neighbour_xy=np.stack([tracks[o][2][lo : present + 1] for o in others]) if others else np.zeros((0, h, 2)),
                    neighbour_heading=np.stack([tracks[o][3][lo : present + 1] for o in others]) if others else np.zeros((0, h)),
                    neighbour_valid=np.stack([tracks[o][4][lo : present + 1] for o in others]) if others else np.zeros((0, h), bool),
                    neighbour_size_m=np.stack([tracks[o][5] for o in others]) if others else np.zeros((0, 2)),
                    map_ref=map_ref,
                )

    def load_map(self, ref: MapRef) -> MapGeometry:
        data = safe_load_pickle(ref.path, dataset=self.name)
        features = data.get("map_features", {}) if isinstance(data, dict) else {}
        lanes, areas, crossings = [], [], []
        for _, feat in sorted(features.items()):
            kind = str(feat.get("type", ""))
            if kind.startswith("LANE") and "polyline" in feat:
                lanes.append(np.asarray(feat["polyline"], dtype=np.float64)[:, :2])
                if "polygon" in feat:
                    areas.append(np.asarray(feat["polygon"], dtype=np.float64)[:, :2])
            elif kind == "CROSSWALK" and "polygon" in feat:
                crossings.append(np.asarray(feat["polygon"], dtype=np.float64)[:, :2])
        return MapGeometry(drivable_areas=tuple(areas), lane_centerlines=tuple(lanes), crossings=tuple(crossings))
