"""nuScenes prediction challenge through nuscenes-devkit.

`NuScenes` reads the tables under `<dataroot>/<version>/` (as `CheckedNuScenes`, which reads
and checks each table, see `adapters.nuscenes_tables`), `PredictHelper` walks the annotation
links, the split's `{instance}_{sample}` tokens come from
`<dataroot>/maps/prediction/prediction_scenes.json` (checked by
`adapters.readers.read_prediction_scenes`, scenes as `get_prediction_challenge_split` takes
them), and `NuScenesMap` reads `<dataroot>/maps/expansion/<map>.json` when a map is needed.
Samples follow the token order of the split file. Positions are global-frame metres, yaw
from the annotation quaternion; speed, acceleration and yaw rate are the devkit's
(NaN -> 0, as its physics baselines do).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from functools import cached_property, lru_cache
from pathlib import Path
from typing import Any, Final

import numpy as np

from adapters.base import DatasetAdapter
from adapters.readers import (
    check_records,
    float_array,
    json_kind,
    read_json,
    read_prediction_scenes,
)
from bench.core.errors import DataFormatError, MissingDataError, MissingMapError, UnknownNameError
from bench.core.geometry import quaternion_yaw
from bench.core.jsonio import JsonType
from bench.core.protocols import NUSCENES_CHALLENGE, Protocol
from bench.core.schema import MapGeometry, MapRef, Sample
from bench.core.typing import NDArrayAny, NDArrayFloat
from bench.core.validate import bad_coordinate_rows, check_coordinates

TABLES: Final = (
    "category",
    "attribute",
    "visibility",
    "instance",
    "sensor",
    "calibrated_sensor",
    "ego_pose",
    "log",
    "scene",
    "sample",
    "sample_data",
    "sample_annotation",
    "map",
)
SPLITS_BY_VERSION: Final = {
    "v1.0-mini": ("mini_train", "mini_val"),
    "v1.0-trainval": ("train", "train_val", "val"),
}
TRAIN_VAL_SCENES: Final = 200  # the devkit's NUM_IN_TRAIN_VAL: training scenes held out as train_val
MAP_NAMES: Final = ("singapore-onenorth", "singapore-hollandvillage", "singapore-queenstown", "boston-seaport")
VALUE_COLUMNS: Final = ("x", "y", "qw", "qx", "qy", "qz", "length", "width", "height")


def _nan_to_zero(value: float) -> float:
    return 0.0 if np.isnan(value) else float(value)


def _bad_annotations(values: NDArrayFloat) -> NDArrayAny:
    """(N,) annotations with a non-finite or out-of-range value, or a zero rotation quaternion."""
    return np.asarray(bad_coordinate_rows(values) | ~np.any(values[:, 2:6], axis=1))


@dataclass(frozen=True)
class _Neighbour:
    """One neighbour's history up to an annotation (see `NuScenesAdapter._neighbour_block`)."""

    instance: str
    category: str
    xy: NDArrayFloat
    heading: NDArrayFloat
    valid: NDArrayAny
    size: NDArrayFloat
    bad_tokens: tuple[str, ...]


@dataclass
class _SceneMemo:
    """Per scene: each annotation's (9,) values and each annotation's neighbour history, by token."""

    scene_token: str
    values: dict[str, NDArrayFloat] = field(default_factory=dict)
    neighbours: dict[str, _Neighbour] = field(default_factory=dict)


