"""The BEV raster: geometry, rotation, fading, determinism, and nuscenes-devkit agreement."""

from __future__ import annotations

import colorsys
from dataclasses import replace

import numpy as np
import pytest

from bench.raster import COLOURS, Rasterizer, get_raster_config
from bench.schema import MapGeometry
from tests.factories import sample_at


def square(centre, half=0.5):
    cx, cy = centre
    return np.array([[cx - half, cy - half], [cx + half, cy - half], [cx + half, cy + half], [cx - half, cy + half]])


def rasterizer_for(geometry, preset="paper", **over):
    return Rasterizer(get_raster_config(preset, **over), lambda ref: geometry)


@pytest.mark.parametrize("yaw", [0.0, 0.7, np.pi / 2, -2.5, np.pi])
def test_point_ten_metres_ahead(yaw):
    origin = np.array([103.2, -57.9])
    d = np.array([np.cos(yaw), np.sin(yaw)])
    right = np.array([np.sin(yaw), -np.cos(yaw)])
    ahead, to_right = origin + 10 * d, origin + 5 * right
    geometry = MapGeometry(drivable_areas=(square(ahead),), crossings=(square(to_right),))
    r = rasterizer_for(geometry)
    labels = r.map_labels(sample_at(tuple(origin), yaw, agent_size_m=[0.1, 0.1]))
    # 10 m ahead at 0.25 m/px: 40 rows up from the agent's row 320; 5 m right: 20 columns right
    assert labels[280, 200] == 1 and labels[320, 220] == 2
    rows, cols = np.nonzero(labels == 1)
    assert abs(rows.mean() - 280) <= 0.5 and abs(cols.mean() - 200) <= 0.5
    assert labels.sum() < 200  # nothing else drawn


def test_heading_up_rotation_and_presets():
    # a long road along the agent's heading appears as a vertical band whatever the yaw
    for yaw in (0.3, 2.0):
        d, n = np.array([np.cos(yaw), np.sin(yaw)]), np.array([-np.sin(yaw), np.cos(yaw)])
        road = np.array([-100 * d - 3 * n, 100 * d - 3 * n, 100 * d + 3 * n, -100 * d + 3 * n])
        labels = rasterizer_for(MapGeometry(drivable_areas=(road,))).map_labels(sample_at((0, 0), yaw))
        cols = np.nonzero(labels.any(0))[0]
        assert labels.all(0)[190:211].all() and cols.min() >= 186 and cols.max() <= 214  # 25 px, +-1 px jaggies
    narrow = get_raster_config("paper_narrow")
    assert narrow.extent_m == {"ahead": 80.0, "behind": 20.0, "left": 25.0, "right": 25.0}
    assert get_raster_config("paper").extent_m == {"ahead": 80.0, "behind": 20.0, "left": 50.0, "right": 50.0}


def test_lane_hue_follows_direction():
    yaw = 0.4
    d = np.array([np.cos(yaw), np.sin(yaw)])
    same = np.stack([np.linspace(-30, 30, 61) * d[0] + 2 * d[1], np.linspace(-30, 30, 61) * d[1] - 2 * d[0]], -1)
    image = rasterizer_for(MapGeometry(lane_centerlines=(same, same[::-1] - 6 * np.array([d[1], -d[0]]))), "paper",
                           draw_agents=False).render(sample_at((0, 0), yaw))
    # same direction: hue 0.5 (cyan); opposite: hue 0 (red); lane yaw is binned to 1.45 degrees
    assert np.abs(image[300, 208].astype(int) - (0, 255, 255)).max() <= 4
    assert np.abs(image[300, 184].astype(int) - (255, 0, 0)).max() <= 4


@pytest.mark.parametrize(("fade", "channel"), [("saturation", 1), ("value", 2)])
def test_history_fading(fade, channel):
    s = sample_at((0, 0), 0.0, history=3, speed=10.0, agent_size_m=[2.0, 2.0])
    image = rasterizer_for(MapGeometry(), fade=fade).render(s)
    # boxes 5 m apart along the heading: present at row 320, older at 340 and 360
    hsv = [colorsys.rgb_to_hsv(*(image[row, 200] / 255.0)) for row in (360, 340, 320)]
    assert [round(h[channel], 2) for h in hsv] == [0.4, 0.7, 1.0]
    assert tuple(image[320, 200]) == COLOURS["target"]


def test_deterministic_and_agents_on_top(embedded_root):
    from bench.harness import open_dataset

    adapter = open_dataset("argoverse1", None, "val")
    samples = list(adapter)[:5]
    a = [Rasterizer(get_raster_config("cpu"), adapter.load_map).render(s) for s in samples]
    b = [Rasterizer(get_raster_config("cpu"), adapter.load_map).render(s) for s in samples[::-1]][::-1]
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    assert all(tuple(x[160, 100]) == COLOURS["target"] for x in a)


def test_agrees_with_nuscenes_devkit_input_representation(embedded_root):
    from nuscenes.prediction.input_representation.agents import AgentBoxesWithFadedHistory
    from nuscenes.prediction.input_representation.static_layers import StaticLayerRasterizer

    from bench.harness import open_dataset

    adapter = open_dataset("nuscenes", None, "mini_val")
    samples = list(adapter)[::10]
    static = StaticLayerRasterizer(adapter.helper, layer_names=["drivable_area"], colors=[(255, 255, 255)])
    agents = AgentBoxesWithFadedHistory(adapter.helper, seconds_of_history=1)
    # same resolution and extent as the devkit defaults (0.1 m/px, 40 m ahead, 10 behind, 25 each side)
    ours = Rasterizer(get_raster_config("devkit"),
                      lambda ref: replace(adapter.load_map(ref), lane_centerlines=(), crossings=()))

    def red(img):
        return (img[..., 0] > 90) & (img[..., 1] < 50) & (img[..., 2] < 50)

    ious = []
    for s in samples:
        d_static = static.make_representation(s.agent_id, s.frame_id)
        white, black = (d_static == 255).all(-1), (d_static == 0).all(-1)
        labels = ours.map_labels(s)
        # the devkit always draws lanes on top; compare the pixels it left white or black
        assert ((labels > 0) == white)[white | black].mean() >= 0.99
        d_agents = agents.make_representation(s.agent_id, s.frame_id)
        mine = np.zeros_like(d_static)
        ours.draw_agents(mine, s)
        ro, rd = red(mine), red(d_agents)
        ious.append((ro & rd).sum() / (ro | rd).sum())
        assert np.abs(np.argwhere(ro).mean(0) - np.argwhere(rd).mean(0)).max() <= 2.0  # placement, pixels
    assert min(ious) >= 0.85 and np.mean(ious) >= 0.93  # orientation and size


def test_cli_raster_writes_png_or_fails_cleanly(embedded_root, shared_data, tmp_path, capsys):
    import cv2

    from bench.cli import main

    out = tmp_path / "r.png"
    assert main(["raster", "--dataset", "nuscenes", "--index", "3", "--out", str(out), "--preset", "cpu"]) == 0
    image = cv2.imread(str(out))
    assert image.shape == (200, 200, 3) and "agent at row 160 col 100" in capsys.readouterr().out
    nomap = tmp_path / "nomap.png"
    root = shared_data / "argoverse1" / "forecasting_sample"
    assert main(["raster", "--dataset", "argoverse1", "--dataroot", str(root), "--index", "0", "--out", str(nomap)]) == 2
    err = capsys.readouterr().err
    assert "has no map" in err and len(err.strip().splitlines()) == 1 and not nomap.exists()
    assert not list(tmp_path.glob(".nomap.png*"))
