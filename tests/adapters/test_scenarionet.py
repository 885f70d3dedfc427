"""ScenarioNet's nuScenes pickles: the drivable area from the `boundary_*` rings (holes by
nesting), the ground-truth compliance guard, and why `--prediction-scenes` scores 356 samples
where the challenge lists 307 (docs/scenarionet.md)."""

from __future__ import annotations

import collections
import json
import pickle
import shutil

import numpy as np
import pytest

from adapters.scenarionet import nest_rings
from bench.cli.main import main
from bench.core.drivable import polygon_contains, rasterize_drivable
from bench.core.safe_pickle import safe_load_pickle
from bench.core.schema import MapGeometry
from bench.datasets import open_dataset


def square(lo: float, hi: float) -> np.ndarray:
    """A closed counter-clockwise square ring, as the converter writes rings."""
    return np.array([[lo, lo], [hi, lo], [hi, hi], [lo, hi], [lo, lo]], dtype=np.float64)


def test_nested_rings_fill_even_odd_by_depth():
    """A ring with a hole with an island, and a second road apart: the island is drivable,
    the hole is not, whatever order the rings come in."""
    outer, hole, island, apart = square(0, 10), square(2, 8), square(4, 6), square(20, 24)
    shells, holes = nest_rings([island, apart, hole, outer])
    assert len(shells) == 3 and [len(h) for h in holes] == [1, 0, 0]
    np.testing.assert_array_equal(shells[0], outer[:-1])  # the outermost first, rings not closed
    np.testing.assert_array_equal(holes[0][0], hole[:-1])
    assert {tuple(map(tuple, s[:1])) for s in shells[1:]} == {((20.0, 20.0),), ((4.0, 4.0),)}
    geometry = MapGeometry(drivable_areas=shells, drivable_holes=holes)
    points = np.array([[1.0, 1.0], [3.0, 3.0], [5.0, 5.0], [9.0, 5.0], [22.0, 22.0], [15.0, 15.0]])
    expected = [True, False, True, True, True, False]
    assert polygon_contains(geometry, points).tolist() == expected
    assert rasterize_drivable(geometry).contains(points).tolist() == expected


def test_zero_area_ring_is_dropped():
    shells, holes = nest_rings([square(0, 10), np.array([[3.0, 3.0], [4.0, 4.0], [3.0, 3.0]])])
    assert len(shells) == 1 and holes == ((),)


MINI = ("scenarionet", "nuscenes-mini")


@pytest.mark.realdata
def test_ground_truth_compliance_on_the_shared_scenes(shared_data):
    """Filled boundary rings put 0.91 of the real futures on the drivable area (lane polygons
    alone: 0.19, every intersection missing)."""
    summary = open_dataset("scenarionet", shared_data.joinpath(*MINI)).summary()
    assert summary.samples == 359
    assert summary.gt_drivable_compliance is not None and summary.gt_drivable_compliance >= 0.9


def _copy_scene(shared_data, tmp_path, strip_boundaries: bool):
    """One shared scene (0103) in a folder of its own, its drivable-area rings removed when asked
    (written with the standard pickler: numpy arrays and builtins only)."""
    src = shared_data.joinpath(*MINI, "sd_nuscenes_v1.0-mini_scene-0103.pkl")
    root = tmp_path / ("stripped" if strip_boundaries else "intact")
    root.mkdir()
    if not strip_boundaries:
        shutil.copy(src, root)
        return root
    data = safe_load_pickle(src, dataset="scenarionet")
    data["map_features"] = {k: v for k, v in data["map_features"].items() if not k.startswith("boundary_")}
    with (root / src.name).open("wb") as fh:
        pickle.dump(data, fh)
    return root


@pytest.mark.realdata
@pytest.mark.parametrize("strip", [False, True], ids=["boundary-rings", "lane-polygons-only"])
def test_eval_and_summary_report_and_warn(shared_data, tmp_path, capsys, monkeypatch, strip):
    """`eval --json` and `data summary --json` carry `gt_drivable_compliance`; below 0.8 both
    say so in one line on stderr (the lane-polygon mask of scene-0103 holds 0.27 of its futures)."""
    monkeypatch.setenv("TRAJSET_BENCH_SAMPLE_CACHE", "0")
    root = _copy_scene(shared_data, tmp_path, strip)
    base = ["--dataset", "scenarionet", "--dataroot", str(root), "--json"]
    assert main(["eval", *base, "--method", "cv"]) == 0
    out, err = capsys.readouterr()
    evaluated = json.loads(out)["gt_drivable_compliance"]
    assert main(["data", "summary", *base]) == 0
    out, err_summary = capsys.readouterr()
    assert json.loads(out)["gt_drivable_compliance"] == pytest.approx(evaluated)
    if strip:
        assert evaluated < 0.8
        for text in (err, err_summary):
            lines = [line for line in text.splitlines() if "warning" in line]
            assert len(lines) == 1 and "ground-truth futures" in lines[0] and "scenarionet/all" in lines[0]
    else:
        assert evaluated == pytest.approx(1.0)
        assert "warning" not in err + err_summary


@pytest.mark.realdata
def test_challenge_instances_356_vs_307(shared_data):
    """The split file lists 307 instance-samples for the five shared scenes (no duplicate, each
    scene in one challenge split); the pickles carry no sample token, so every listed instance
    is predicted at each keyframe where the protocol's window fits (1 s history, 6 s future,
    moving): 356. Per instance that is 50 samples more on 13 instances and 1 fewer on one (listed
    at a keyframe with only 0.5 s of history)."""
    from nuscenes.utils.splits import create_splits_scenes

    split_path = shared_data / "nuscenes" / "prediction_scenes.json"
    listed = json.loads(split_path.read_text())
    scenes = ("scene-0061", "scene-0103", "scene-0553", "scene-0655", "scene-0757")
    tokens = [t for s in scenes for t in listed[s]]
    assert len(tokens) == len(set(tokens)) == 307
    splits = create_splits_scenes()
    assert all(sum(s in splits[name] for name in ("train", "val")) == 1 for s in scenes)
    root = shared_data.joinpath(*MINI)
    for scene in scenes:  # no sample token of the file is anywhere in its scene's pickle
        raw = (root / f"sd_nuscenes_v1.0-mini_{scene}.pkl").read_bytes()
        assert not any(t.split("_")[1].encode() in raw for t in listed[scene])
    scored = collections.Counter(
        (s.scene_id, s.agent_id) for s in open_dataset("scenarionet", root, prediction_scenes=split_path)
    )
    wanted = collections.Counter((s, t.split("_")[0]) for s in scenes for t in listed[s])
    assert sum(scored.values()) == 356 and set(scored) == set(wanted)
    more = {k: scored[k] - wanted[k] for k in wanted if scored[k] > wanted[k]}
    fewer = {k: wanted[k] - scored[k] for k in wanted if scored[k] < wanted[k]}
    assert (len(more), sum(more.values())) == (13, 50)
    assert fewer == {("scene-0553", next(k for s, k in wanted if k.startswith("d2583621"))): 1}
