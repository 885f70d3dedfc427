"""The BEV raster: geometry, rotation, fading, determinism, and nuscenes-devkit agreement."""

from __future__ import annotations

import colorsys
from dataclasses import replace

import numpy as np
import pytest

from bench.core.schema import MapGeometry
from bench.inputs.raster import COLOURS, DEVKIT_LANE_THICKNESS_PX, Rasterizer, get_raster_config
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
    image = rasterizer_for(
        MapGeometry(lane_centerlines=(same, same[::-1] - 6 * np.array([d[1], -d[0]]))), "paper", draw_agents=False
    ).render(sample_at((0, 0), yaw))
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
    from bench.datasets import open_dataset

    adapter = open_dataset("argoverse1", None, "val")
    samples = list(adapter)[:5]
    a = [Rasterizer(get_raster_config("cpu"), adapter.load_map).render(s) for s in samples]
    b = [Rasterizer(get_raster_config("cpu"), adapter.load_map).render(s) for s in samples[::-1]][::-1]
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    assert all(tuple(x[160, 100]) == COLOURS["target"] for x in a)


def test_agrees_with_nuscenes_devkit_input_representation(embedded_root):
    from nuscenes.prediction.input_representation.agents import AgentBoxesWithFadedHistory
    from nuscenes.prediction.input_representation.static_layers import StaticLayerRasterizer

    from bench.datasets import open_dataset

    adapter = open_dataset("nuscenes", None, "mini_val")
    samples = list(adapter)[::10]
    static = StaticLayerRasterizer(adapter.helper, layer_names=["drivable_area"], colors=[(255, 255, 255)])
    agents = AgentBoxesWithFadedHistory(adapter.helper, seconds_of_history=1)
    # same resolution and extent as the devkit defaults (0.1 m/px, 40 m ahead, 10 behind, 25 each side)
    ours = Rasterizer(
        get_raster_config("devkit"), lambda ref: replace(adapter.load_map(ref), lane_centerlines=(), crossings=())
    )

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


@pytest.mark.realdata
def test_cli_raster_writes_png_or_fails_cleanly(embedded_root, shared_data, tmp_path, capsys):
    import cv2

    from bench.cli.main import main

    out = tmp_path / "r.png"
    assert main(["raster", "--dataset", "nuscenes", "--index", "3", "--out", str(out), "--preset", "cpu"]) == 0
    image = cv2.imread(str(out))
    assert image.shape == (200, 200, 3) and "agent at row 160 col 100" in capsys.readouterr().out
    nomap = tmp_path / "nomap.png"
    root = shared_data / "argoverse1" / "forecasting_sample"
    assert (
        main(["raster", "--dataset", "argoverse1", "--dataroot", str(root), "--index", "0", "--out", str(nomap)]) == 2
    )
    err = capsys.readouterr().err
    assert "has no map" in err and len(err.strip().splitlines()) == 1 and not nomap.exists()
    assert not list(tmp_path.glob(".nomap.png*"))


# --- issue 9: walkways, lanes stopped at the devkit's distance, neighbours seen only in the history ---


def test_walkways_in_devkit_colour_and_order():
    # drivable, then crossing, then walkway, then lanes: each overwrites the one before (StaticLayerRasterizer)
    geometry = MapGeometry(
        drivable_areas=(square((0, 20), 15),),
        crossings=(square((0, 20), 4),),
        walkways=(square((4, 20), 4),),
        lane_centerlines=(np.array([[8.0, 0.0], [8.0, 40.0]]),),
    )
    image = rasterizer_for(geometry, draw_agents=False).render(sample_at((0, 0), np.pi / 2))
    # heading +y: global (x, y) lands at row 320 - 4 y, col 200 + 4 x
    assert tuple(image[240, 200 - 12]) == COLOURS["crossing"]  # crossing only
    assert tuple(image[240, 200 + 4]) == COLOURS["walkway"]  # walkway over crossing
    assert tuple(image[240, 200 + 24]) == COLOURS["walkway"]  # walkway over drivable
    assert tuple(image[240, 200 + 40]) == COLOURS["drivable"]
    lane = image[240, 200 + 32].astype(int)  # a lane along the heading (cyan, 1.45-degree bins), over the walkway
    assert np.abs(lane - (0, 255, 255)).max() <= 4
    assert COLOURS["walkway"] == (0, 0, 255)  # nuscenes-devkit's default for its `walkway` layer


