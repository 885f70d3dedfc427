"""nuScenes prediction challenge through nuscenes-devkit.

`NuScenes` reads the tables under `<dataroot>/<version>/`, `PredictHelper` walks the
annotation links, `get_prediction_challenge_split` gives the `{instance}_{sample}` tokens
of a split from `<dataroot>/maps/prediction/prediction_scenes.json`, and `NuScenesMap`
reads `<dataroot>/maps/expansion/<map>.json` when a map is needed. Samples follow the
token order of the split file. Positions are global-frame metres, yaw from the annotation
quaternion; speed, acceleration and yaw rate are the devkit's (NaN -> 0, as its physics
baselines do).
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from functools import cached_property, lru_cache
from pathlib import Path
from typing import Any, Final

import numpy as np

from adapters.base import DatasetAdapter
from bench.errors import DataFormatError, MissingDataError, MissingMapError, UnknownNameError
from bench.geometry import quaternion_yaw
from bench.protocols import NUSCENES_CHALLENGE, Protocol
from bench.schema import MapGeometry, MapRef, Sample
from bench.typing import NDArrayAny

TABLES: Final = (
    "category", "attribute", "visibility", "instance", "sensor", "calibrated_sensor", "ego_pose",
    "log", "scene", "sample", "sample_data", "sample_annotation", "map",
)
SPLITS_BY_VERSION: Final = {
    "v1.0-mini": ("mini_train", "mini_val"),
    "v1.0-trainval": ("train", "train_val", "val"),
}


def _nan_to_zero(value: float) -> float:
    return 0.0 if np.isnan(value) else float(value)


class NuScenesAdapter(DatasetAdapter):
    """The nuScenes prediction challenge (2 Hz; 1 s history by default, 6 s future)."""

    name = "nuscenes"
    splits = ("mini_train", "mini_val", "train", "train_val", "val")

    def __init__(
        self,
        dataroot: Path | str,
        split: str | None = None,
        version: str | None = None,
        protocol: Protocol = NUSCENES_CHALLENGE,
    ) -> None:
        self._protocol = protocol
        root = Path(dataroot).expanduser()
        present = sorted(v for v in SPLITS_BY_VERSION if (root / v).is_dir()) if root.is_dir() else []
        if version is None:
            if not root.is_dir():
                raise MissingDataError("dataroot does not exist", dataset=self.name, path=root)
            if not present:
                raise MissingDataError(
                    f"no nuScenes version folder ({', '.join(SPLITS_BY_VERSION)}) under the dataroot", dataset=self.name, path=root
                )
            version = "v1.0-trainval" if "v1.0-trainval" in present else present[0]
        elif version not in SPLITS_BY_VERSION:
            raise UnknownNameError(f"unknown version {version!r}; known: {', '.join(SPLITS_BY_VERSION)}", dataset=self.name, path=root)
        elif root.is_dir() and version not in present:
            raise MissingDataError(f"version {version} is not here (found: {', '.join(present) or 'none'})", dataset=self.name, path=root / version)
        self.version = version
        super().__init__(root, split)

    @property
    def protocol(self) -> Protocol:
        return self._protocol

    def available_splits(self) -> tuple[str, ...]:
        return SPLITS_BY_VERSION[self.version]

    def default_split(self) -> str:
        return "mini_val" if self.version == "v1.0-mini" else "val"

    @cached_property
    def helper(self) -> Any:
        """The devkit's `PredictHelper` over the loaded tables."""
        from nuscenes import NuScenes
        from nuscenes.prediction import PredictHelper

        table_dir = self.dataroot / self.version
        for table in TABLES:
            if not (table_dir / f"{table}.json").is_file():
                raise MissingDataError(f"table {table}.json is missing", dataset=self.name, path=table_dir / f"{table}.json")
        try:
            nusc = NuScenes(version=self.version, dataroot=str(self.dataroot), verbose=False)
        except json.JSONDecodeError:
            raise self._find_bad_table(table_dir) from None
        except (KeyError, IndexError, AssertionError, TypeError) as exc:
            raise DataFormatError(f"tables are inconsistent ({type(exc).__name__}: {exc})", dataset=self.name, path=table_dir) from None
        return PredictHelper(nusc)

    def _find_bad_table(self, table_dir: Path) -> DataFormatError:
        for table in TABLES:
            path = table_dir / f"{table}.json"
            try:
                json.loads(path.read_text())
            except (json.JSONDecodeError, UnicodeDecodeError) as exc:
                return DataFormatError(f"malformed JSON ({exc})", dataset=self.name, path=path)
        return DataFormatError("malformed JSON table", dataset=self.name, path=table_dir)

    @cached_property
    def tokens(self) -> list[str]:
        """`{instance}_{sample}` tokens of the split, in the split file's order."""
        from nuscenes.eval.prediction.splits import get_prediction_challenge_split

        path = self.dataroot / "maps" / "prediction" / "prediction_scenes.json"
        if not path.is_file():
            raise MissingDataError("prediction_scenes.json is missing", dataset=self.name, path=path)
        try:
            return list(get_prediction_challenge_split(self.split, dataroot=str(self.dataroot)))
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise DataFormatError(f"malformed JSON ({exc})", dataset=self.name, path=path) from None
        except (AttributeError, TypeError) as exc:
            raise DataFormatError(f"expected {{scene_name: [tokens]}} ({exc})", dataset=self.name, path=path) from None

    @cached_property
    def _grouped(self) -> dict[str, list[str]]:
        """Split tokens grouped by scene name, scenes in first-appearance order."""
        grouped: dict[str, list[str]] = {}
        for token in self.tokens:
            sample = token.split("_", 1)[1]
            scene = self.helper.data.get("scene", self.helper.data.get("sample", sample)["scene_token"])["name"]
            grouped.setdefault(scene, []).append(token)
        return grouped

    def scene_ids(self) -> list[str]:
        return list(self._grouped)

    def iter_scene(self, scene_id: str) -> Iterator[Sample]:
        for token in self._grouped[scene_id]:
            yield self.sample_for_token(token, scene_id)

    def sample_for_token(self, token: str, scene_id: str = "") -> Sample:
        """The sample of one `{instance}_{sample}` token."""
        instance, sample_token = token.split("_", 1)
        helper, p = self.helper, self.protocol
        try:
            current = helper.get_sample_annotation(instance, sample_token)
        except KeyError:
            raise DataFormatError(f"token {token} has no sample_annotation", dataset=self.name, path=self.dataroot / self.version) from None
        past = helper.get_past_for_agent(instance, sample_token, p.history_s, in_agent_frame=False, just_xy=False)
        records = [*reversed(past[: p.history_steps - 1]), current]
        future = helper.get_future_for_agent(instance, sample_token, p.horizon_s, in_agent_frame=False)
        xy, heading, valid = self._pad(records, p.history_steps)
        fut = np.zeros((p.future_steps, 2))
        fut_valid = np.zeros(p.future_steps, bool)
        fut[: len(future)] = np.asarray(future).reshape(-1, 2)[: p.future_steps]
        fut_valid[: len(future)] = True
        vel = np.zeros_like(xy)
        vel[1:] = np.where(valid[1:, None] & valid[:-1, None], np.diff(xy, axis=0) * p.hz, 0.0)
        others = [a for a in helper.get_annotations_for_sample(sample_token) if a["instance_token"] != instance]
        n_hist = [self._pad(self._walk_back(a, p.history_steps), p.history_steps) for a in others]
        timestamp = helper.data.get("sample", sample_token)["timestamp"] * 1e-6
        size = current["size"]  # [width, length, height]
        return Sample(
            dataset=self.name,
            split=self.split,
            protocol=p.name,
            scene_id=scene_id,
            agent_id=instance,
            frame_id=sample_token,
            timestamp_s=timestamp,
            hz=p.hz,
            agent_category=self._category(instance),
            agent_size_m=np.array([size[1], size[0]]),
            history_xy=xy,
            history_heading=heading,
            history_velocity=vel,
            history_valid=valid,
            future_xy=fut,
            future_valid=fut_valid,
            speed_mps=_nan_to_zero(helper.get_velocity_for_agent(instance, sample_token)),
            accel_mps2=_nan_to_zero(helper.get_acceleration_for_agent(instance, sample_token)),
            yaw_rate_radps=_nan_to_zero(helper.get_heading_change_rate_for_agent(instance, sample_token)),
            neighbour_ids=tuple(a["instance_token"] for a in others),
            neighbour_categories=tuple(self._category(a["instance_token"]) for a in others),
            neighbour_xy=np.stack([h[0] for h in n_hist]) if others else np.zeros((0, p.history_steps, 2)),
            neighbour_heading=np.stack([h[1] for h in n_hist]) if others else np.zeros((0, p.history_steps)),
            neighbour_valid=np.stack([h[2] for h in n_hist]) if others else np.zeros((0, p.history_steps), bool),
            neighbour_size_m=np.array([[a["size"][1], a["size"][0]] for a in others]).reshape(-1, 2),
            map_ref=MapRef("nuscenes", str(self.dataroot), helper.get_map_name_from_sample_token(sample_token)),
        )

    def _category(self, instance: str) -> str:
        data = self.helper.data
        return str(data.get("category", data.get("instance", instance)["category_token"])["name"])

    def _walk_back(self, annotation: dict[str, Any], steps: int) -> list[dict[str, Any]]:
        out = [annotation]
        while len(out) < steps and out[0]["prev"]:
            out.insert(0, self.helper.data.get("sample_annotation", out[0]["prev"]))
        return out

    @staticmethod
    def _pad(records: list[dict[str, Any]], steps: int) -> tuple[NDArrayAny, NDArrayAny, NDArrayAny]:
        xy = np.zeros((steps, 2))
        heading = np.zeros(steps)
        valid = np.zeros(steps, bool)
        n = len(records)
        xy[steps - n :] = np.array([r["translation"][:2] for r in records], dtype=np.float64)
        heading[steps - n :] = quaternion_yaw(np.array([r["rotation"] for r in records], dtype=np.float64))
        valid[steps - n :] = True
        return xy, heading, valid

    def load_map(self, ref: MapRef) -> MapGeometry:
        return load_nuscenes_map(Path(ref.path), ref.name)


