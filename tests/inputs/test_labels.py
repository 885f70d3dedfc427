"""Drivable-area labels r[k] for the off-road loss, and the memory-mapped feature cache."""

from __future__ import annotations

import tempfile
from itertools import islice
from pathlib import Path

import numpy as np
import pytest

from adapters.synthetic.futures import kinematic_futures
from bench.core.drivable import densify, offroad_modes, onroad_labels, polygon_contains, rasterize_drivable
from bench.core.schema import MapGeometry

# a 10 m wide road along +x; north of it (y > 5) a building block, i.e. not drivable
ROAD = np.array([[-50.0, -5.0], [200.0, -5.0], [200.0, 5.0], [-50.0, 5.0]])


def test_straight_is_on_road_and_turn_into_building_is_off():
    raster = rasterize_drivable(MapGeometry(drivable_areas=(ROAD,)), 0.1)
    t = np.arange(1, 13)[:, None] / 2.0
    straight = np.concatenate([np.zeros_like(t), 8.0 * t], 1)  # agent frame: +y is ahead
    left_turn = straight + np.concatenate([-(t**2) * 0.5, np.zeros_like(t)], 1)  # drifts left (north) off the road
    r = onroad_labels(np.stack([straight, left_turn]), np.array([0.0, -1.75]), 0.0, raster)
    assert r.tolist() == [True, False]
    # the same trajectory 90 degrees off the road's heading leaves it at once
    assert onroad_labels(straight[None], np.array([0.0, -1.75]), np.pi / 2, raster).tolist() == [False]


# an L-shaped road (metres): north along x in [-2, 2], then east along y in [16, 20]; the
# inside of the bend (x > 2, y < 16) is not drivable
L_ROAD = (
    np.array([[-2.0, -5.0], [2.0, -5.0], [2.0, 20.0], [-2.0, 20.0]]),
    np.array([[-2.0, 16.0], [40.0, 16.0], [40.0, 20.0], [-2.0, 20.0]]),
)


def test_a_corner_cut_between_on_road_points_is_off_road():
    raster = rasterize_drivable(MapGeometry(drivable_areas=L_ROAD), 0.1)
    north = [(0.0, y) for y in range(0, 16, 2)]  # 8 points, 2 m apart
    # 12 points each, as nuScenes' 6 s at 2 Hz; the agent at the origin heading +y, so the
    # agent frame is the global frame. Round the bend, and across its inside: (0, 14) to
    # (6, 18) passes x = 2 at y = 15.3, off the road, though every point is on it.
    around = np.array([*north, (0.0, 18.0), (6.0, 18.0), (12.0, 18.0), (18.0, 18.0)])
    cut = np.array([*north, (6.0, 18.0), (12.0, 18.0), (18.0, 18.0), (24.0, 18.0)])
    sets = np.stack([around, cut])
    assert polygon_contains(MapGeometry(drivable_areas=L_ROAD), sets).all()  # every point is on the road
    assert onroad_labels(sets, np.zeros(2), np.pi / 2, raster).tolist() == [True, False]
    # DAC tests the points only: both are on-road there
    assert (~offroad_modes(sets, raster)).tolist() == [True, True]
    # the path is tested every mask cell: a cut 0.3 m deep into the bend's inside is found
    # ((1.5, 15) to (3, 16.3) is off the road from x = 2 to y = 16, 0.29 m deep at most)
    shallow = np.array([*north[:-1], (1.5, 15.0), (3.0, 16.3), (8.0, 18.0), (14.0, 18.0), (20.0, 18.0)])
    assert polygon_contains(MapGeometry(drivable_areas=L_ROAD), shallow).all()
    assert onroad_labels(shallow[None], np.zeros(2), np.pi / 2, raster).tolist() == [False]
    assert (~offroad_modes(shallow[None], raster)).tolist() == [True]


@pytest.mark.realdata
def test_mask_lookup_agrees_with_exact_polygons_on_real_av2(shared_data):
    from bench.datasets import open_dataset

    adapter = open_dataset("argoverse2", shared_data / "av2" / "sensor_logs", "sample")
    samples = list(adapter)[::23]
    candidates = kinematic_futures(300, 30, 10.0, seed=5)
    ours, exact = [], []
    for s in samples:
        raster = adapter.drivable_raster(s.map_ref)
        geometry = adapter.load_map(s.map_ref)
        ours.append(onroad_labels(candidates, s.present_xy, s.present_yaw, raster))
        global_xy = s.to_global(candidates)
        exact.append(polygon_contains(geometry, global_xy).all(-1))
    ours_a, exact_a = np.concatenate(ours), np.concatenate(exact)
    assert 0.1 < exact_a.mean() < 0.9, "the check needs both on- and off-road trajectories"
    assert (ours_a == exact_a).mean() >= 0.99