def test_map_geometry_validates_walkways():
    with pytest.raises(ValueError, match=r"MapGeometry.walkways\[1\]"):
        MapGeometry(walkways=(square((0, 0)), np.zeros((3, 3))))
    g = MapGeometry(walkways=(square((500, -7)),))
    assert g.bounds() == (499.5, -7.5, 500.5, -6.5) and not g.walkways[0].flags.writeable
    assert MapGeometry().walkways == ()


@pytest.mark.parametrize("yaw", [0.0, np.pi / 4])
def test_lanes_stop_at_the_devkits_square(yaw):
    d, left = np.array([np.cos(yaw), np.sin(yaw)]), np.array([-np.sin(yaw), np.cos(yaw)])

    def lane(from_m, to_m, offset_m):  # along the heading, `offset_m` to the left, 1 m vertices
        s = np.arange(from_m, to_m + 0.5, 1.0)
        return s[:, None] * d + offset_m * left

    far, crossing_in, near = lane(60, 66, -6), lane(40, 78, 6), lane(-10, 30, 0)
    geometry = MapGeometry(lane_centerlines=(far, crossing_in, near))
    sample = sample_at((0, 0), yaw)
    devkit_like = rasterizer_for(geometry, "paper", draw_agents=False).map_labels(sample) >= 8
    to_the_edge = rasterizer_for(geometry, "paper", draw_agents=False, lane_radius_m=None).map_labels(sample) >= 8
    col_far, col_in = 200 + 24, 200 - 24  # 6 m right / left at 4 px/m

    def drawn(mask, col, from_m, to_m):
        return mask[320 - 4 * to_m : 320 - 4 * from_m, col - 1 : col + 2].any(1).mean()

    # a lane meeting the square is drawn whole, to 78 m ahead; the near lane always
    assert drawn(devkit_like, col_in, 41, 77) == 1.0 and drawn(devkit_like, 200, -9, 29) == 1.0
    if yaw == 0.0:
        # heading +x: the square ends 50 m ahead, so the lane 60-66 m ahead is not drawn
        assert drawn(devkit_like, col_far, 60, 66) == 0.0
    else:
        # heading diagonal: the north-up square reaches 50 * sqrt(2) = 70.7 m along it
        assert drawn(devkit_like, col_far, 61, 65) == 1.0
    assert drawn(to_the_edge, col_far, 61, 65) == 1.0 and devkit_like.sum() <= to_the_edge.sum()


def test_lane_square_selection_by_segment_not_vertex():
    from bench.inputs.mapcanvas import MapCanvas

    # a two-vertex lane crossing the square with both vertices outside it is selected
    across = np.array([[-80.0, 10.0], [80.0, 10.0]])
    outside = np.array([[-80.0, 60.0], [80.0, 60.0]])
    canvas = MapCanvas(MapGeometry(lane_centerlines=(across, outside)), 0.25)
    chosen = canvas.lanes_meeting_square(np.array([0.0, 0.0]), 50.0)
    assert chosen.tolist() == [True, False] and np.array_equal(canvas.lane_segments(chosen), across[None])
    assert canvas.lanes_meeting_square(np.array([0.0, 55.0]), 50.0).tolist() == [True, True]
    with pytest.raises(ValueError, match="lane_radius_m"):
        get_raster_config("paper", lane_radius_m=0.0)


def test_neighbour_seen_only_in_history_is_drawn():
    # a car 10 m to the agent's right on the two oldest of three frames, gone at the present
    s0 = sample_at((0, 0), np.pi / 2, history=3, speed=0.0, agent_size_m=[1.0, 1.0])
    n_xy = np.array([[[10.0, 0.0], [10.0, 5.0], [0.0, 0.0]], [[-10.0, 0.0], [0.0, 0.0], [0.0, 0.0]]])
    s = replace(
        s0,
        neighbour_ids=("gone", "once"),
        neighbour_categories=("vehicle.car", "vehicle.car"),
        neighbour_xy=n_xy,
        neighbour_heading=np.full((2, 3), np.pi / 2),
        neighbour_valid=np.array([[True, True, False], [True, False, False]]),
        neighbour_size_m=np.array([[2.0, 2.0], [2.0, 2.0]]),
    )
    image = np.zeros((400, 400, 3), np.uint8)
    rasterizer_for(MapGeometry()).draw_agents(image, s)
    # heading +y: global (x, y) at row 320 - 4 y, col 200 + 4 x; saturation fades 0.4 -> 1 over its 2 frames
    older, newer = (colorsys.rgb_to_hsv(*(image[r, 240] / 255.0)) for r in (320, 300))
    assert round(older[1], 2) == 0.4 and tuple(image[300, 240]) == COLOURS["vehicle"]
    assert tuple(image[320, 160]) == COLOURS["vehicle"]  # one observation: not faded (as the devkit)
    assert tuple(image[320, 200]) == COLOURS["target"]


