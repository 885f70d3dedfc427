"""Catalogue, dataset files: bad coordinates and broken dataset files through every command
that reads a dataset (issue 8, class 2 "Adapters" and class 3 "Dataset files" / "Messages
name the most specific thing").

Each case corrupts a private copy of a dataset (the embedded one, or ../shared/data when it
is present) and runs `data summary`, `eval --method cv|physics_oracle`, `eval --dac on`,
`raster` or `sets build` on it. It asserts exit 2 and one line naming the file at fault (and
for bad coordinates the track, the row and the value), no traceback, no NaN / inf printed,
the dataset copy unchanged and nothing written to the output folder.

Bad coordinates in a track the protocol scores or conditions on are errors; in a neighbour
track they are missing frames: the positive cases check such a dataset evaluates exactly as
the clean one does and that `data summary` counts the dropped frames.

Corrupted copies are built once per module and shared by the cases that read them (each
case checks the copy is left as it was).
"""

from __future__ import annotations

import json
import pickle
import shutil
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest

from tests.reliability.conftest import (
    Snapshot,
    assert_success,
    assert_user_error,
    copy_nuscenes_tables,
)

# --- pristine bases ------------------------------------------------------------------------------


@dataclass(frozen=True)
class Base:
    """A small dataroot: how to build it (`build(source, root)`), the dataset it is, the split to
    name (None: default), and the folder of the shared data it copies (`shared`: `source` is that
    folder, through the `shared_sample` fixture; empty: `source` is the embedded dataset)."""

    build: Callable[[Path, Path], None]
    dataset: str
    split: str | None
    shared: tuple[str, ...] = ()


def _writable(root: Path) -> None:
    """Copies of the read-only shared files must be writable to corrupt them."""
    for p in [root, *root.rglob("*")]:
        if not p.is_symlink():
            p.chmod(0o755 if p.is_dir() else 0o644)


def _av1(maps: bool) -> Callable[[Path, Path], None]:
    def build(embedded: Path, root: Path) -> None:
        (root / "val" / "data").mkdir(parents=True)
        for csv in sorted((embedded / "argoverse1" / "val" / "data").glob("*.csv"))[:3]:
            shutil.copy2(csv, root / "val" / "data" / csv.name)
        if maps:
            shutil.copytree(embedded / "argoverse1" / "map_files", root / "map_files")

    return build


def _av1_real(sample: Path, root: Path) -> None:
    shutil.copytree(sample / "data", root / "data")
    _writable(root)


def _av2(embedded: Path, root: Path) -> None:
    for scenario in sorted((embedded / "argoverse2" / "val").iterdir())[:2]:
        shutil.copytree(scenario, root / "val" / scenario.name)


def _av2_sensor(logs: Path, root: Path) -> None:
    log = sorted(p for p in logs.iterdir() if p.is_dir())[0]
    shutil.copytree(log, root / log.name)
    _writable(root)


def _nuscenes(embedded: Path, root: Path) -> None:
    """Tables, split file and mask PNGs copied; the map expansions (13 MB, read only for DAC
    and rasters) linked, until a case corrupts one (`_own_expansion`)."""
    copy_nuscenes_tables(embedded / "nuscenes", root)


def _scenarionet(src: Path, root: Path) -> None:
    for name in ("sd_nuscenes_v1.0-mini_scene-0553.pkl", "sd_nuscenes_v1.0-mini_scene-0757.pkl"):
        shutil.copyfile(src / name, root / name)
    _writable(root)


BASES: dict[str, Base] = {
    "av1": Base(_av1(maps=False), "argoverse1", "val"),
    "av1-maps": Base(_av1(maps=True), "argoverse1", "val"),
    "av1-real": Base(_av1_real, "argoverse1", None, shared=("argoverse1", "forecasting_sample")),
    "av2": Base(_av2, "argoverse2", "val"),
    "av2-sensor": Base(_av2_sensor, "argoverse2", None, shared=("av2", "sensor_logs")),
    "nuscenes": Base(_nuscenes, "nuscenes", "mini_val"),
    # the split named: `sets build` would prefer `train`
    "scenarionet": Base(_scenarionet, "scenarionet", "all", shared=("scenarionet", "nuscenes-mini")),
}

# --- corruptions -----------------------------------------------------------------------------------


@dataclass(frozen=True)
class Replace:
    """An edit that returns the file's new content (other edits change the parsed data in place
    and their return value is ignored)."""

    fn: Callable[[Any], Any]


@dataclass(frozen=True)
class ReadsShared:
    """A corruption that also reads a file of the shared data: `fn(root, shared_sample)`."""

    fn: Callable[[Path, Callable[..., Path]], None]


def _apply(edit: Callable[[Any], Any] | Replace, data: Any) -> Any:
    if isinstance(edit, Replace):
        return edit.fn(data)
    edit(data)
    return data


def _first(root: Path, pattern: str) -> Path:
    found = sorted(root.glob(pattern))
    assert found, f"no {pattern} under {root}"
    return found[0]


# Argoverse 1.1: CSV cells edited as text, so the file keeps its exact spelling elsewhere.


def _av1_csv(root: Path) -> Path:
    return _first(root, "val/data/*.csv") if (root / "val").is_dir() else _first(root, "data/*.csv")


def _csv_rows(path: Path, kind: str, frame: int) -> list[int]:
    """0-based data rows of tracks of OBJECT_TYPE `kind` at `frame`."""
    df = pd.read_csv(path)
    times = np.sort(df["TIMESTAMP"].unique())
    return [int(i) for i in df.index[(df["OBJECT_TYPE"] == kind) & (df["TIMESTAMP"] == times[frame])]]


def _set_cell(path: Path, row: int, column: str, text: str) -> None:
    lines = path.read_text().splitlines()
    header = lines[0].split(",")
    cells = lines[row + 1].split(",")
    cells[header.index(column)] = text
    lines[row + 1] = ",".join(cells)
    path.write_text("\n".join(lines) + "\n")


def av1_agent_cell(frame: int, column: str, text: str) -> Callable[[Path], None]:
    def corrupt(root: Path) -> None:
        csv = _av1_csv(root)
        _set_cell(csv, _csv_rows(csv, "AGENT", frame)[0], column, text)

    return corrupt


def av1_neighbour_cell(frame: int, column: str, text: str) -> Callable[[Path], None]:
    def corrupt(root: Path) -> None:
        csv = _av1_csv(root)
        _set_cell(csv, _csv_rows(csv, "OTHERS", frame)[0], column, text)

    return corrupt


def av1_rewrite(edit: Replace) -> Callable[[Path], None]:
    def corrupt(root: Path) -> None:
        csv = _av1_csv(root)
        _apply(edit, pd.read_csv(csv, dtype={"TRACK_ID": str})).to_csv(csv, index=False)

    return corrupt


def av1_folder_named_csv(root: Path) -> None:
    (root / "val" / "data" / "100.csv").mkdir()  # sorts before the real sequences (201, 202, ...)


def av1_no_sequences(root: Path) -> None:
    for csv in (root / "val" / "data").glob("*.csv"):
        csv.unlink()