@lru_cache(maxsize=4)
def load_nuscenes_map(dataroot: Path, map_name: str) -> MapGeometry:
    """Drivable areas, discretised lane centrelines (1 m) and crossings of one map."""
    from nuscenes.map_expansion.map_api import NuScenesMap

    path = dataroot / "maps" / "expansion" / f"{map_name}.json"
    if not path.is_file():
        raise MissingMapError(f"map expansion for {map_name} is missing", dataset="nuscenes", path=path)
    try:
        nmap = NuScenesMap(dataroot=str(dataroot), map_name=map_name)
    except (json.JSONDecodeError, KeyError, TypeError) as exc:
        raise DataFormatError(f"malformed map expansion ({type(exc).__name__}: {exc})", dataset="nuscenes", path=path) from None

    def ring(coords: Any) -> NDArrayAny:
        return np.asarray(coords, dtype=np.float64)[:-1]

    areas, holes = [], []
    for rec in nmap.drivable_area:
        for tok in rec["polygon_tokens"]:
            poly = nmap.extract_polygon(tok)
            areas.append(ring(poly.exterior.coords))
            holes.append(tuple(ring(h.coords) for h in poly.interiors))
    lane_tokens = [r["token"] for r in nmap.lane + nmap.lane_connector]
    lanes = nmap.discretize_lanes(lane_tokens, 1.0)
    centerlines = [np.asarray(lanes[t], dtype=np.float64)[:, :2] for t in lane_tokens if len(lanes[t]) >= 2]
    crossings = [ring(nmap.extract_polygon(r["polygon_token"]).exterior.coords) for r in nmap.ped_crossing]
    return MapGeometry(drivable_areas=tuple(areas), drivable_holes=tuple(holes), lane_centerlines=tuple(centerlines),
                       crossings=tuple(crossings))