def _root_with_walkways(nuscenes_root, out, samples):
    """A copy of the embedded nuScenes dataroot whose map expansions have an 8 m square
    walkway 12 m to the left of each given sample's agent (the embedded maps have none)."""
    import json

    out.mkdir(parents=True)
    for entry in nuscenes_root.iterdir():
        if entry.name != "maps":
            (out / entry.name).symlink_to(entry.resolve())
    (out / "maps" / "expansion").mkdir(parents=True)
    for entry in (nuscenes_root / "maps").iterdir():
        if entry.name != "expansion":
            (out / "maps" / entry.name).symlink_to(entry.resolve())
    for src in sorted((nuscenes_root / "maps" / "expansion").glob("*.json")):
        exp = json.loads(src.read_text())
        for i, s in enumerate(samples):
            yaw = s.present_yaw
            centre = s.present_xy + 12 * np.array([-np.sin(yaw), np.cos(yaw)])
            names = [f"walk-node-{i}-{k}" for k in range(4)]
            exp["node"].extend(
                {"token": n, "x": float(x), "y": float(y)} for n, (x, y) in zip(names, square(centre, 4.0), strict=True)
            )
            exp["polygon"].append({"token": f"walk-poly-{i}", "exterior_node_tokens": names, "holes": []})
            exp["walkway"].append({"token": f"walk-{i}", "polygon_token": f"walk-poly-{i}"})
        (out / "maps" / "expansion" / src.name).write_text(json.dumps(exp))
    return out


def _devkit_lane_mask(image):
    static = np.array([(0, 0, 0), (255, 255, 255), COLOURS["crossing"], COLOURS["walkway"]])
    return ~(image[..., None, :] == static).all(-1).any(-1)


def _hue(image):
    import cv2

    return cv2.cvtColor(np.ascontiguousarray(image), cv2.COLOR_RGB2HSV_FULL)[..., 0].astype(int)


@pytest.mark.parametrize(
    ("preset", "extent"),
    [
        ("devkit", {}),
        ("paper", {"resolution": 0.25, "meters_ahead": 80, "meters_behind": 20, "meters_left": 50, "meters_right": 50}),
    ],
)
def test_static_layers_agree_with_devkit_walkways_and_lanes(embedded_root, tmp_path, preset, extent):
    from nuscenes.prediction.input_representation.static_layers import StaticLayerRasterizer

    from bench.datasets import open_dataset

    base = open_dataset("nuscenes", None, "mini_val")
    samples = list(base)[::10]
    root = _root_with_walkways(embedded_root / "nuscenes", tmp_path / "nuscenes", samples)
    adapter = open_dataset("nuscenes", root, "mini_val")
    mine_samples = [adapter.sample_for_token(x.key, x.scene_id) for x in samples]
    assert len(adapter.load_map(mine_samples[0].map_ref).walkways) == len(samples)
    static = StaticLayerRasterizer(adapter.helper, **extent)  # its defaults: drivable, crossing, walkway
    # each preset at the lane width it uses: the devkit's 5 px at any resolution, which the
    # paper presets take (`DEVKIT_LANE_THICKNESS_PX`); no override, so the IoU is the preset's
    ours = Rasterizer(get_raster_config(preset, draw_agents=False), adapter.load_map)
    assert ours.config.lane_thickness_px == DEVKIT_LANE_THICKNESS_PX == 5
    to_the_edge = Rasterizer(get_raster_config(preset, draw_agents=False, lane_radius_m=None), adapter.load_map)
    polygon_agreement, walkway_agreement, lane_iou, edge_iou, hue_err = [], [], [], [], []
    for s in mine_samples:
        theirs = static.make_representation(s.agent_id, s.frame_id)
        mine = ours.render(s)
        assert mine.shape == theirs.shape
        lanes_t, lanes_o, lanes_e = _devkit_lane_mask(theirs), ours.map_labels(s) >= 8, to_the_edge.map_labels(s) >= 8
        walk_t = (theirs == COLOURS["walkway"]).all(-1)
        assert walk_t.sum() > 0.25 * (8 / ours.config.resolution_m) ** 2
        walkway_agreement.append((mine == COLOURS["walkway"]).all(-1)[walk_t].mean())
        away = ~(lanes_t | lanes_o)
        polygon_agreement.append((mine == theirs).all(-1)[away].mean())
        lane_iou.append((lanes_t & lanes_o).sum() / (lanes_t | lanes_o).sum())
        edge_iou.append((lanes_t & lanes_e).sum() / (lanes_t | lanes_e).sum())
        both = lanes_t & lanes_o
        dh = np.abs(_hue(mine)[both] - _hue(theirs)[both])
        hue_err.append(np.median(np.minimum(dh, 256 - dh)))
    print(
        f"{preset} ({ours.config.lane_thickness_px} px lanes): polygons {np.mean(polygon_agreement):.4f} (min {min(polygon_agreement):.4f}), walkways "
        f"{np.mean(walkway_agreement):.4f} (min {min(walkway_agreement):.4f}), lane IoU "
        f"{np.mean(lane_iou):.3f} (min {min(lane_iou):.3f}; to the edge {np.mean(edge_iou):.3f}), "
        f"median hue error {max(hue_err)} / 256"
    )
    assert min(polygon_agreement) >= 0.99 and min(walkway_agreement) >= 0.93  # the devkit rounds vertices to pixels
    assert max(hue_err) <= 4
    # measured: mean 0.937 (devkit) and 0.928 (paper extent), min 0.825 and 0.746
    assert min(lane_iou) >= 0.7 and np.mean(lane_iou) >= 0.9
    if preset == "paper":  # 80 m ahead: the devkit's lanes stop, and ours now with them (0.928 vs 0.784)
        assert np.mean(lane_iou) >= np.mean(edge_iou) + 0.1