def _mia(root: Path, name: str) -> Path:
    return root / "map_files" / name.format(city="MIA", id=10316)


VECTOR_MAP = "pruned_argoverse_{city}_{id}_vector_map.xml"


def av1_xml(old: str, new: str) -> Callable[[Path], None]:
    """Replace the first `old` of the MIA vector map (the city of the first sequence)."""

    def corrupt(root: Path) -> None:
        path = _mia(root, VECTOR_MAP)
        text = path.read_text()
        assert old in text, old
        path.write_text(text.replace(old, new, 1))

    return corrupt


def av1_npy(name: str, value: Callable[[np.ndarray], np.ndarray]) -> Callable[[Path], None]:
    def corrupt(root: Path) -> None:
        path = _mia(root, name)
        np.save(path, value(np.load(path)))

    return corrupt


# Argoverse 2 scenarios: the first scenario's parquet rewritten with pandas.


def _av2_parquet(root: Path) -> Path:
    return _first(root, "val/*/scenario_*.parquet")


def av2_edit(edit: Callable[[pd.DataFrame], Any] | Replace) -> Callable[[Path], None]:
    def corrupt(root: Path) -> None:
        path = _av2_parquet(root)
        _apply(edit, pd.read_parquet(path)).to_parquet(path)

    return corrupt


def av2_focal(timestep: int, column: str, value: float) -> Callable[[Path], None]:
    def edit(df: pd.DataFrame) -> None:
        df.loc[(df["track_id"] == df["focal_track_id"]) & (df["timestep"] == timestep), column] = value

    return av2_edit(edit)


def av2_track(category: int, timestep: int, column: str, value: float) -> Callable[[Path], None]:
    """`column` of the first non-focal track of `category` (0 track fragment, 1 unscored, 2 scored)."""

    def edit(df: pd.DataFrame) -> None:
        ids = df.loc[(df["object_category"] == category) & (df["track_id"] != df["focal_track_id"]), "track_id"]
        df.loc[(df["track_id"] == sorted(ids.unique())[0]) & (df["timestep"] == timestep), column] = value

    return av2_edit(edit)


def av2_map(edit: Callable[[dict[str, Any]], Any] | Replace) -> Callable[[Path], None]:
    """Rewrite the first scenario's log_map_archive JSON with `edit(data)` (its result, or the
    edited data when it returns None)."""

    def corrupt(root: Path) -> None:
        path = _first(root, "val/*/log_map_archive_*.json")
        path.write_text(json.dumps(_apply(edit, json.loads(path.read_text()))))

    return corrupt


def _first_record(layer: str) -> Callable[[dict[str, Any]], dict[str, Any]]:
    return lambda data: data[layer][sorted(data[layer], key=lambda k: int(k))[0]]


def write_bytes(pattern: str, data: bytes) -> Callable[[Path], None]:
    def corrupt(root: Path) -> None:
        _first(root, pattern).write_bytes(data)

    return corrupt


NOT_UTF8 = b'{"version": "1.3", "caf\xe9": 1}'


# Argoverse 2 sensor logs: feather tables rewritten with pandas.


def _first_sample(dataset: str, root: Path, split: str | None = None) -> Any:
    """The first sample of the pristine copy (to find a track the protocol surely predicts)."""
    from bench.datasets import open_dataset

    return next(iter(open_dataset(dataset, root, split)))


def av2_feather(name: str, edit: Callable[[pd.DataFrame], Any] | Replace) -> Callable[[Path], None]:
    def corrupt(root: Path) -> None:
        path = _first(root, f"*/{name}")
        _apply(edit, pd.read_feather(path)).reset_index(drop=True).to_feather(path)

    return corrupt


def av2_predicted(**values: float) -> Callable[[Path], None]:
    """Columns of the first sample's agent at its present frame."""

    def corrupt(root: Path) -> None:
        sample = _first_sample("argoverse2", root)
        path = _first(root, "*/annotations_with_ego.feather")
        ann = pd.read_feather(path)
        row = ann.index[(ann["track_uuid"] == sample.agent_id) & (ann["timestamp_ns"] == int(sample.frame_id))][0]
        for column, value in values.items():
            ann.loc[row, column] = value
        ann.to_feather(path)

    return corrupt


def av2_pose_nan(root: Path) -> None:
    """The ego pose at the first sample's present frame (its timestamp is used)."""
    sample = _first_sample("argoverse2", root)
    path = _first(root, "*/city_SE3_egovehicle.feather")
    poses = pd.read_feather(path)
    poses.loc[poses.index[poses["timestamp_ns"] == int(sample.frame_id)][0], "tx_m"] = np.nan
    poses.to_feather(path)


def av2_every_seventh_position(ann: pd.DataFrame) -> None:
    ann.loc[ann.index[::7], "tx_m"] = np.nan  # the "NaN positions"


def av2_pedestrian_position(ann: pd.DataFrame) -> None:
    ann.loc[ann.index[ann["category"] == "PEDESTRIAN"][0], "tx_m"] = np.nan


# nuScenes: tables edited as JSON (Python's json writes NaN / Infinity as the devkit reads them).


def _nus_table(root: Path, table: str) -> Path:
    return root / "v1.0-mini" / f"{table}.json"


def nus_json(table: str, edit: Callable[[Any], Any] | Replace) -> Callable[[Path], None]:
    def corrupt(root: Path) -> None:
        path = _nus_table(root, table)
        path.write_text(json.dumps(_apply(edit, json.loads(path.read_text()))))

    return corrupt


def _first_challenge_token(root: Path) -> tuple[str, str]:
    """(instance, sample) of the first mini_val token (scene-0103, the split's first scene)."""
    split = json.loads((root / "maps" / "prediction" / "prediction_scenes.json").read_text())
    instance, sample = split["scene-0103"][0].split("_")
    return instance, sample


def nus_agent(field_name: str, index: int, value: Any, future: bool = False) -> Callable[[Path], None]:
    """Set `field_name[index]` of the first challenge instance's present (or next) annotation."""

    def corrupt(root: Path) -> None:
        instance, sample = _first_challenge_token(root)
        path = _nus_table(root, "sample_annotation")
        anns = json.loads(path.read_text())
        current = next(a for a in anns if a["instance_token"] == instance and a["sample_token"] == sample)
        target = next(a for a in anns if a["token"] == current["next"]) if future else current
        if index < 0:
            target[field_name] = value
        else:
            target[field_name][index] = value
        path.write_text(json.dumps(anns))

    return corrupt


def nus_neighbour_translation(root: Path) -> None:
    """A NaN in the present annotation of an instance no split token predicts, in the first
    token's sample: a neighbour frame only."""
    split = json.loads((root / "maps" / "prediction" / "prediction_scenes.json").read_text())
    predicted = {t.split("_")[0] for tokens in split.values() for t in tokens}
    _, sample = _first_challenge_token(root)
    path = _nus_table(root, "sample_annotation")
    anns = json.loads(path.read_text())
    target = next(a for a in anns if a["sample_token"] == sample and a["instance_token"] not in predicted)
    target["translation"][1] = float("nan")
    path.write_text(json.dumps(anns))


