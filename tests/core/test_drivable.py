"""Drivable-area masks, polygons with holes, and DAC / OffRoadRate against nuscenes-devkit."""

from __future__ import annotations

import json

import numpy as np
import pytest
from numpy.testing import assert_allclose

from bench.core.drivable import DrivableRaster, offroad_modes, rasterize_drivable, spline_resample
from bench.core.metrics import per_sample_dac
from bench.core.schema import MapGeometry

SQUARE = np.array([[0.0, 0.0], [20.0, 0.0], [20.0, 20.0], [0.0, 20.0]])
HOLE = np.array([[5.0, 5.0], [15.0, 5.0], [15.0, 15.0], [5.0, 15.0]])
ISLAND = np.array([[8.0, 8.0], [12.0, 8.0], [12.0, 12.0], [8.0, 12.0]])


def test_polygon_with_hole_and_island():
    geometry = MapGeometry(drivable_areas=(SQUARE, ISLAND), drivable_holes=((HOLE,), ()))
    raster = rasterize_drivable(geometry, 0.1)
    pts = np.array([[2.0, 2.0], [6.0, 6.0], [10.0, 10.0], [25.0, 5.0], [19.9, 19.9], [-3.0, -3.0]])
    assert raster.contains(pts).tolist() == [True, False, True, False, True, False]


def test_holes_must_match_polygons():
    with pytest.raises(ValueError, match="one tuple per drivable polygon"):
        MapGeometry(drivable_areas=(SQUARE, ISLAND), drivable_holes=((HOLE,),))


def test_argoverse1_raster_polygons_round_trip():
    from adapters.argoverse1_map import _raster_polygons

    mask = np.zeros((60, 80), np.uint8)
    mask[5:55, 5:75] = 1
    mask[15:45, 20:60] = 0  # a courtyard
    mask[25:35, 30:40] = 1  # a drivable island inside it
    se2 = np.array([[1.0, 0, -100.0], [0, 1.0, -200.0], [0, 0, 1]])  # city (100, 200) is pixel (0, 0)
    shells, holes = _raster_polygons(DrivableRaster(mask, se2))
    assert len(shells) == 2 and [len(h) for h in holes] == [1, 0]
    back = rasterize_drivable(MapGeometry(drivable_areas=shells, drivable_holes=holes), 1.0, margin_m=0.0)
    rows, cols = np.mgrid[0:60, 0:80]
    city = np.stack([cols + 100.0, rows + 200.0], -1)
    assert (back.contains(city) == (mask > 0)).mean() == 1.0


def test_per_sample_dac_hand_computed():
    offroad = np.array([[False, True, True], [True, False, False]])
    probs = np.array([[0.5, 0.3, 0.2], [0.6, 0.3, 0.1]])
    assert_allclose(per_sample_dac(offroad, probs, 1), [1.0, 0.0])
    assert_allclose(per_sample_dac(offroad, probs, 2), [0.5, 0.5])
    valid = np.array([[True, False, False], [True, True, True]])
    assert_allclose(per_sample_dac(offroad, probs, 3, valid), [1.0, 2 / 3])


def test_spline_resample_keeps_a_straight_line_straight():
    line = np.stack([np.zeros(12), np.linspace(1, 12, 12)], -1)
    out = spline_resample(line)
    assert out.shape == (200, 2)
    assert_allclose(out[:, 0], 0.0, atol=1e-6)
    assert_allclose(out[[0, -1], 1], [1.0, 12.0], atol=0.05)
    assert spline_resample(np.zeros((12, 2))).shape == (1, 2)  # a parked agent: one distinct point


def test_offroad_rules_agree_with_nuscenes_devkit(embedded_root):
    from nuscenes.eval.prediction.data_classes import Prediction
    from nuscenes.eval.prediction.metrics import OffRoadRate
    from nuscenes.map_expansion.map_api import NuScenesMap

    from bench.datasets import open_dataset

    adapter = open_dataset("nuscenes", None, "mini_val")
    samples = list(adapter)[::4]
    names = {s.map_ref.name for s in samples}
    # The devkit's metric on the devkit's own whole-map masks; __init__ would load all four maps.
    metric = OffRoadRate.__new__(OffRoadRate)
    metric.helper = adapter.helper
    metric.drivable_area_polygons = {
        n: NuScenesMap(dataroot=str(adapter.dataroot), map_name=n).get_map_mask(None, 0, ["drivable_area"], None)[0]
        for n in names
    }
    metric.pixels_per_meter, metric.number_of_points = 10, 200
    rng = np.random.default_rng(0)
    ours, ref = [], []
    for s in samples:
        spread = rng.uniform(0.5, 8.0, (6, 1, 1)) * rng.normal(size=(6, 1, 2)) * np.linspace(0, 1, 12)[None, :, None]
        modes = s.future_xy[None] + spread
        ours.append(offroad_modes(modes, adapter.drivable_raster(s.map_ref), "nuscenes_spline"))
        ref.append([metric(None, Prediction(s.agent_id, s.frame_id, m[None], np.ones(1)))[0] > 0 for m in modes])
    ours_a, ref_a = np.concatenate(ours), np.concatenate([np.array(r) for r in ref])
    assert 0.05 < ref_a.mean() < 0.95, "the case must mix on- and off-road modes"
    assert (ours_a == ref_a).mean() >= 0.99


@pytest.mark.realdata
def test_eval_reports_dac_and_refuses_without_map(embedded_root, shared_data, capsys):
    from bench.cli.main import main

    assert main(["eval", "--dataset", "argoverse1", "--method", "cv", "--json"]) == 0
    metrics = json.loads(capsys.readouterr().out)
    assert {"DAC_1", "DAC_5", "DAC_6", "DAC_10"} <= set(metrics) and 0.5 < metrics["DAC_6"] <= 1.0
    root = shared_data / "argoverse1" / "forecasting_sample"
    assert main(["eval", "--dataset", "argoverse1", "--dataroot", str(root), "--method", "cv", "--json"]) == 0
    assert "DAC_1" not in json.loads(capsys.readouterr().out)
    assert main(["eval", "--dataset", "argoverse1", "--dataroot", str(root), "--method", "cv", "--dac", "on"]) == 2
    assert "has no map" in capsys.readouterr().err
