"""Write the town as a nuScenes v1.0-mini dataroot (FORMATS.md 2): 13 tables, map-expansion
JSON for all four maps, and `maps/prediction/prediction_scenes.json`.

Scenes carry the real v1.0-mini scene names so they fall into the challenge's mini splits;
global coordinates are the town's shifted by `NUSCENES_OFFSET_M` so they lie inside every
map's hard-coded size.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Final

import numpy as np

from adapters.nuscenes import MAP_NAMES, TABLES
from adapters.synthetic.common import token, write_json
from adapters.synthetic.simulate import SIM_HZ, Track, simulate_episode
from adapters.synthetic.town import Town
from bench.core.geometry import yaw_to_quaternion
from bench.core.kinematics import MOVING_DISPLACEMENT_M
from bench.core.typing import NDArrayAny

NUSCENES_OFFSET_M: Final = np.array([300.0, 300.0])
MINI_TRAIN: Final = (
    "scene-0061",
    "scene-0553",
    "scene-0655",
    "scene-0757",
    "scene-0796",
    "scene-1077",
    "scene-1094",
    "scene-1100",
)
MINI_VAL: Final = ("scene-0103", "scene-0916")
SCENE_S: Final = 20.0
KEYFRAME_EVERY: Final = 5  # 10 Hz simulation -> 2 Hz keyframes
VEHICLES_PER_SCENE: Final = 10
PREDICT_EVERY_KEYFRAMES: Final = 3
FUTURE_KEYFRAMES: Final = 12
START_US: Final = 1_533_000_000_000_000


def _map_expansion(town: Town, map_name: str) -> dict[str, Any]:
    nodes: list[dict[str, Any]] = []
    polygons: list[dict[str, Any]] = []

    def polygon(ring: NDArrayAny, kind: str) -> str:
        tokens = []
        for x, y in ring + NUSCENES_OFFSET_M:
            t = token(map_name, "node", len(nodes))
            nodes.append({"token": t, "x": float(x), "y": float(y)})
            tokens.append(t)
        pt = token(map_name, "polygon", kind, len(polygons))
        polygons.append({"token": pt, "exterior_node_tokens": tokens, "holes": []})
        return pt

    drivable = {
        "token": token(map_name, "drivable"),
        "polygon_tokens": [polygon(p, "da") for p in town.drivable_pieces],
    }
    lanes, connectors, arclines, connectivity = [], [], {}, {}
    for lid, lane in sorted(town.lanes.items()):
        lt = token(map_name, "lane", lid)
        rec: dict[str, Any] = {"token": lt, "polygon_token": polygon(lane.polygon(), "lane")}
        if lane.is_connector:
            connectors.append(rec)
        else:
            rec.update(
                lane_type="CAR",
                from_edge_line_token="",
                to_edge_line_token="",
                left_lane_divider_segments=[],
                right_lane_divider_segments=[],
            )
            lanes.append(rec)
        x, y, yaw = lane.start_pose
        x, y = x + NUSCENES_OFFSET_M[0], y + NUSCENES_OFFSET_M[1]
        if lane.turn == "NONE":
            path = {
                "start_pose": [x, y, yaw],
                "shape": "LSL",
                "radius": 999.999,
                "segment_length": [0.0, lane.length_m, 0.0],
            }
        else:
            arc = lane.radius_m * np.pi / 2
            path = {
                "start_pose": [x, y, yaw],
                "shape": "LSL" if lane.turn == "LEFT" else "RSR",
                "radius": lane.radius_m,
                "segment_length": [arc, 0.0, 0.0],
            }
        ex, ey = lane.points[-1] + NUSCENES_OFFSET_M
        path["end_pose"] = [float(ex), float(ey), 0.0]
        arclines[lt] = [path]
        connectivity[lt] = {
            "incoming": [token(map_name, "lane", p) for p in lane.predecessors],
            "outgoing": [token(map_name, "lane", s) for s in lane.successors],
        }
    crossings = [
        {"token": token(map_name, "ped", i), "polygon_token": polygon(c, "ped"), "road_segment_token": ""}
        for i, c in enumerate(town.crossings)
    ]
    empty_lists = (
        "line",
        "road_segment",
        "road_block",
        "walkway",
        "stop_line",
        "carpark_area",
        "road_divider",
        "lane_divider",
        "traffic_light",
    )
    out: dict[str, Any] = {
        "version": "1.3",
        "canvas_edge": [1000.0, 1000.0],
        "node": nodes,
        "polygon": polygons,
        "drivable_area": [drivable],
        "lane": lanes,
        "lane_connector": connectors,
        "ped_crossing": crossings,
        "arcline_path_3": arclines,
        "connectivity": connectivity,
    }
    out.update({k: [] for k in empty_lists})
    return out


def _tiny_png(path: Path) -> None:
    import cv2

    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), np.zeros((8, 8), np.uint8))


def write_nuscenes(town: Town, out: Path, seed: int) -> dict[str, int]:
    """Write `out/` as a v1.0-mini dataroot; returns counts per split."""
    rng = np.random.default_rng([seed, 1])
    tables: dict[str, list[dict[str, Any]]] = {n: [] for n in TABLES}
    categories: dict[str, str] = {}
    prediction: dict[str, list[str]] = {}
    logs_by_map: dict[str, list[str]] = {m: [] for m in MAP_NAMES}
    counts = {"mini_train": 0, "mini_val": 0}
    for si, name in enumerate(MINI_TRAIN + MINI_VAL):
        map_name = MAP_NAMES[si % len(MAP_NAMES)]
        log_t, scene_t = token(seed, "log", name), token(seed, "scene", name)
        logs_by_map[map_name].append(log_t)
        tables["log"].append(
            {
                "token": log_t,
                "logfile": f"synthetic-{name}",
                "vehicle": "synthetic",
                "date_captured": "2018-08-01",
                "location": map_name,
            }
        )
        tracks = simulate_episode(town, rng, SCENE_S, VEHICLES_PER_SCENE, first_id=1)
        frames = np.arange(0, int(SCENE_S * SIM_HZ) + 1, KEYFRAME_EVERY)
        sample_tokens = [token(seed, name, "sample", k) for k in range(len(frames))]
        for k, st in enumerate(sample_tokens):
            tables["sample"].append(
                {
                    "token": st,
                    "timestamp": START_US + si * 10**8 + k * 500_000,
                    "scene_token": scene_t,
                    "prev": sample_tokens[k - 1] if k else "",
                    "next": sample_tokens[k + 1] if k + 1 < len(sample_tokens) else "",
                }
            )
        tables["scene"].append(
            {
                "token": scene_t,
                "log_token": log_t,
                "nbr_samples": len(frames),
                "name": name,
                "description": "trajset-bench generated town",
                "first_sample_token": sample_tokens[0],
                "last_sample_token": sample_tokens[-1],
            }
        )
        keys: list[str] = []
        for tr in tracks:
            keys += _write_track(tables, categories, tr, frames, sample_tokens, seed, name)
        prediction[name] = keys
        counts["mini_train" if name in MINI_TRAIN else "mini_val"] += len(keys)
    tables["category"] = [
        {"token": t, "name": n, "description": n, "index": i} for i, (n, t) in enumerate(sorted(categories.items()))
    ]
    for map_name in MAP_NAMES:
        mt = token(seed, "map", map_name)
        filename = f"maps/{mt}.png"
        _tiny_png(out / filename)
        tables["map"].append(
            {"token": mt, "log_tokens": logs_by_map[map_name], "category": "semantic_prior", "filename": filename}
        )
        write_json(out / "maps" / "expansion" / f"{map_name}.json", _map_expansion(town, map_name))
    for name, records in tables.items():
        write_json(out / "v1.0-mini" / f"{name}.json", records)
    write_json(out / "maps" / "prediction" / "prediction_scenes.json", prediction)
    return counts


def _write_track(
    tables: dict[str, list[dict[str, Any]]],
    categories: dict[str, str],
    tr: Track,
    frames: NDArrayAny,
    sample_tokens: list[str],
    seed: int,
    scene: str,
) -> list[str]:
    valid = tr.valid[frames]
    if valid.sum() < 2:
        return []
    cat_t = categories.setdefault(tr.category, token(seed, "category", tr.category))
    inst_t = token(seed, scene, "instance", tr.track_id)
    idx = np.flatnonzero(valid)
    ann_t = [token(seed, scene, "ann", tr.track_id, k) for k in idx]
    xy = tr.xy[frames] + NUSCENES_OFFSET_M
    quats = yaw_to_quaternion(tr.heading[frames])
    for j, k in enumerate(idx):
        tables["sample_annotation"].append(
            {
                "token": ann_t[j],
                "sample_token": sample_tokens[k],
                "instance_token": inst_t,
                "attribute_tokens": [],
                "visibility_token": "",
                "num_lidar_pts": 10,
                "num_radar_pts": 0,
                "translation": [float(xy[k, 0]), float(xy[k, 1]), 1.0],
                "size": [tr.width_m, tr.length_m, 1.8],
                "rotation": [float(q) for q in quats[k]],
                "prev": ann_t[j - 1] if j else "",
                "next": ann_t[j + 1] if j + 1 < len(idx) else "",
            }
        )
    tables["instance"].append(
        {
            "token": inst_t,
            "category_token": cat_t,
            "nbr_annotations": len(idx),
            "first_annotation_token": ann_t[0],
            "last_annotation_token": ann_t[-1],
        }
    )
    keys = []
    for j, k in enumerate(idx):
        if j < 1 or j + FUTURE_KEYFRAMES >= len(idx) or k % PREDICT_EVERY_KEYFRAMES:
            continue
        window = xy[idx[max(0, j - 2)] : idx[j + FUTURE_KEYFRAMES] + 1]
        if np.linalg.norm(window[-1] - window[0]) >= MOVING_DISPLACEMENT_M:
            keys.append(f"{inst_t}_{sample_tokens[k]}")
    return keys