def nus_split(edit: Callable[[dict[str, list[str]]], Any] | Replace) -> Callable[[Path], None]:
    def corrupt(root: Path) -> None:
        path = root / "maps" / "prediction" / "prediction_scenes.json"
        path.write_text(json.dumps(_apply(edit, json.loads(path.read_text()))))

    return corrupt


def _scene0103_map(root: Path) -> str:
    scenes = json.loads(_nus_table(root, "scene").read_text())
    logs = {r["token"]: r for r in json.loads(_nus_table(root, "log").read_text())}
    return str(logs[next(s for s in scenes if s["name"] == "scene-0103")["log_token"]]["location"])


def _own_expansion(root: Path) -> Path:
    """Replace the linked expansion folder by a real one (links to every map but the first
    sample's, which is copied) and return that map's file, to corrupt."""
    link = root / "maps" / "expansion"
    src = link.resolve()
    link.unlink()
    link.mkdir()
    name = f"{_scene0103_map(root)}.json"
    for item in src.iterdir():
        if item.name == name:
            shutil.copy2(item, link / item.name)
        else:
            (link / item.name).symlink_to(item)
    return link / name


def nus_expansion(edit: Callable[[dict[str, Any]], Any] | Replace) -> Callable[[Path], None]:
    def corrupt(root: Path) -> None:
        path = _own_expansion(root)
        path.write_text(json.dumps(_apply(edit, json.loads(path.read_text()))))

    return corrupt


def nus_expansion_bytes(data: bytes) -> Callable[[Path], None]:
    def corrupt(root: Path) -> None:
        _own_expansion(root).write_bytes(data)

    return corrupt


def _first_area_node(data: dict[str, Any]) -> dict[str, Any]:
    """The first node of the first drivable-area polygon's exterior."""
    polygons = {p["token"]: p for p in data["polygon"]}
    nodes = {n["token"]: n for n in data["node"]}
    return nodes[polygons[data["drivable_area"][0]["polygon_tokens"][0]]["exterior_node_tokens"][0]]


# ScenarioNet: pickles rewritten with the standard pickler (numpy arrays and builtins only).

SN_FIRST = "sd_nuscenes_v1.0-mini_scene-0553.pkl"  # sorts first: the first sample's scene


def sn_edit(edit: Callable[[dict[str, Any]], Any] | Replace) -> Callable[[Path], None]:
    def corrupt(root: Path) -> None:
        path = root / SN_FIRST
        with path.open("rb") as fh:
            data = _apply(edit, pickle.load(fh))
        with path.open("wb") as fh:
            pickle.dump(data, fh)

    return corrupt


def sn_all_positions_every_third(data: dict[str, Any]) -> None:
    for track in data["tracks"].values():
        pos = np.array(track["state"]["position"], dtype=np.float64)
        pos[::3] = np.nan  # the "NaN positions"
        track["state"]["position"] = pos


def sn_predicted(key: str, value: float) -> Callable[[Path], None]:
    """state[key] of the first sample's agent at its present keyframe."""

    def corrupt(root: Path) -> None:
        sample = _first_sample("scenarionet", root)
        path = root / SN_FIRST
        with path.open("rb") as fh:
            data = pickle.load(fh)
        state = data["tracks"][sample.agent_id]["state"]
        arr = np.array(state[key], dtype=np.float64)
        arr[int(sample.frame_id)] = value
        state[key] = arr
        with path.open("wb") as fh:
            pickle.dump(data, fh)

    return corrupt


def sn_pedestrian_position(data: dict[str, Any]) -> None:
    track = next(
        tr
        for tr in data["tracks"].values()
        if tr["type"] == "PEDESTRIAN" and np.asarray(tr["state"]["valid"]).astype(bool)[::5].all()
    )
    pos = np.array(track["state"]["position"], dtype=np.float64)
    pos[10, 0] = np.nan  # step 10 is keyframe 2
    track["state"]["position"] = pos


def sn_first_track(edit: Callable[[dict[str, Any]], Any] | Replace) -> Callable[[dict[str, Any]], None]:
    def apply(data: dict[str, Any]) -> None:
        tid = sorted(data["tracks"])[0]
        data["tracks"][tid] = _apply(edit, data["tracks"][tid])

    return apply


def sn_map_polyline_nan(data: dict[str, Any]) -> None:
    fid = next(k for k, f in sorted(data["map_features"].items()) if str(f.get("type", "")).startswith("LANE"))
    line = np.array(data["map_features"][fid]["polyline"], dtype=np.float64)
    line[0, 0] = np.nan
    data["map_features"][fid]["polyline"] = line


def sn_scenes_file(content: Any) -> Callable[[Path], None] | ReadsShared:
    """A --prediction-scenes file next to the pickles (`scenes.json`): `content` as JSON, or
    a callable of the real split file's content."""

    def write(root: Path) -> None:
        (root / "scenes.json").write_text(json.dumps(content))

    def from_real(root: Path, shared: Callable[..., Path]) -> None:
        real = json.loads(shared("nuscenes", "prediction_scenes.json").read_text())
        data = content({k: v for k, v in real.items() if k in ("scene-0553", "scene-0757")})
        (root / "scenes.json").write_text(json.dumps(data))

    return ReadsShared(from_real) if callable(content) else write


def sn_scenes_folder(root: Path) -> None:
    (root / "scenes.json").mkdir()


def _nothing(root: Path) -> None:
    """The pristine copy."""