class NuScenesAdapter(DatasetAdapter):
    """The nuScenes prediction challenge (2 Hz; 1 s history by default, 6 s future)."""

    name = "nuscenes"
    splits = ("mini_train", "mini_val", "train", "train_val", "val")
    has_maps = True  # every sample names its log's map (the expansion JSON is read when needed)
    submission_format = "nuscenes-json"
    default_flavour = "paper"
    embedded = True
    open_options = frozenset({"version"})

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
                    f"no nuScenes version folder ({', '.join(SPLITS_BY_VERSION)}) under the dataroot",
                    dataset=self.name,
                    path=root,
                )
            version = "v1.0-trainval" if "v1.0-trainval" in present else present[0]
        elif version not in SPLITS_BY_VERSION:
            raise UnknownNameError(
                f"unknown version {version!r}; known: {', '.join(SPLITS_BY_VERSION)}", dataset=self.name, path=root
            )
        elif root.is_dir() and version not in present:
            raise MissingDataError(
                f"version {version} is not here (found: {', '.join(present) or 'none'})",
                dataset=self.name,
                path=root / version,
            )
        self.version = version
        super().__init__(root, split)

    @property
    def protocol(self) -> Protocol:
        """`NUSCENES_CHALLENGE` (2 Hz, 1 s history incl. the present, 6 s future) unless another was given."""
        return self._protocol

    def available_splits(self) -> tuple[str, ...]:
        """The challenge splits of the version: `mini_train`, `mini_val` (v1.0-mini) or `train`,
        `train_val`, `val` (v1.0-trainval); the split file decides which have samples."""
        return SPLITS_BY_VERSION[self.version]

    def default_split(self) -> str:
        """`mini_val` for v1.0-mini, else `val`."""
        return "mini_val" if self.version == "v1.0-mini" else "val"

    @cached_property
    def helper(self) -> Any:
        """The devkit's `PredictHelper` over the tables, read and checked by `CheckedNuScenes`."""
        from nuscenes.prediction import PredictHelper

        from adapters.nuscenes_tables import CheckedNuScenes

        table_dir = self.dataroot / self.version
        for table in TABLES:
            if not (table_dir / f"{table}.json").exists():
                raise MissingDataError(
                    f"table {table}.json is missing", dataset=self.name, path=table_dir / f"{table}.json"
                )
        return PredictHelper(CheckedNuScenes(version=self.version, dataroot=str(self.dataroot), verbose=False))

    @property
    def split_file(self) -> Path:
        """The challenge's split file, `<dataroot>/maps/prediction/prediction_scenes.json`."""
        return self.dataroot / "maps" / "prediction" / "prediction_scenes.json"

    def extra_source_files(self) -> list[Path]:
        """The challenge's split file, which chooses the split's instances."""
        return [self.split_file] if self.split_file.is_file() else []

    def split_folder(self) -> Path:
        """`<dataroot>/<version>`, the folder of the tables the split's tokens point into."""
        return self.dataroot / self.version

    def no_samples_hint(self) -> str:
        """Here a split comes out empty when the split file lists no token for any of its scenes."""
        return "maps/prediction/prediction_scenes.json lists no instance of its scenes"

    @cached_property
    def tokens(self) -> list[str]:
        """`{instance}_{sample}` tokens of the split, in the split file's order.

        The split's scenes are nuscenes-devkit's (`create_splits_scenes`; the first 200
        training scenes are `train_val`), taken as `get_prediction_challenge_split` takes
        them; the file itself is read and checked by `read_prediction_scenes`.
        """
        from nuscenes.utils.splits import create_splits_scenes

        path = self.split_file
        if not path.exists():
            raise MissingDataError("prediction_scenes.json is missing", dataset=self.name, path=path)
        by_scene = read_prediction_scenes(path, dataset=self.name)
        scenes = create_splits_scenes()["train" if self.split == "train_val" else self.split]
        if self.split == "train":
            scenes = scenes[TRAIN_VAL_SCENES:]
        elif self.split == "train_val":
            scenes = scenes[:TRAIN_VAL_SCENES]
        return [token for scene in scenes for token in by_scene.get(scene, [])]

    @cached_property
    def _grouped(self) -> dict[str, list[str]]:
        """Split tokens grouped by scene name, scenes in first-appearance order; every token
        must name a sample of sample.json and an annotation of its instance there."""
        grouped: dict[str, list[str]] = {}
        data = self.helper.data
        if self.tokens and not data.sample_annotation:  # the empty table is at fault, not the split file
            raise DataFormatError(
                f"holds no records (an empty list); the {len(self.tokens)} instances the split file lists for "
                f"split {self.split} need their annotations",
                dataset=self.name,
                path=self._annotation_file,
            )
        for token in self.tokens:
            instance, sample = token.split("_", 1)
            try:
                record = data.get("sample", sample)
            except KeyError:
                raise DataFormatError(
                    f"token {token}: sample {sample} is not in sample.json", dataset=self.name, path=self.split_file
                ) from None
            if (sample, instance) not in self.helper.inst_sample_to_ann:
                raise DataFormatError(
                    f"token {token}: instance {instance} has no annotation at sample {sample}",
                    dataset=self.name,
                    path=self.split_file,
                )
            grouped.setdefault(data.get("scene", record["scene_token"])["name"], []).append(token)
        return grouped

    def scene_ids(self) -> list[str]:
        """Scene names of the split's tokens (`scene-0103`, ...), in first-appearance order of the split file."""
        return list(self._grouped)

    def iter_scene(self, scene_id: str) -> Iterator[Sample]:
        """One sample per `{instance}_{sample}` token of the scene, in the split file's order (global frame)."""
        for token in self._grouped[scene_id]:
            yield self.sample_for_token(token, scene_id)

    def sample_for_token(self, token: str, scene_id: str = "") -> Sample:
        """The sample of one `{instance}_{sample}` token.

        The instance's history and future annotations are scored or conditioned on: a
        translation, rotation or size that is non-finite or beyond 1e6 is an error naming
        sample_annotation.json, the instance and the record. A neighbour's bad annotation is
        a missing frame, counted once per scene.
        """
        instance, sample_token = token.split("_", 1)
        helper, p = self.helper, self.protocol
        try:
            current = helper.get_sample_annotation(instance, sample_token)
        except KeyError:
            raise DataFormatError(
                f"token {token} has no sample_annotation", dataset=self.name, path=self.split_file
            ) from None
        past = helper.get_past_for_agent(instance, sample_token, p.history_s, in_agent_frame=False, just_xy=False)
        records = [*reversed(past[: p.history_steps - 1]), current]
        future = helper.get_future_for_agent(instance, sample_token, p.horizon_s, in_agent_frame=False, just_xy=False)[
            : p.future_steps
        ]
        sample_record = helper.data.get("sample", sample_token)
        memo = self._scene_memo(str(sample_record["scene_token"]))
        agent = self._values(records + future, memo)
        self._check_agent(instance, records + future, agent)
        xy, heading, valid, _ = self._pad(agent[: len(records)], p.history_steps)
        fut = np.zeros((p.future_steps, 2))
        fut_valid = np.zeros(p.future_steps, bool)
        fut[: len(future)] = agent[len(records) :, 0:2]
        fut_valid[: len(future)] = True
        vel = np.zeros_like(xy)
        vel[1:] = np.where(valid[1:, None] & valid[:-1, None], np.diff(xy, axis=0) * p.hz, 0.0)
        neighbours = []
        bad_by_scene: dict[str, set[str]] = self.__dict__.setdefault("_bad_tokens", {})
        bad_tokens = bad_by_scene.setdefault(scene_id, set())
        for a in helper.get_annotations_for_sample(sample_token):
            if a["instance_token"] == instance:
                continue
            block = memo.neighbours.get(a["token"])
            if block is None:
                block = memo.neighbours[a["token"]] = self._neighbour_block(a, p.history_steps, memo)
            bad_tokens.update(block.bad_tokens)
            if block.valid.any():
                neighbours.append(block)
        self.note_bad_neighbour_frames(scene_id, len(bad_tokens))
        timestamp = sample_record["timestamp"] * 1e-6
        map_name = helper.get_map_name_from_sample_token(sample_token)
        if map_name not in MAP_NAMES:
            raise DataFormatError(
                f"location {map_name[:40]!r} is not a nuScenes map ({', '.join(MAP_NAMES)})",
                dataset=self.name,
                path=self.dataroot / self.version / "log.json",
            )
        h = p.history_steps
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
            agent_size_m=agent[len(records) - 1, 6:8],
            history_xy=xy,
            history_heading=heading,
            history_velocity=vel,
            history_valid=valid,
            future_xy=fut,
            future_valid=fut_valid,
            speed_mps=_nan_to_zero(helper.get_velocity_for_agent(instance, sample_token)),
            accel_mps2=_nan_to_zero(helper.get_acceleration_for_agent(instance, sample_token)),
            yaw_rate_radps=_nan_to_zero(helper.get_heading_change_rate_for_agent(instance, sample_token)),
            neighbour_ids=tuple(n.instance for n in neighbours),
            neighbour_categories=tuple(n.category for n in neighbours),
            neighbour_xy=np.stack([n.xy for n in neighbours]) if neighbours else np.zeros((0, h, 2)),
            neighbour_heading=np.stack([n.heading for n in neighbours]) if neighbours else np.zeros((0, h)),
            neighbour_valid=np.stack([n.valid for n in neighbours]) if neighbours else np.zeros((0, h), bool),
            neighbour_size_m=np.stack([n.size for n in neighbours]) if neighbours else np.zeros((0, 2)),
            map_ref=MapRef("nuscenes", str(self.dataroot), map_name),
        )

    @cached_property
    def _annotation_file(self) -> Path:
        return self.dataroot / self.version / "sample_annotation.json"

    def _row(self, record: dict[str, Any]) -> str:
        """A record's row in sample_annotation.json: its index there and its token."""
        return f"{self.helper.data.getind('sample_annotation', record['token'])} (annotation {record['token']})"

    def _scene_memo(self, scene_token: str) -> _SceneMemo:
        """What the samples of the scene `scene_token` (sample.json's `scene_token`) share:
        annotation values and neighbour histories. One scene's worth is kept, so memory does
        not grow with the split, however the samples are asked for."""
        memo: _SceneMemo | None = self.__dict__.get("_memo")
        if memo is None or memo.scene_token != scene_token:
            memo = self.__dict__["_memo"] = _SceneMemo(scene_token)
        return memo

    def _values(self, records: list[dict[str, Any]], memo: _SceneMemo | None = None) -> NDArrayFloat:
        """(N, 9) [x, y, qw, qx, qy, qz, length, width, height] of annotation records, metres.

        A field of the wrong shape or not numeric is an error naming the record. With `memo`,
        each record is converted once per scene (an annotation is read by every sample whose
        history or future holds it).
        """
        out = np.zeros((len(records), len(VALUE_COLUMNS)))
        for i, r in enumerate(records):
            row = memo.values.get(r["token"]) if memo is not None else None
            if row is None:
                row = self._record_values(r)
                if memo is not None:
                    memo.values[r["token"]] = row
            out[i] = row
        return out

    def _record_values(self, r: dict[str, Any]) -> NDArrayFloat:
        """(9,) values of one annotation record (see `_values`)."""
        out = np.zeros(len(VALUE_COLUMNS))
        where: dict[str, Any] = {"dataset": self.name, "path": self._annotation_file}
        translation, rotation, size = r["translation"], r["rotation"], r["size"]
        out[0:2] = float_array(translation, ((2, 3),), what=lambda: f"row {self._row(r)}: translation", **where)[:2]
        out[2:6] = float_array(rotation, (4,), what=lambda: f"row {self._row(r)}: rotation", **where)
        width, length, height = float_array(size, (3,), what=lambda: f"row {self._row(r)}: size", **where)  # [w, l, h]
        out[6:9] = (length, width, height)
        return out

    def _neighbour_block(self, annotation: dict[str, Any], steps: int, memo: _SceneMemo) -> _Neighbour:
        """The history of the instance of `annotation` up to it, as a neighbour sees it:
        (steps, 2) positions, (steps,) yaw and valid, (2,) size; bad annotations are missing
        frames, and their tokens are kept for the scene's count."""
        walked = self._walk_back(annotation, steps)
        values = self._values(walked, memo)
        bad = _bad_annotations(values)
        xy, heading, valid, size = self._pad(values, steps, bad)
        instance = str(annotation["instance_token"])
        return _Neighbour(
            instance=instance,
            category=self._category(instance) if valid.any() else "",
            xy=xy,
            heading=heading,
            valid=valid,
            size=size,
            bad_tokens=tuple(r["token"] for r, b in zip(walked, bad, strict=True) if b),
        )

    def _check_agent(self, instance: str, records: list[dict[str, Any]], values: NDArrayFloat) -> None:
        """The predicted instance's annotations are scored or conditioned on: none may be bad."""
        zero = np.flatnonzero(~np.any(values[:, 2:6], axis=1))
        if not zero.size and not bad_coordinate_rows(values).any():
            return
        rows = [self._row(r) for r in records]
        check_coordinates(
            values,
            what=f"instance {instance}",
            rows=rows,
            columns=VALUE_COLUMNS,
            dataset=self.name,
            path=self._annotation_file,
        )
        if zero.size:
            raise DataFormatError(
                f"instance {instance}, row {rows[zero[0]]}: rotation is the zero quaternion",
                dataset=self.name,
                path=self._annotation_file,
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
    def _pad(
        values: NDArrayFloat, steps: int, bad: NDArrayAny | None = None
    ) -> tuple[NDArrayFloat, NDArrayFloat, NDArrayAny, NDArrayFloat]:
        """Right-aligned (steps, 2) positions, (steps,) yaw and (steps,) valid of annotation
        `values` (oldest first, as `_values` gives them), and the (2,) length, width of the
        latest good one; `bad` rows are missing frames."""
        is_bad = np.zeros(len(values), bool) if bad is None else np.asarray(bad, bool)
        xy = np.zeros((steps, 2))
        heading = np.zeros(steps)
        valid = np.zeros(steps, bool)
        good = np.flatnonzero(~is_bad)
        at = steps - len(values) + good
        xy[at] = values[good, 0:2]
        heading[at] = quaternion_yaw(values[good, 2:6])
        valid[at] = True
        size = values[good[-1], 6:8] if good.size else np.zeros(2)
        return xy, heading, valid, size

    def load_map(self, ref: MapRef) -> MapGeometry:
        """The map expansion `<dataroot>/maps/expansion/<map>.json` (`load_nuscenes_map`), global-frame metres."""
        return load_nuscenes_map(Path(ref.path), ref.name)


# The layers of a map expansion, as NuScenesMap loads them, with the fields checked before it does
# (`float`: any JSON number, integers included).
MAP_LIST_LAYERS: Final[dict[str, dict[str, JsonType]]] = {
    "polygon": {"token": str, "exterior_node_tokens": list, "holes": list},
    "line": {"token": str, "node_tokens": list},
    "node": {"token": str, "x": float, "y": float},
    "drivable_area": {"token": str, "polygon_tokens": list},
    **{
        layer: {"token": str, "polygon_token": str}
        for layer in ("road_segment", "road_block", "lane", "ped_crossing", "walkway", "stop_line", "carpark_area")
    },
    **{layer: {"token": str, "line_token": str} for layer in ("road_divider", "lane_divider", "traffic_light")},
    "lane_connector": {"token": str},
}
MAP_DICT_LAYERS: Final = ("arcline_path_3", "connectivity")


def check_map_expansion(path: Path) -> None:
    """Refuse a map expansion that nuscenes-devkit could not load, naming the file and what
    is wrong: not UTF-8 JSON, not an object (or an empty one), older than v1.3, a layer
    missing or of the wrong type, a record without a field it needs."""
    where: dict[str, Any] = {"dataset": "nuscenes", "path": path}
    data = read_json(path, dataset="nuscenes", what="map expansion")
    if not isinstance(data, dict):
        raise DataFormatError(f"map expansion holds a JSON {json_kind(data)}, expected an object", **where)
    if not data:
        raise DataFormatError("map expansion is an empty JSON object", **where)
    version = data.get("version")
    if not isinstance(version, str) or version < "1.3":
        raise DataFormatError(
            f"map expansion version {version!r} is not 1.3 or later (nuscenes-devkit needs 1.3+)", **where
        )
    edge = data.get("canvas_edge")
    if not (isinstance(edge, list) and len(edge) == 2 and all(isinstance(v, (int, float)) for v in edge)):
        raise DataFormatError("map expansion canvas_edge is not [width, height]", **where)
    for layer, fields in MAP_LIST_LAYERS.items():
        if layer not in data:
            raise DataFormatError(f"map expansion lacks the {layer} layer", **where)
        check_records(data[layer], fields, what=f"{layer} layer", **where)
    nodes = data["node"]
    check_coordinates(
        np.array([[n["x"], n["y"]] for n in nodes], dtype=np.float64).reshape(-1, 2),
        what="node layer",
        rows=[f"{i} (node {n['token']})" for i, n in enumerate(nodes)],
        **where,
    )
    for layer in MAP_DICT_LAYERS:
        if not isinstance(data.get(layer), dict):
            raise DataFormatError(
                f"map expansion {layer} is a JSON {json_kind(data.get(layer))}, expected an object", **where
            )


def _ring(coords: Any, what: str, path: Path) -> NDArrayFloat:
    """A shapely ring's vertices without the closing one, checked finite and within range."""
    ring = np.asarray(coords, dtype=np.float64)[:-1]
    check_coordinates(ring, what=what, dataset="nuscenes", path=path)
    return ring


@lru_cache(maxsize=4)
def load_nuscenes_map(dataroot: Path, map_name: str) -> MapGeometry:
    """Drivable areas, discretised lane centrelines (1 m), crossings and walkways of one map.

    The expansion is checked by `check_map_expansion` before NuScenesMap reads it; anything
    the devkit still refuses is one line naming the file; every vertex of the result is
    checked finite and within range.
    """
    from nuscenes.map_expansion.map_api import NuScenesMap

    path = dataroot / "maps" / "expansion" / f"{map_name}.json"
    if not path.exists():
        raise MissingMapError(f"map expansion for {map_name} is missing", dataset="nuscenes", path=path)
    check_map_expansion(path)
    try:
        nmap = NuScenesMap(dataroot=str(dataroot), map_name=map_name)
        shapes = [
            (rec["token"], nmap.extract_polygon(tok)) for rec in nmap.drivable_area for tok in rec["polygon_tokens"]
        ]
        lane_tokens = [r["token"] for r in nmap.lane + nmap.lane_connector]
        lanes = nmap.discretize_lanes(lane_tokens, 1.0)
        crossing_shapes = [(r["token"], nmap.extract_polygon(r["polygon_token"])) for r in nmap.ped_crossing]
        # the layer StaticLayerRasterizer draws third, over crossings (its default layer_names)
        walkway_shapes = [(r["token"], nmap.extract_polygon(r["polygon_token"])) for r in nmap.walkway]
        areas = [(tok, poly.exterior.coords, [h.coords for h in poly.interiors]) for tok, poly in shapes]
        crossing_rings = [(tok, poly.exterior.coords) for tok, poly in crossing_shapes]
        walkway_rings = [(tok, poly.exterior.coords) for tok, poly in walkway_shapes]
    except Exception as exc:  # noqa: BLE001 - the devkit and shapely raise many types for bad maps
        message = f"malformed map expansion ({type(exc).__name__}: {exc})".splitlines()[0]
        raise DataFormatError(message, dataset="nuscenes", path=path) from None
    exteriors = tuple(_ring(ext, f"drivable area {tok}", path) for tok, ext, _ in areas)
    holes = tuple(tuple(_ring(h, f"drivable area {tok} hole", path) for h in hs) for tok, _, hs in areas)
    centerlines = []
    for t in lane_tokens:
        if len(lanes[t]) >= 2:
            line = np.asarray(lanes[t], dtype=np.float64)[:, :2]
            check_coordinates(line, what=f"lane {t}", dataset="nuscenes", path=path)
            centerlines.append(line)
    crossings = tuple(_ring(ext, f"ped_crossing {tok}", path) for tok, ext in crossing_rings)
    walkways = tuple(_ring(ext, f"walkway {tok}", path) for tok, ext in walkway_rings)
    return MapGeometry(
        drivable_areas=exteriors,
        drivable_holes=holes,
        lane_centerlines=tuple(centerlines),
        crossings=crossings,
        walkways=walkways,
    )
