"""Raster throughput beside nuscenes-devkit's InputRepresentation, same samples, same run.

Both render the paper's geometry (0.25 m/px, 80 m ahead, 20 m behind, 50 m each side) on a
nuScenes-format dataroot whose drivable area is the real Boston map (tests/perf/boston.py),
on one core. Ours starts each round with an empty canvas, so the per-city static render is
included. Run with `pytest tests/perf --benchmark-enable`; the group `raster-boston` gives
the ratio quoted in the README (40 samples; 4 as a check without --benchmark-enable).
Skips without ../shared/data.
"""

from __future__ import annotations

import os

import numpy as np
import pytest

from tests.perf.helpers import benchmarks_disabled, build_boston_root

pytestmark = pytest.mark.realdata  # every benchmark here renders the real Boston drivable area

N_SAMPLES = 40
os.environ.setdefault("OMP_NUM_THREADS", "1")


@pytest.fixture(scope="module")
def boston(embedded_root, tmp_path_factory, request, shared_sample):
    import cv2

    from bench.datasets import open_dataset

    geojson = shared_sample("nuscenes", "drivable_area", "boston_drivable_area.json")
    cv2.setNumThreads(1)
    base = open_dataset("nuscenes", None, "mini_val")
    centre = np.median(np.array([s.present_xy for s in base]), axis=0)
    root = build_boston_root(
        embedded_root / "nuscenes", geojson, tmp_path_factory.mktemp("boston") / "nuscenes", centre
    )
    adapter = open_dataset("nuscenes", root, "mini_val")
    n = 4 if benchmarks_disabled(request.config) else N_SAMPLES  # a quick check in the default run
    every = list(adapter)
    samples = every[:: max(1, len(every) // n)][:n]
    return adapter, samples


def devkit_representation(adapter):
    from nuscenes.prediction.input_representation.agents import AgentBoxesWithFadedHistory
    from nuscenes.prediction.input_representation.combinators import Rasterizer as Combinator
    from nuscenes.prediction.input_representation.interface import InputRepresentation
    from nuscenes.prediction.input_representation.static_layers import StaticLayerRasterizer

    extent = {"meters_ahead": 80, "meters_behind": 20, "meters_left": 50, "meters_right": 50}
    static = StaticLayerRasterizer(adapter.helper, resolution=0.25, **extent)
    agents = AgentBoxesWithFadedHistory(adapter.helper, seconds_of_history=1, resolution=0.25, **extent)
    return InputRepresentation(static, agents, Combinator())


@pytest.mark.benchmark(group="raster-boston")
def test_devkit_input_representation(benchmark, boston):
    adapter, samples = boston
    rep = devkit_representation(adapter)
    images = benchmark.pedantic(
        lambda: [rep.make_input_representation(s.agent_id, s.frame_id) for s in samples], rounds=1, iterations=1
    )
    assert images[0].shape == (400, 400, 3)
    benchmark.extra_info["samples_per_round"] = len(samples)


@pytest.mark.benchmark(group="raster-boston")
def test_ours_cold(benchmark, boston):
    """Each round starts from an empty canvas: the city's static tiles are rendered too."""
    from bench.inputs.raster import Rasterizer, get_raster_config

    adapter, samples = boston

    def run():
        rasterizer = Rasterizer(get_raster_config("paper"), adapter.load_map)
        return [rasterizer.render(s) for s in samples]

    images = benchmark.pedantic(run, rounds=5, iterations=1, warmup_rounds=1)
    assert images[0].shape == (400, 400, 3) and images[0].any()
    benchmark.extra_info["samples_per_round"] = len(samples)


@pytest.mark.benchmark(group="raster-boston")
def test_ours_warm(benchmark, boston):
    """The steady state of an epoch: the canvas already holds the tiles these samples need."""
    from bench.inputs.raster import Rasterizer, get_raster_config

    adapter, samples = boston
    rasterizer = Rasterizer(get_raster_config("paper"), adapter.load_map)
    for s in samples:
        rasterizer.render(s)
    images = benchmark.pedantic(lambda: [rasterizer.render(s) for s in samples], rounds=5, iterations=1)
    assert images[0].shape == (400, 400, 3)
    benchmark.extra_info["samples_per_round"] = len(samples)