# key -> (base, corruption). Keys are shared by the cases (and commands) that read that copy.
CORRUPTIONS: dict[str, tuple[str, Callable[[Path], None] | ReadsShared]] = {
    # Argoverse 1.1 -- coordinates of the AGENT track (scored): errors naming file, track, row
    "av1-real-agent-x-inf-present": ("av1-real", av1_agent_cell(19, "X", "inf")),  # the row 1
    "av1-agent-y-nan-future": ("av1", av1_agent_cell(30, "Y", "nan")),
    "av1-agent-x-1e308": ("av1", av1_agent_cell(3, "X", "1e308")),
    "av1-agent-x-overflow": ("av1", av1_agent_cell(49, "X", "1e999")),
    "av1-agent-x-empty": ("av1", av1_agent_cell(10, "X", "")),
    "av1-agent-y-2e6": ("av1", av1_agent_cell(0, "Y", "2000000")),
    "av1-timestamp-inf": ("av1", av1_neighbour_cell(4, "TIMESTAMP", "inf")),
    # Argoverse 1.1 -- files
    "av1-x-text": ("av1", av1_agent_cell(5, "X", "12 m")),
    "av1-folder-named-csv": ("av1", av1_folder_named_csv),
    "av1-no-sequences": ("av1", av1_no_sequences),
    "av1-lacks-city": ("av1", av1_rewrite(Replace(lambda df: df.drop(columns=["CITY_NAME"])))),
    "av1-no-agent": ("av1", av1_rewrite(Replace(lambda df: df.replace({"OBJECT_TYPE": {"AGENT": "OTHERS"}})))),
    "av1-unknown-city": ("av1-maps", av1_rewrite(Replace(lambda df: df.assign(CITY_NAME="XYZ")))),
    "av1-xml-node-text": ("av1-maps", av1_xml('<node id="0" x="812.0000"', '<node id="0" x="east"')),
    "av1-xml-node-nan": ("av1-maps", av1_xml('<node id="0" x="812.0000"', '<node id="0" x="nan"')),
    "av1-xml-unknown-node": ("av1-maps", av1_xml('<nd ref="0" />', '<nd ref="999999" />')),
    "av1-xml-one-node-lane": (
        "av1-maps",
        av1_xml(
            '<nd ref="1" /><nd ref="2" /><nd ref="3" /><nd ref="4" /><nd ref="5" />'
            '<nd ref="6" /><nd ref="7" /><nd ref="8" /><nd ref="9" /><nd ref="10" />'
            '<nd ref="11" />',
            "",
        ),
    ),
    "av1-xml-truncated": ("av1-maps", av1_xml("</ArgoverseVectorMap>", "<way")),
    "av1-se2-nan": (
        "av1-maps",
        av1_npy("{city}_{id}_npyimage_to_city_se2_2019_05_28.npy", lambda a: np.full_like(a, np.nan, dtype=np.float64)),
    ),
    "av1-raster-1d": ("av1-maps", av1_npy("{city}_{id}_driveable_area_mat_2019_05_28.npy", lambda a: a.reshape(-1))),
    # Argoverse 1.1 -- a neighbour's bad frame: missing, counted
    "av1-clean": ("av1", _nothing),
    "av1-neighbour-x-nan": ("av1", av1_neighbour_cell(5, "X", "nan")),
    # Argoverse 2 scenarios -- focal / scored tracks: errors
    "av2-focal-future-nan": ("av2", av2_focal(50, "position_x", np.nan)),  # the row 2
    "av2-focal-heading-inf": ("av2", av2_focal(10, "heading", np.inf)),
    "av2-focal-velocity-nan": ("av2", av2_focal(49, "velocity_y", np.nan)),
    "av2-focal-1e7": ("av2", av2_focal(0, "position_y", 1e7)),
    "av2-scored-nan": ("av2", av2_track(2, 20, "position_x", np.nan)),
    # Argoverse 2 scenarios -- files
    "av2-lacks-heading": ("av2", av2_edit(Replace(lambda df: df.drop(columns=["heading"])))),
    "av2-timestep-text": ("av2", av2_edit(Replace(lambda df: df.assign(timestep=df["timestep"].astype(str))))),
    "av2-focal-absent": ("av2", av2_edit(Replace(lambda df: df.assign(focal_track_id="nobody")))),
    "av2-map-empty-object": ("av2", av2_map(Replace(lambda d: {}))),
    "av2-map-list": ("av2", av2_map(Replace(lambda d: list(d["drivable_areas"].values())))),
    "av2-map-not-utf8": ("av2", write_bytes("val/*/log_map_archive_*.json", NOT_UTF8)),
    "av2-map-area-two-vertices": (
        "av2",
        av2_map(
            lambda d: _first_record("drivable_areas")(d).update(
                area_boundary=_first_record("drivable_areas")(d)["area_boundary"][:2]
            )
        ),
    ),
    "av2-map-vertex-text": (
        "av2",
        av2_map(lambda d: _first_record("drivable_areas")(d)["area_boundary"][0].update(x="left")),
    ),
    "av2-map-vertex-nan": (
        "av2",
        av2_map(lambda d: _first_record("drivable_areas")(d)["area_boundary"][0].update(x=float("nan"))),
    ),
    "av2-map-lane-no-boundary": ("av2", av2_map(lambda d: _first_record("lane_segments")(d).pop("left_lane_boundary"))),
    # Argoverse 2 scenarios -- an unscored track's bad frame: missing, counted
    "av2-clean": ("av2", _nothing),
    "av2-unscored-nan": ("av2", av2_track(1, 20, "position_x", np.nan)),
    # Argoverse 2 sensor logs (../shared/data)
    "av2s-positions-nan": (
        "av2-sensor",
        av2_feather("annotations_with_ego.feather", av2_every_seventh_position),
    ),  # row 3
    "av2s-vehicle-qw-nan": ("av2-sensor", av2_predicted(qw=np.nan)),
    "av2s-vehicle-length-inf": ("av2-sensor", av2_predicted(length_m=np.inf)),
    "av2s-vehicle-zero-rotation": ("av2-sensor", av2_predicted(qw=0.0, qx=0.0, qy=0.0, qz=0.0)),
    "av2s-lacks-tz": (
        "av2-sensor",
        av2_feather("annotations_with_ego.feather", Replace(lambda a: a.drop(columns=["tz_m"]))),
    ),
    "av2s-pose-lacks-qw": (
        "av2-sensor",
        av2_feather("city_SE3_egovehicle.feather", Replace(lambda p: p.drop(columns=["qw"]))),
    ),
    "av2s-pose-nan": ("av2-sensor", av2_pose_nan),
    "av2s-map-not-utf8": ("av2-sensor", write_bytes("*/map/log_map_archive_*.json", NOT_UTF8)),
    "av2s-clean": ("av2-sensor", _nothing),
    "av2s-pedestrian-nan": ("av2-sensor", av2_feather("annotations_with_ego.feather", av2_pedestrian_position)),
    # nuScenes -- the challenge instance's annotations: errors naming sample_annotation.json
    "nus-agent-x-nan": ("nuscenes", nus_agent("translation", 0, float("nan"))),
    "nus-agent-future-inf": ("nuscenes", nus_agent("translation", 1, float("inf"), future=True)),
    "nus-agent-x-2e6": ("nuscenes", nus_agent("translation", 0, 2e6)),
    "nus-agent-zero-rotation": ("nuscenes", nus_agent("rotation", -1, [0.0, 0.0, 0.0, 0.0])),
    "nus-agent-size-nan": ("nuscenes", nus_agent("size", 0, float("nan"))),
    "nus-agent-translation-text": ("nuscenes", nus_agent("translation", -1, ["1.0", "2.0", "0.0"])),
    "nus-agent-translation-short": ("nuscenes", nus_agent("translation", -1, [1.0])),
    # nuScenes -- tables
    "nus-sample-empty-object": ("nuscenes", nus_json("sample", Replace(lambda d: {}))),
    "nus-instance-not-utf8": ("nuscenes", write_bytes("v1.0-mini/instance.json", b'[{"token": "\xff"}]')),
    "nus-annotation-lacks-translation": ("nuscenes", nus_json("sample_annotation", lambda d: d[5].pop("translation"))),
    "nus-annotation-dangling-instance": (
        "nuscenes",
        nus_json("sample_annotation", lambda d: d[7].update(instance_token="f" * 32)),
    ),
    "nus-scene-name-number": ("nuscenes", nus_json("scene", lambda d: d[0].update(name=61))),
    "nus-map-table-empty": ("nuscenes", nus_json("map", Replace(lambda d: []))),
    "nus-log-location-unknown": (
        "nuscenes",
        nus_json("log", Replace(lambda d: [dict(r, location="atlantis") for r in d])),
    ),
    # nuScenes -- the split file
    "nus-split-not-utf8": (
        "nuscenes",
        write_bytes("maps/prediction/prediction_scenes.json", b'{"scene-0103": ["\xff"]}'),
    ),
    "nus-split-list": ("nuscenes", nus_split(Replace(lambda d: list(d.values())))),
    "nus-split-value-string": ("nuscenes", nus_split(Replace(lambda d: {**d, "scene-0103": "all of them"}))),
    "nus-split-token-malformed": (
        "nuscenes",
        nus_split(Replace(lambda d: {**d, "scene-0103": ["car-7", *d["scene-0103"]]})),
    ),
    "nus-split-unknown-sample": (
        "nuscenes",
        nus_split(Replace(lambda d: {**d, "scene-0103": [d["scene-0103"][0][:33] + "0" * 32]})),
    ),
    "nus-split-no-annotation": (
        "nuscenes",
        nus_split(Replace(lambda d: {**d, "scene-0103": ["0" * 32 + d["scene-0103"][0][32:]]})),
    ),
    "nus-split-empty": ("nuscenes", nus_split(Replace(lambda d: {}))),
    # nuScenes -- the map expansion of the first sample's map
    "nus-expansion-empty-object": ("nuscenes", nus_expansion(Replace(lambda d: {}))),
    "nus-expansion-not-utf8": ("nuscenes", nus_expansion_bytes(NOT_UTF8)),
    "nus-expansion-old-version": ("nuscenes", nus_expansion(lambda d: d.update(version="1.0"))),
    "nus-expansion-node-text": ("nuscenes", nus_expansion(lambda d: _first_area_node(d).update(x="north"))),
    "nus-expansion-node-nan": ("nuscenes", nus_expansion(lambda d: _first_area_node(d).update(x=float("nan")))),
    "nus-expansion-lacks-polygons": ("nuscenes", nus_expansion(lambda d: d["drivable_area"][0].pop("polygon_tokens"))),
    "nus-expansion-layer-object": ("nuscenes", nus_expansion(lambda d: d.update(lane={}))),
    # nuScenes -- a neighbour's bad annotation: missing, counted
    "nus-clean": ("nuscenes", _nothing),
    "nus-neighbour-nan": ("nuscenes", nus_neighbour_translation),
    # ScenarioNet (../shared/data) -- predicted vehicles: errors
    "sn-positions-nan": ("scenarionet", sn_edit(sn_all_positions_every_third)),  # the row 4
    "sn-vehicle-heading-nan": ("scenarionet", sn_predicted("heading", np.nan)),
    "sn-vehicle-length-inf": ("scenarionet", sn_predicted("length", np.inf)),
    # ScenarioNet -- containers of the wrong type
    "sn-tracks-list": ("scenarionet", sn_edit(lambda d: d.update(tracks=list(d["tracks"].values())))),
    "sn-metadata-string": ("scenarionet", sn_edit(lambda d: d.update(metadata="nuscenes"))),
    "sn-scenario-list": ("scenarionet", sn_edit(Replace(lambda d: [d]))),
    "sn-track-list": ("scenarionet", sn_edit(sn_first_track(Replace(lambda tr: [tr])))),
    "sn-position-flat": (
        "scenarionet",
        sn_edit(sn_first_track(lambda tr: tr["state"].update(position=np.asarray(tr["state"]["position"])[:, 0]))),
    ),
    "sn-position-text": (
        "scenarionet",
        sn_edit(
            sn_first_track(lambda tr: tr["state"].update(position=np.asarray(tr["state"]["position"]).astype(str)))
        ),
    ),
    "sn-valid-short": (
        "scenarionet",
        sn_edit(sn_first_track(lambda tr: tr["state"].update(valid=np.asarray(tr["state"]["valid"])[:10]))),
    ),
    "sn-no-ts": ("scenarionet", sn_edit(lambda d: d["metadata"].pop("ts"))),
    "sn-folder-named-pkl": ("scenarionet", lambda root: (root / "sd_nuscenes_v1.0-mini_scene-0001.pkl").mkdir()),
    "sn-map-polyline-nan": ("scenarionet", sn_edit(sn_map_polyline_nan)),
    # ScenarioNet -- --prediction-scenes files
    "sn-scenes-list": ("scenarionet", sn_scenes_file(["scene-0553"])),
    "sn-scenes-value-string": ("scenarionet", sn_scenes_file({"scene-0553": "every car"})),
    "sn-scenes-entry-number": ("scenarionet", sn_scenes_file({"scene-0553": [553]})),
    "sn-scenes-token-malformed": ("scenarionet", sn_scenes_file({"scene-0553": ["car_7"]})),
    "sn-scenes-unknown-instance": (
        "scenarionet",
        sn_scenes_file(lambda d: {**d, "scene-0553": ["0" * 32 + "_" + "1" * 32]}),
    ),
    "sn-scenes-folder": ("scenarionet", sn_scenes_folder),
    # ScenarioNet -- a pedestrian's bad keyframe: missing, counted
    "sn-clean": ("scenarionet", _nothing),
    "sn-pedestrian-nan": ("scenarionet", sn_edit(sn_pedestrian_position)),
}


