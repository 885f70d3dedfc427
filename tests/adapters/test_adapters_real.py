"""Adapters on the real samples in ../shared/data; skipped when it is absent. Each test
prints its sample count and CV / physics-oracle metrics (run with -s to see them)."""

import shutil

import numpy as np
import pytest

from bench.datasets import open_dataset
from bench.evaluation.harness import evaluate_method

pytestmark = pytest.mark.realdata


def report(adapter):
    rows = {}
    for method in ("cv", "physics_oracle"):
        m = evaluate_method(adapter, method).metrics
        rows[method] = m
        print(
            f"{adapter.name}/{adapter.split} {method}: samples={int(m['samples'])} minADE_1={m['minADE_1']:.3f} "
            f"minFDE_1={m['minFDE_1']:.3f} MissRate_5_2={m['MissRate_5_2']:.3f}"
        )
    assert rows["physics_oracle"]["minADE_1"] <= rows["cv"]["minADE_1"] + 1e-12
    return rows


def test_argoverse1_forecasting_sample(shared_data):
    adapter = open_dataset("argoverse1", shared_data / "argoverse1" / "forecasting_sample")
    assert adapter.split == "sample"
    samples = list(adapter)
    assert len(samples) == 5
    s = samples[0]
    assert s.history_xy.shape == (20, 2) and s.future_xy.shape == (30, 2) and s.map_ref is None
    assert {x.neighbour_categories.count("AV") for x in samples} == {1}
    report(adapter)


def test_argoverse2_scenario(shared_data):
    adapter = open_dataset("argoverse2", shared_data / "av2" / "motion_forecasting")
    samples = list(adapter)
    assert len(samples) == 1 and adapter.source == "scenarios"
    s = samples[0]
    assert s.history_xy.shape == (50, 2) and s.future_xy.shape == (60, 2) and s.future_valid.all()
    geometry = adapter.load_map(s.map_ref)
    assert len(geometry.drivable_areas) > 0 and len(geometry.lane_centerlines) > 0
    report(adapter)


def test_argoverse2_sensor_logs_split_by_log(shared_data):
    root = shared_data / "av2" / "sensor_logs"
    whole, train, val = (open_dataset("argoverse2", root, s) for s in ("sample", "sample_train", "sample_val"))
    assert whole.available_splits() == ("sample", "sample_train", "sample_val")
    assert train.scene_ids() == ["3b3570b4-7b0b-3268-a571-b0889dbf40b6"]
    assert val.scene_ids() == ["3bffdcff-c3a7-38b6-a0f2-64196d130958"]
    counts = {a.split: sum(1 for _ in a) for a in (whole, train, val)}
    # one log trains, the other validates: no window of one is in the other
    assert counts == {"sample": 461, "sample_train": 256, "sample_val": 205}
    # a single folder has nothing to split
    assert open_dataset("argoverse2", shared_data / "av2" / "motion_forecasting").available_splits() == ("sample",)


def test_scenarionet_scenes_split_by_scene(shared_data):
    root = shared_data / "scenarionet" / "nuscenes-mini"
    train, val = (open_dataset("scenarionet", root, s) for s in ("scene_train", "scene_val"))
    assert [i[-4:] for i in train.scene_ids()] == ["0061", "0103", "0553"]
    assert [i[-4:] for i in val.scene_ids()] == ["0655", "0757"]
    assert not {s.scene_id for s in train} & {s.scene_id for s in val}


def test_argoverse2_sensor_logs(shared_data):
    adapter = open_dataset("argoverse2", shared_data / "av2" / "sensor_logs")
    assert adapter.source == "sensor" and adapter.protocol.name == "av2_sensor_av1_window"
    samples = list(adapter)
    assert len(samples) > 100
    assert len({s.scene_id for s in samples}) == 2
    assert all(s.future_valid.all() and s.history_valid.all() for s in samples)
    # Cuboids moved into the city frame: ground-truth futures stay on the log's drivable area.
    from shapely import contains_xy
    from shapely.geometry import Polygon
    from shapely.ops import unary_union

    by_log = {}
    for s in samples:
        by_log.setdefault(s.map_ref, []).append(s)
    for ref, group in by_log.items():
        area = unary_union([Polygon(p) for p in adapter.load_map(ref).drivable_areas]).buffer(1.0)
        pts = np.concatenate([g.future_xy for g in group])
        assert contains_xy(area, pts[:, 0], pts[:, 1]).mean() > 0.95
    report(adapter)


def test_scenarionet_nuscenes_mini(shared_data):
    root = shared_data / "scenarionet" / "nuscenes-mini"
    adapter = open_dataset("scenarionet", root)
    samples = list(adapter)
    assert len({s.scene_id for s in samples}) == 5
    assert all(s.hz == 2.0 and s.history_xy.shape == (3, 2) and s.future_xy.shape == (12, 2) for s in samples)
    assert all(s.agent_category.startswith("vehicle.") for s in samples)
    challenge = open_dataset("scenarionet", root, prediction_scenes=shared_data / "nuscenes" / "prediction_scenes.json")
    chosen = list(challenge)
    assert 0 < len(chosen) <= len(samples)
    import json

    split = json.loads((shared_data / "nuscenes" / "prediction_scenes.json").read_text())
    for s in chosen:
        assert any(k.startswith(s.agent_id + "_") for k in split[s.scene_id])
    assert [s.scene_id for s in open_dataset("scenarionet", root, "mini_val")] and all(
        s.scene_id == "scene-0103" for s in open_dataset("scenarionet", root, "mini_val")
    )
    report(challenge)


def test_nuscenes_split_file_counts(shared_data, tmp_path):
    from nuscenes.eval.prediction.splits import get_prediction_challenge_split

    (tmp_path / "maps" / "prediction").mkdir(parents=True)
    shutil.copy(shared_data / "nuscenes" / "prediction_scenes.json", tmp_path / "maps" / "prediction")
    counts = {s: len(get_prediction_challenge_split(s, str(tmp_path))) for s in ("train", "train_val", "val")}
    assert counts == {"train": 32186, "train_val": 8560, "val": 9041}