@pytest.mark.parametrize("thickness", [2, 3, 5, 8])
def test_thin_lane_dilated_matches_a_thick_opencv_line(thickness):
    import cv2

    # lanes are drawn 1 px wide and dilated; the result must be close to the line cv2 draws
    # thick (its 2 px lines are the most jagged: IoU 0.77-0.90 by angle, 0.93-0.96 from 3 px)
    line = np.array([[-30.0, -10.0], [-5.0, 3.0], [25.0, 40.0]])
    r = rasterizer_for(MapGeometry(lane_centerlines=(line,)), "paper", lane_thickness_px=thickness, lane_radius_m=None)
    s = sample_at((0, 0), 0.3)
    ours = r.map_labels(s) >= 8
    thick = np.zeros((400, 400), np.uint8)
    pts = np.round(r.agent_to_pixel(s.to_agent(line)) * 16).astype(np.int32)
    cv2.polylines(thick, [pts], False, (1,), thickness=thickness, lineType=cv2.LINE_8, shift=4)
    iou = (ours & (thick > 0)).sum() / (ours | (thick > 0)).sum()
    assert iou >= (0.8 if thickness == 2 else 0.9)


def test_agents_as_the_devkit_chooses_them(embedded_root):
    # AgentBoxesWithFadedHistory takes its agents from get_past_for_sample, which walks back from
    # the present sample's annotations: an agent seen on a history frame but not at the present
    # is not drawn (the embedded nuScenes has 28 such over 112 samples). The nuScenes adapter
    # keeps the same agents; the rasterizer draws every frame the schema marks valid, so Argoverse
    # tracks that end before the present are drawn (test_neighbour_seen_only_in_history_is_drawn).
    from nuscenes.prediction.input_representation.agents import AgentBoxesWithFadedHistory

    from bench.datasets import open_dataset

    adapter = open_dataset("nuscenes", None, "mini_val")
    samples = list(adapter)[::5]
    agents = AgentBoxesWithFadedHistory(adapter.helper, seconds_of_history=1)
    ours = Rasterizer(get_raster_config("devkit"))
    ious = []
    for s in samples:
        past = adapter.helper.get_past_for_sample(s.frame_id, 1, in_agent_frame=False, just_xy=False)
        assert set(s.neighbour_ids) == set(past) - {s.agent_id}
        theirs = agents.make_representation(s.agent_id, s.frame_id).any(-1)
        mine = np.zeros((*theirs.shape, 3), np.uint8)
        ours.draw_agents(mine, s)
        ious.append((mine.any(-1) & theirs).sum() / (mine.any(-1) | theirs).sum())
    assert min(ious) >= 0.75 and np.mean(ious) >= 0.92  # measured 0.78 and 0.945 (every agent, every class)