def _on_real_data(key: str) -> bool:
    return bool(BASES[CORRUPTIONS[key][0]].shared)


def _copies(
    embedded_root: Path, tmp_path_factory: pytest.TempPathFactory, shared: Callable[..., Path] | None
) -> Callable[[str], Path]:
    """`get(key)`: the dataroot of corruption `key`, built on first use in this module; a base
    copied from the shared data only with `shared` (the `shared_sample` lookup), an embedded
    one only without it, so an embedded case never skips for want of the shared data."""
    built: dict[str, Path] = {}

    def get(key: str) -> Path:
        if key not in built:
            base, corrupt = CORRUPTIONS[key]
            assert _on_real_data(key) == (shared is not None), f"{key}: take `real_roots` for real data, else `roots`"
            root = tmp_path_factory.mktemp(key[:40])
            BASES[base].build(embedded_root if shared is None else shared(*BASES[base].shared), root)
            if isinstance(corrupt, ReadsShared):
                assert shared is not None
                corrupt.fn(root, shared)
            else:
                corrupt(root)
            built[key] = root
        return built[key]

    return get


@pytest.fixture(scope="module")
def roots(embedded_root: Path, tmp_path_factory: pytest.TempPathFactory) -> Callable[[str], Path]:
    """`roots(key)`: the dataroot of corruption `key` of an embedded base."""
    return _copies(embedded_root, tmp_path_factory, None)


@pytest.fixture(scope="module")
def real_roots(
    embedded_root: Path, tmp_path_factory: pytest.TempPathFactory, shared_sample: Callable[..., Path]
) -> Callable[[str], Path]:
    """`real_roots(key)`: the dataroot of corruption `key` of a base copied from the shared data."""
    return _copies(embedded_root, tmp_path_factory, shared_sample)


