"""The metric flavours, hand-computed and against nuscenes-devkit and av2 on the same inputs."""

import numpy as np
import pytest
from numpy.testing import assert_allclose

from bench.drivable import DrivableRaster, densify
from bench.metrics import (
    dac_by_rank,
    displacement_metrics,
    drivable_area_compliance,
    per_sample_displacement,
)


def random_case(seed: int, b: int = 40, k: int = 12, t: int = 12):
    rng = np.random.default_rng(seed)
    gt = np.cumsum(rng.normal(size=(b, t, 2)), axis=1)
    pred = gt[:, None] + rng.normal(scale=rng.uniform(0.3, 3.0, size=(b, k, 1, 1)), size=(b, k, t, 2))
    probs = rng.dirichlet(np.ones(k), size=b)
    return pred, probs, gt


def test_hand_computed_paper_and_argoverse1():
    gt = np.zeros((1, 2, 2))
    # Mode A: errors 1 and 3 (ADE 2, FDE 3, max 3). Mode B: errors 2.5, 1.5 (ADE 2, FDE 1.5, max 2.5).
    # Mode C: errors 0, 2 exactly (ADE 1, FDE 2, max 2): a hit for the paper (> 2 misses), a miss for the devkit (>= 2).
    pred = np.array([[[[1, 0], [3, 0]], [[2.5, 0], [1.5, 0]], [[0, 0], [2, 0]]]], dtype=float)
    probs = np.array([[0.5, 0.3, 0.2]])
    paper = displacement_metrics(pred, probs, gt, ks=(1, 2, 3))
    assert paper["minADE_1"] == 2.0 and paper["minFDE_1"] == 3.0 and paper["MissRate_1_2"] == 1.0
    assert paper["minADE_3"] == 1.0 and paper["MissRate_3_2"] == 0.0
    devkit = displacement_metrics(pred, probs, gt, ks=(3,), flavour="nuscenes_devkit")
    assert devkit["MissRate_3_2"] == 1.0
    av1 = displacement_metrics(pred, probs, gt, ks=(2, 3), flavour="argoverse1")
    # Among the top 2 (A, B) the min-FDE mode is B: ADE 2, FDE 1.5 -> not a miss.
    assert av1["minADE_2"] == 2.0 and av1["minFDE_2"] == 1.5 and av1["MissRate_2_2"] == 0.0
    # Top 3: min FDE is still B (1.5 < 2), so minADE is B's 2.0, not the true minimum 1.0.
    assert av1["minADE_3"] == 2.0
    assert displacement_metrics(pred, probs, gt, ks=(3,), flavour="av2")["minADE_3"] == 1.0


def test_fewer_modes_than_k_uses_all_modes():
    pred, probs, gt = random_case(0, k=1)
    m = displacement_metrics(pred, np.ones((pred.shape[0], 1)), gt)
    assert m["minADE_1"] == m["minADE_5"] == m["minADE_10"]


def test_ties_rank_stably():
    gt = np.zeros((1, 1, 2))
    pred = np.array([[[[1.0, 0]], [[5.0, 0]]]])
    # Equal probabilities: the first mode ranks first.
    assert displacement_metrics(pred, np.array([[0.5, 0.5]]), gt, ks=(1,))["minADE_1"] == 1.0


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_against_nuscenes_devkit(seed):
    from nuscenes.eval.prediction import metrics as nm

    pred, probs, gt = random_case(seed)
    ours = per_sample_displacement(pred, probs, gt, ks=(1, 5, 10), flavour="nuscenes_devkit")
    for b in range(gt.shape[0]):
        stacked = nm.stack_ground_truth(gt[b], pred.shape[1])
        ade = nm.min_ade_k(pred[b][None], stacked[None], probs[b][None])[0]
        fde = nm.min_fde_k(pred[b][None], stacked[None], probs[b][None])[0]
        miss = nm.miss_rate_top_k(pred[b][None], stacked[None], probs[b][None], 2.0)[0]
        for k in (1, 5, 10):
            assert_allclose(ours[f"minADE_{k}"][b], ade[k - 1], atol=1e-6)
            assert_allclose(ours[f"minFDE_{k}"][b], fde[k - 1], atol=1e-6)
            assert_allclose(ours[f"MissRate_{k}_2"][b], miss[k - 1], atol=1e-6)


@pytest.mark.parametrize("seed", [0, 1])
def test_against_av2(seed):
    from av2.datasets.motion_forecasting.eval import metrics as am

    pred, probs, gt = random_case(seed, t=60, k=6)
    ours = per_sample_displacement(pred, probs, gt, ks=(1, 6), flavour="av2")
    for b in range(gt.shape[0]):
        order = np.argsort(-probs[b], kind="stable")
        for k in (1, 6):
            top = pred[b][order[:k]]
            ade, fde = am.compute_ade(top, gt[b]), am.compute_fde(top, gt[b])
            missed = am.compute_is_missed_prediction(top, gt[b], 2.0)
            assert_allclose(ours[f"minADE_{k}"][b], ade.min(), atol=1e-6)
            assert_allclose(ours[f"minFDE_{k}"][b], fde.min(), atol=1e-6)
            assert ours[f"MissRate_{k}_2"][b] == float(missed.all())


def test_dac_and_mask_lookup():
    mask = np.zeros((10, 10), np.uint8)
    mask[:, :5] = 1  # x in [0, 5) drivable
    raster = DrivableRaster(mask, np.eye(3))
    on = np.array([[1.0, 1.0], [4.0, 8.0]])
    off = np.array([[1.0, 1.0], [7.0, 8.0]])
    traj = np.stack([np.stack([on, off])])  # (1, 2, T, 2)
    offroad = ~raster.contains(traj).all(-1)
    assert offroad.tolist() == [[False, True]]
    assert drivable_area_compliance(offroad, np.array([[0.6, 0.4]]), k=1) == 1.0
    assert drivable_area_compliance(offroad, np.array([[0.6, 0.4]]), k=2) == 0.5
    assert_allclose(dac_by_rank(offroad, np.array([[0.4, 0.6]]), 2), [0.0, 1.0])
    assert not raster.contains(np.array([-1.0, 3.0]))  # outside the raster is off-road


def test_densify_bounds_spacing():
    traj = np.array([[[0.0, 0.0], [3.0, 0.0], [3.0, 4.0]]])
    dense = densify(traj, 0.5)
    assert np.hypot(*np.diff(dense[0], axis=0).T).max() <= 0.5 + 1e-12
    assert_allclose(dense[0, [0, -1]], traj[0, [0, -1]])