def test_feature_cache_round_trip(embedded_root, tmp_path):
    from bench.core.errors import DataFormatError
    from bench.datasets import open_dataset
    from bench.inputs.feature_cache import FeatureCache, build_feature_cache
    from bench.inputs.raster import Rasterizer, get_raster_config
    from bench.inputs.trajsets import TrajectorySet, greedy_cover

    adapter = open_dataset("argoverse1", None, "val")
    samples = list(islice(adapter, 12))
    futures = np.stack([s.future_agent_xy for s in samples])
    ts = TrajectorySet(futures[greedy_cover(futures, 2.0)], 2.0, "greedy", "argoverse1", "argoverse1", 10.0, 30, 12)
    rasterizer = Rasterizer(get_raster_config("cpu"), adapter.load_map)
    n = build_feature_cache(
        samples,
        tmp_path / "cache",
        rasterizer=rasterizer,
        drivable=adapter.drivable_raster,
        trajectory_set=ts,
        future_steps=30,
    )
    cache = FeatureCache(tmp_path / "cache")
    assert n == len(cache) == 12 and cache.keys == [s.key for s in samples]
    assert np.array_equal(cache.rasters[3], rasterizer.render(samples[3]))
    want = onroad_labels(
        ts.trajectories, samples[5].present_xy, samples[5].present_yaw, adapter.drivable_raster(samples[5].map_ref)
    )
    assert np.array_equal(cache.onroad[5].astype(bool), want)
    assert np.allclose(cache.futures[7], samples[7].future_agent_xy, atol=1e-4)
    # a changed array of the right size fails its content digest; a truncated one, its size
    futures = tmp_path / "cache" / "futures.f32"
    original = futures.read_bytes()
    futures.write_bytes(original[8:] + original[:8])
    with pytest.raises(DataFormatError, match="futures.f32 does not match its recorded"):
        FeatureCache(tmp_path / "cache")
    futures.write_bytes(original)
    with (tmp_path / "cache" / "states.f32").open("r+b") as fh:
        fh.truncate(10)
    with pytest.raises(DataFormatError, match="states.f32 has 10 bytes"):
        FeatureCache(tmp_path / "cache")


def test_interrupted_cache_build_leaves_nothing(embedded_root, tmp_path):
    from bench.datasets import open_dataset
    from bench.inputs.feature_cache import build_feature_cache
    from bench.inputs.raster import Rasterizer, get_raster_config

    adapter = open_dataset("argoverse1", None, "val")

    def dies():
        yield from islice(adapter, 3)
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        build_feature_cache(
            dies(),
            tmp_path / "cache",
            rasterizer=Rasterizer(get_raster_config("cpu"), adapter.load_map),
            future_steps=30,
        )
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    ("dataset", "train", "val"), [("nuscenes", "mini_train", "mini_val"), ("argoverse2", "train", "val")]
)
def test_sets_rasters_and_labels_on_every_embedded_dataset(dataset, train, val, embedded_root):
    from bench.datasets import open_dataset
    from bench.inputs.feature_cache import FeatureCache, build_feature_cache
    from bench.inputs.raster import Rasterizer, get_raster_config
    from bench.inputs.trajsets import build_trajectory_set

    train_ds = open_dataset(dataset, None, train)
    ts = build_trajectory_set(train_ds, train_ds.protocol, dataset=dataset, epsilon_m=3.0)
    assert ts.size > 5 and ts.extra["coverage"] == 1.0
    val_ds = open_dataset(dataset, None, val)
    samples = list(islice(val_ds, 8))
    with tempfile.TemporaryDirectory() as tmp:
        build_feature_cache(
            samples,
            Path(tmp) / "c",
            rasterizer=Rasterizer(get_raster_config("cpu"), val_ds.load_map),
            drivable=val_ds.drivable_raster,
            trajectory_set=ts,
            future_steps=val_ds.protocol.future_steps,
        )
        cache = FeatureCache(Path(tmp) / "c")
        onroad = np.asarray(cache.onroad, dtype=bool)
    assert 0.0 < onroad.mean() < 1.0
    # the label of a set trajectory is the DAC rule applied to the same trajectory as a
    # prediction, densified to the mask's cell; so a trajectory on-road by label is on-road for DAC
    s = samples[0]
    raster = val_ds.drivable_raster(s.map_ref)
    as_prediction = s.to_global(ts.trajectories)
    assert np.array_equal(onroad[0], ~offroad_modes(densify(as_prediction, raster.cell_m), raster))
    assert not (onroad[0] & offroad_modes(as_prediction, raster)).any()