# --- commands --------------------------------------------------------------------------------------


def argv(command: str, key: str, root: Path, out: Path, extra: tuple[str, ...] = ()) -> list[object]:
    """The command line of `command` on the copy `root` of corruption `key`."""
    base = BASES[CORRUPTIONS[key][0]]
    opts: list[object] = [
        "--dataset",
        base.dataset,
        "--dataroot",
        root,
        *(["--split", base.split] if base.split else []),
        *(a.format(root=root) for a in extra),
    ]
    return {
        "summary": ["data", "summary", *opts],
        "cv": ["eval", *opts, "--method", "cv", "--dac", "off"],
        "oracle": ["eval", *opts, "--method", "physics_oracle", "--dac", "off"],
        "dac": ["eval", *opts, "--method", "cv", "--dac", "on"],
        "raster": ["raster", *opts, "--index", "0", "--out", out / "x.png"],
        "sets": ["sets", "build", *opts, "--epsilon", "2", "--out", out / "x.npz"],
    }[command]


@dataclass(frozen=True)
class Case:
    """One catalogue case: corruption `key` read by `command`; the error line must hold every
    needle (`{root}` is the copy's folder)."""

    key: str
    command: str
    needles: tuple[str, ...]
    extra: tuple[str, ...] = field(default=())


def case(key: str, command: str, *needles: str, extra: tuple[str, ...] = ()) -> Any:
    return pytest.param(Case(key, command, needles, extra), id=f"{key}-{command}")


AV1_CSV = "{root}/val/data/201.csv"
AV1_REAL_CSV = "{root}/data/2645.csv"
AV1_MIA_XML = "{root}/map_files/pruned_argoverse_MIA_10316_vector_map.xml"
AV2_PARQUET = "{root}/val/01a79270-26bd-4f72-046b-489844889c82/scenario_01a79270-26bd-4f72-046b-489844889c82.parquet"
AV2_MAP = "{root}/val/01a79270-26bd-4f72-046b-489844889c82/log_map_archive_01a79270-26bd-4f72-046b-489844889c82.json"
AV2S_LOG = "{root}/3b3570b4-7b0b-3268-a571-b0889dbf40b6"
NUS_ANN = "{root}/v1.0-mini/sample_annotation.json"
NUS_SPLIT = "{root}/maps/prediction/prediction_scenes.json"
SN_PKL = "{root}/" + SN_FIRST
SCENES = ("--prediction-scenes", "{root}/scenes.json")

ERRORS = [
    # Argoverse 1.1: bad coordinates of the AGENT track
    case("av1-real-agent-x-inf-present", "cv", AV1_REAL_CSV, "AGENT track", "(frame 19): X = inf"),
    case("av1-real-agent-x-inf-present", "oracle", AV1_REAL_CSV, "AGENT track", "(frame 19): X = inf"),
    case("av1-real-agent-x-inf-present", "summary", AV1_REAL_CSV, "AGENT track", "(frame 19): X = inf"),
    case("av1-agent-y-nan-future", "cv", AV1_CSV, "AGENT track", "(frame 30): Y = NaN"),
    case("av1-agent-y-nan-future", "sets", AV1_CSV, "AGENT track", "(frame 30): Y = NaN"),
    case("av1-agent-x-1e308", "oracle", AV1_CSV, "(frame 3): X = 1e+308 (beyond 1e+06 m)"),
    case("av1-agent-x-1e308", "summary", AV1_CSV, "(frame 3): X = 1e+308"),
    case("av1-agent-x-overflow", "cv", AV1_CSV, "(frame 49): X = inf"),
    case("av1-agent-x-empty", "summary", AV1_CSV, "(frame 10): X = NaN"),
    case("av1-agent-y-2e6", "cv", AV1_CSV, "(frame 0): Y = 2e+06 (beyond"),
    case("av1-timestamp-inf", "summary", AV1_CSV, "TIMESTAMP column, row", "TIMESTAMP = inf"),
    case("av1-timestamp-inf", "sets", AV1_CSV, "TIMESTAMP = inf"),
    # Argoverse 1.1: files
    case("av1-x-text", "cv", AV1_CSV, "non-numeric X '12 m'"),
    case("av1-folder-named-csv", "summary", "{root}/val/data/100.csv", "is a folder"),
    case("av1-folder-named-csv", "cv", "{root}/val/data/100.csv", "is a folder"),
    case("av1-folder-named-csv", "sets", "{root}/val/data/100.csv", "is a folder"),
    case("av1-no-sequences", "summary", "[argoverse1]", "{root}/val/data:", "split 'val' has no samples"),
    case("av1-no-sequences", "oracle", "[argoverse1]", "{root}/val/data:", "has no samples"),
    case("av1-no-sequences", "raster", "[argoverse1]", "{root}/val/data:", "has no samples"),
    case("av1-lacks-city", "summary", AV1_CSV, "lacks column(s) CITY_NAME"),
    case("av1-no-agent", "cv", AV1_CSV, "exactly one AGENT track"),
    case("av1-unknown-city", "raster", AV1_CSV, "CITY_NAME 'XYZ'"),
    # Argoverse 1.1: the city map (MIA, the first sequence's city)
    case("av1-xml-node-text", "raster", AV1_MIA_XML, "bad or missing field"),
    case("av1-xml-node-text", "dac", AV1_MIA_XML, "bad or missing field"),
    case("av1-xml-node-nan", "raster", AV1_MIA_XML, "vector map, row 0 (node id 0): x = NaN"),
    case("av1-xml-unknown-node", "dac", AV1_MIA_XML, "bad or missing field", "999999"),
    case("av1-xml-one-node-lane", "raster", AV1_MIA_XML, "lane 1000 has 1 node(s)"),
    case("av1-xml-truncated", "dac", AV1_MIA_XML, "malformed vector-map XML"),
    case("av1-se2-nan", "raster", "{root}/map_files/MIA_10316_npyimage_to_city_se2_2019_05_28.npy", "finite 3x3 SE(2)"),
    case("av1-raster-1d", "dac", "{root}/map_files/MIA_10316_driveable_area_mat_2019_05_28.npy", "2-D integer raster"),
    # Argoverse 2 scenarios: focal and scored tracks
    case("av2-focal-future-nan", "cv", AV2_PARQUET, "focal track", "(timestep 50): position_x = NaN"),
    case("av2-focal-future-nan", "oracle", AV2_PARQUET, "focal track", "(timestep 50): position_x = NaN"),
    case("av2-focal-future-nan", "summary", AV2_PARQUET, "(timestep 50): position_x = NaN"),
    case("av2-focal-future-nan", "sets", AV2_PARQUET, "(timestep 50): position_x = NaN"),
    case("av2-focal-heading-inf", "raster", AV2_PARQUET, "focal track", "(timestep 10): heading = inf"),
    case("av2-focal-velocity-nan", "oracle", AV2_PARQUET, "(timestep 49): velocity_y = NaN"),
    case("av2-focal-1e7", "cv", AV2_PARQUET, "(timestep 0): position_y = 1e+07 (beyond"),
    case("av2-scored-nan", "summary", AV2_PARQUET, "scored track", "(timestep 20): position_x = NaN"),
    # Argoverse 2 scenarios: files
    case("av2-lacks-heading", "summary", AV2_PARQUET, "scenario parquet lacks column heading"),
    case("av2-lacks-heading", "cv", AV2_PARQUET, "lacks column heading"),
    case("av2-timestep-text", "cv", AV2_PARQUET, "column timestep holds string, expected int"),
    case("av2-focal-absent", "summary", AV2_PARQUET, "focal track 'nobody' not among the tracks"),
    case("av2-map-empty-object", "dac", AV2_MAP, "map lacks 'drivable_areas'"),
    case("av2-map-empty-object", "raster", AV2_MAP, "map lacks 'drivable_areas'"),
    case("av2-map-list", "dac", AV2_MAP, "holds a JSON array, not an object"),
    case("av2-map-not-utf8", "raster", AV2_MAP, "not UTF-8"),
    case("av2-map-area-two-vertices", "dac", AV2_MAP, "has 2 vertices, expected at least 3"),
    case("av2-map-vertex-text", "raster", AV2_MAP, "drivable area", "is not numeric"),
    case("av2-map-vertex-nan", "dac", AV2_MAP, "drivable area", "row 0 (vertex): x = NaN"),
    case("av2-map-lane-no-boundary", "raster", AV2_MAP, "left boundary is not a list"),
    # Argoverse 2 sensor logs (real)
    case("av2s-positions-nan", "cv", AV2S_LOG + "/annotations_with_ego.feather", "track", "tx_m = NaN"),
    case("av2s-positions-nan", "summary", AV2S_LOG + "/annotations_with_ego.feather", "tx_m = NaN"),
    case("av2s-vehicle-qw-nan", "oracle", AV2S_LOG + "/annotations_with_ego.feather", "track", "qw = NaN"),
    case("av2s-vehicle-length-inf", "sets", AV2S_LOG + "/annotations_with_ego.feather", "length_m = inf"),
    case(
        "av2s-vehicle-zero-rotation",
        "cv",
        AV2S_LOG + "/annotations_with_ego.feather",
        "rotation is the zero quaternion",
    ),
    case(
        "av2s-lacks-tz", "summary", AV2S_LOG + "/annotations_with_ego.feather", "annotations feather lacks column tz_m"
    ),
    case("av2s-lacks-tz", "cv", AV2S_LOG + "/annotations_with_ego.feather", "lacks column tz_m"),
    case(
        "av2s-pose-lacks-qw", "summary", AV2S_LOG + "/city_SE3_egovehicle.feather", "ego-pose feather lacks column qw"
    ),
    case("av2s-pose-nan", "cv", AV2S_LOG + "/city_SE3_egovehicle.feather", "ego pose, row", "tx_m = NaN"),
    case("av2s-map-not-utf8", "dac", AV2S_LOG + "/map/log_map_archive_", "not UTF-8"),
    # nuScenes: the challenge instance
    case("nus-agent-x-nan", "cv", NUS_ANN, "instance ", "(annotation ", "x = NaN"),
    case("nus-agent-x-nan", "summary", NUS_ANN, "x = NaN"),
    case("nus-agent-x-nan", "sets", NUS_ANN, "x = NaN"),
    case("nus-agent-future-inf", "oracle", NUS_ANN, "instance ", "y = inf"),
    case("nus-agent-x-2e6", "cv", NUS_ANN, "x = 2e+06 (beyond"),
    case("nus-agent-zero-rotation", "oracle", NUS_ANN, "rotation is the zero quaternion"),
    case("nus-agent-size-nan", "raster", NUS_ANN, "width = NaN"),
    case("nus-agent-translation-text", "cv", NUS_ANN, "translation is not numeric"),
    case("nus-agent-translation-short", "summary", NUS_ANN, "translation has shape (1,)"),
    # nuScenes: tables (the file, not the folder)
    case(
        "nus-sample-empty-object", "summary", "{root}/v1.0-mini/sample.json:", "holds a JSON object; expected an array"
    ),
    case("nus-sample-empty-object", "cv", "{root}/v1.0-mini/sample.json:", "expected an array"),
    case("nus-instance-not-utf8", "summary", "{root}/v1.0-mini/instance.json:", "not UTF-8"),
    case("nus-instance-not-utf8", "raster", "{root}/v1.0-mini/instance.json:", "not UTF-8"),
    case("nus-annotation-lacks-translation", "cv", NUS_ANN, "record 5 lacks translation"),
    case("nus-annotation-dangling-instance", "summary", NUS_ANN, "record 7", "names no record of instance.json"),
    case("nus-scene-name-number", "sets", "{root}/v1.0-mini/scene.json:", "name is a JSON integer, expected string"),
    case("nus-map-table-empty", "summary", "{root}/v1.0-mini/map.json:", "map table has no records"),
    case("nus-log-location-unknown", "cv", "{root}/v1.0-mini/log.json:", "location 'atlantis'"),
    # nuScenes: the split file
    case("nus-split-not-utf8", "summary", NUS_SPLIT, "not UTF-8"),
    case("nus-split-list", "cv", NUS_SPLIT, "holds a JSON array; expected an object"),
    case("nus-split-value-string", "summary", NUS_SPLIT, "scene 'scene-0103' maps to a JSON string"),
    case("nus-split-token-malformed", "oracle", NUS_SPLIT, "scene 'scene-0103', entry 0: token 'car-7'"),
    case("nus-split-unknown-sample", "summary", NUS_SPLIT, "is not in sample.json"),
    case("nus-split-unknown-sample", "sets", NUS_SPLIT, "is not in sample.json"),
    case("nus-split-no-annotation", "cv", NUS_SPLIT, "has no annotation at sample"),
    case("nus-split-empty", "summary", "[nuscenes]", "{root}/v1.0-mini:", "split 'mini_val' has no samples"),
    case("nus-split-empty", "cv", "[nuscenes]", "{root}/v1.0-mini:", "has no samples"),
    # nuScenes: the map expansion
    case("nus-expansion-empty-object", "dac", "{root}/maps/expansion/", "empty JSON object"),
    case("nus-expansion-empty-object", "raster", "{root}/maps/expansion/", "empty JSON object"),
    case("nus-expansion-not-utf8", "dac", "{root}/maps/expansion/", "not UTF-8"),
    case("nus-expansion-old-version", "raster", "{root}/maps/expansion/", "version '1.0'"),
    case("nus-expansion-node-text", "dac", "{root}/maps/expansion/", "node layer: record", "x is a JSON string"),
    case("nus-expansion-node-nan", "raster", "{root}/maps/expansion/", "node layer, row ", "x = NaN"),
    case("nus-expansion-node-nan", "dac", "{root}/maps/expansion/", "node layer", "x = NaN"),
    case(
        "nus-expansion-lacks-polygons",
        "dac",
        "{root}/maps/expansion/",
        "drivable_area layer: record 0 lacks polygon_tokens",
    ),
    case("nus-expansion-layer-object", "raster", "{root}/maps/expansion/", "lane layer holds a JSON object"),
    # ScenarioNet (real): predicted vehicles
    case("sn-positions-nan", "cv", SN_PKL, "VEHICLE track", "x = NaN"),
    case("sn-positions-nan", "summary", SN_PKL, "VEHICLE track", "x = NaN"),
    case("sn-vehicle-heading-nan", "oracle", SN_PKL, "VEHICLE track", "row 10 (keyframe 2): heading = NaN"),
    case("sn-vehicle-length-inf", "summary", SN_PKL, "row 10 (keyframe 2): length = inf"),
    case("sn-vehicle-length-inf", "sets", SN_PKL, "row 10 (keyframe 2): length = inf"),
    # ScenarioNet: containers
    case("sn-tracks-list", "summary", SN_PKL, "tracks is a list, expected a dict"),
    case("sn-tracks-list", "cv", SN_PKL, "tracks is a list, expected a dict"),
    case("sn-metadata-string", "cv", SN_PKL, "metadata is a str, expected a dict"),
    case("sn-scenario-list", "summary", SN_PKL, "holds a list, not a ScenarioNet scenario dict"),
    case("sn-track-list", "oracle", SN_PKL, "is a list, expected a dict"),
    case("sn-position-flat", "summary", SN_PKL, "state.position has shape (201,), expected (201, 2|3)"),
    case("sn-position-text", "cv", SN_PKL, "state.position is not numeric"),
    case("sn-valid-short", "summary", SN_PKL, "state.valid has float64 shape (10,), expected (201,) booleans"),
    case("sn-no-ts", "cv", SN_PKL, "metadata lacks 'ts'"),
    case("sn-folder-named-pkl", "summary", "{root}/sd_nuscenes_v1.0-mini_scene-0001.pkl:", "is a folder"),
    case("sn-map-polyline-nan", "raster", SN_PKL, "map feature", "polyline, row 0: x = NaN"),
    # ScenarioNet: --prediction-scenes
    case("sn-scenes-list", "summary", "{root}/scenes.json:", "holds a JSON array; expected an object", extra=SCENES),
    case("sn-scenes-list", "cv", "{root}/scenes.json:", "holds a JSON array", extra=SCENES),
    case("sn-scenes-value-string", "summary", "{root}/scenes.json:", "maps to a JSON string", extra=SCENES),
    case("sn-scenes-entry-number", "cv", "{root}/scenes.json:", "entry 0 is a JSON integer", extra=SCENES),
    case("sn-scenes-token-malformed", "summary", "{root}/scenes.json:", "token 'car_7' is not", extra=SCENES),
    case("sn-scenes-unknown-instance", "cv", "{root}/scenes.json:", "is not a track of " + SN_FIRST, extra=SCENES),
    case("sn-scenes-folder", "summary", "{root}/scenes.json:", "is a folder", extra=SCENES),
]


def _assert_dataset_error(case: Case, root: Path, cli, tmp_path: Path) -> None:
    out = tmp_path / "out"
    out.mkdir()
    data, outputs = Snapshot(root), Snapshot(out)
    result = cli(argv(case.command, case.key, root, out, case.extra))
    assert_user_error(result, *(n.format(root=root) for n in case.needles))
    data.assert_unchanged()
    outputs.assert_unchanged()  # no PNG, no .npz, nothing partial


@pytest.mark.parametrize("case", [p for p in ERRORS if not _on_real_data(p.values[0].key)])
def test_dataset_error(case: Case, roots, cli, tmp_path):
    _assert_dataset_error(case, roots(case.key), cli, tmp_path)


@pytest.mark.realdata
@pytest.mark.parametrize("case", [p for p in ERRORS if _on_real_data(p.values[0].key)])
def test_dataset_error_on_real_data(case: Case, real_roots, cli, tmp_path):
    _assert_dataset_error(case, real_roots(case.key), cli, tmp_path)


# --- a bad value in a neighbour track: a missing frame, counted, scores unchanged ---------------

NEIGHBOURS = [
    pytest.param(key, clean, 1, id=name)
    for key, clean, name in (
        ("av1-neighbour-x-nan", "av1-clean", "av1-neighbour-x-nan"),
        ("av2-unscored-nan", "av2-clean", "av2-unscored-track-nan"),
        ("av2s-pedestrian-nan", "av2s-clean", "av2-sensor-pedestrian-nan"),
        ("nus-neighbour-nan", "nus-clean", "nuscenes-neighbour-nan"),
        ("sn-pedestrian-nan", "sn-clean", "scenarionet-pedestrian-nan"),
    )
]


def _json(result: Any) -> dict[str, Any]:
    assert_success(result)
    return dict(json.loads(result.out))


def _assert_missing_and_counted(key: str, clean: str, dropped: int, roots: Callable[[str], Path], cli, tmp_path: Path):
    root, clean_root = roots(key), roots(clean)
    data = Snapshot(root)
    summary = _json(cli([*argv("summary", key, root, tmp_path), "--json"]))
    assert summary["bad_neighbour_frames"] == dropped
    assert _json(cli([*argv("summary", clean, clean_root, tmp_path), "--json"]))["bad_neighbour_frames"] == 0
    for method in ("cv", "oracle"):
        got = _json(cli([*argv(method, key, root, tmp_path), "--json"]))
        want = _json(cli([*argv(method, clean, clean_root, tmp_path), "--json"]))
        assert got["samples"] == want["samples"] == summary["samples"] > 0
        scores = [k for k in want if k.startswith(("minADE", "minFDE", "MissRate"))]
        # the same samples scored the same (up to summation-order rounding of the city transform)
        assert scores and all(np.isfinite(got[k]) and np.isclose(got[k], want[k], rtol=1e-12, atol=0) for k in scores)
    data.assert_unchanged()


@pytest.mark.parametrize(("key", "clean", "dropped"), [p for p in NEIGHBOURS if not _on_real_data(p.values[0])])
def test_bad_neighbour_frame_is_missing_and_counted(key, clean, dropped, roots, cli, tmp_path):
    _assert_missing_and_counted(key, clean, dropped, roots, cli, tmp_path)


@pytest.mark.realdata
@pytest.mark.parametrize(("key", "clean", "dropped"), [p for p in NEIGHBOURS if _on_real_data(p.values[0])])
def test_bad_neighbour_frame_is_missing_and_counted_on_real_data(key, clean, dropped, real_roots, cli, tmp_path):
    _assert_missing_and_counted(key, clean, dropped, real_roots, cli, tmp_path)


def test_neighbour_frame_is_missing_in_the_sample(roots):
    """The AV1 neighbour row with X = NaN reads as an unobserved frame, not as a position."""
    from bench.datasets import open_dataset

    root = roots("av1-neighbour-x-nan")
    sample = next(iter(open_dataset("argoverse1", root, "val")))
    assert np.isfinite(sample.neighbour_xy).all()
    clean = next(iter(open_dataset("argoverse1", roots("av1-clean"), "val")))
    assert sample.neighbour_valid.sum() == clean.neighbour_valid.sum() - 1
