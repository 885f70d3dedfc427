"""Losses and label assignment against nuscenes-devkit and hand-computed cases."""

from __future__ import annotations

import random

import numpy as np
import torch

from methods.losses import (
    avoid_nearby_weights,
    closest_index,
    covernet_ce,
    mtp_best_mode,
    mtp_loss,
    multipath_loss,
    offroad_bce,
    set_distances,
    wce_weights,
    weighted_ce,
)


def case(b=16, k=64, t=12, seed=0):
    g = torch.Generator().manual_seed(seed)
    lattice = torch.cumsum(torch.randn(k, t, 2, generator=g), dim=1)
    gt = lattice[torch.randint(0, k, (b,), generator=g)] + 0.5 * torch.randn(b, t, 2, generator=g)
    logits = torch.randn(b, k, generator=g)
    return lattice, gt, logits


def test_covernet_ce_matches_devkit_constant_lattice_loss():
    from nuscenes.prediction.models.covernet import ConstantLatticeLoss

    lattice, gt, logits = case()
    ref = ConstantLatticeLoss(lattice.numpy())(logits, gt[:, None])
    assert torch.allclose(covernet_ce(logits, lattice, gt), ref, atol=1e-6)


def test_mtp_loss_matches_devkit():
    from nuscenes.prediction.models.mtp import MTPLoss

    g = torch.Generator().manual_seed(1)
    b, m, t = 12, 3, 12
    gt = torch.cumsum(torch.randn(b, t, 2, generator=g) + torch.tensor([0.0, 3.0]), 1)  # heading up, 36 m out
    modes = gt[:, None] * torch.tensor([1.0, 1.02, 0.9])[None, :, None, None] + 0.3 * torch.randn(
        b, m, t, 2, generator=g
    )
    logits = torch.randn(b, m, generator=g)
    flat = torch.cat([modes.reshape(b, -1), logits], 1)  # the devkit's output layout
    ref = MTPLoss(m, 1.0, 5.0)(flat, gt[:, None])
    ours, _, _ = mtp_loss(logits, modes, gt, angle_threshold_deg=5.0)
    cos = torch.nn.functional.cosine_similarity(modes[:, :, -1], gt[:, None, -1], dim=-1)
    assert bool((torch.rad2deg(torch.acos(cos.clamp(-1, 1))) <= 5.0).any(1).all()), "no random matching in this case"
    assert torch.allclose(ours, ref, atol=1e-5)
    # with no mode within 5 degrees the devkit draws a random mode; ours does too, from its generator
    far = torch.stack([-gt, -gt * 2], 1)
    picks = {int(mtp_best_mode(far, gt, 5.0, torch.Generator().manual_seed(s))[0]) for s in range(20)}
    assert picks == {0, 1}
    random.seed(0)


def test_wce_and_avoid_nearby_hand_computed():
    # one sample, three set members at max distances 0.5, 1.5 and 4 m (mean distances equal here)
    d = torch.tensor([[0.5, 1.5, 4.0]])
    w = wce_weights(d, d, variant="max", tau_m=2.0)
    assert torch.allclose(w, torch.tensor([[2 / (2 + 2 / 3), (2 / 3) / (2 + 2 / 3), 0.0]]))
    assert torch.allclose(wce_weights(d, d, variant="mean", tau_m=1000.0).sum(), torch.tensor(1.0))
    assert torch.equal(wce_weights(d, d, variant="max", tau_m=0.1), torch.tensor([[1.0, 0.0, 0.0]]))  # empty K_close
    zero = torch.tensor([[0.0, 3.0]])
    assert torch.allclose(
        wce_weights(zero, zero, variant="max", tau_m=5.0),
        torch.tensor([[1 / (1 + 0.01 / 3), (0.01 / 3) / (1 + 0.01 / 3)]]),
    )
    raw = avoid_nearby_weights(d, d, radius_m=2.0, normalize=False)
    assert torch.allclose(raw, torch.tensor([[1.0, 0.0, 1 / 3]]))
    assert torch.allclose(avoid_nearby_weights(d, d), torch.tensor([[0.75, 0.0, 0.25]]))
    logits = torch.tensor([[2.0, 0.0, -1.0]])
    onehot = torch.tensor([[1.0, 0.0, 0.0]])
    assert torch.allclose(weighted_ce(logits, onehot), torch.nn.functional.cross_entropy(logits, torch.tensor([0])))


def test_offroad_bce_sums_over_the_set():
    logits = torch.tensor([[0.0, 0.0], [2.0, -2.0]])
    r = torch.tensor([[1.0, 0.0], [1.0, 1.0]])
    per = torch.nn.functional.binary_cross_entropy_with_logits(logits, r, reduction="none")
    assert torch.allclose(offroad_bce(logits, r), per.sum(1).mean())
    assert torch.allclose(offroad_bce(logits, r, "mean"), per.mean())
    assert float(offroad_bce(torch.tensor([[20.0]]), torch.tensor([[1.0]]))) < 1e-6  # confident and right


def test_multipath_loss_hand_computed():
    anchors = torch.stack([torch.zeros(4, 2), torch.full((4, 2), 10.0)])
    gt = torch.full((1, 4, 2), 9.0)
    residuals = torch.zeros(1, 2, 4, 2)
    residuals[0, 1] = -1.0  # anchor 1 + residual hits the ground truth exactly
    logits = torch.tensor([[0.0, 0.0]])
    total, ce, reg = multipath_loss(logits, residuals, anchors, gt)
    assert int(closest_index(anchors, gt)[0]) == 1
    assert torch.isclose(ce, torch.log(torch.tensor(2.0))) and float(reg) == 0.0 and torch.isclose(total, ce)


def test_set_distances_shapes_and_values():
    lattice, gt, _ = case(b=3, k=5, t=4)
    mean, mx = set_distances(lattice, gt)
    brute = torch.stack([torch.stack([(lattice[k] - gt[b]).norm(dim=-1) for k in range(5)]) for b in range(3)])
    assert torch.allclose(mean, brute.mean(-1)) and torch.allclose(mx, brute.amax(-1))
    assert np.array_equal(closest_index(lattice, gt).numpy(), brute.mean(-1).argmin(1).numpy())


def test_pruned_closest_index_equals_brute_force():
    for seed in range(5):
        lattice, gt, _ = case(b=40, k=500, t=12, seed=seed)
        gt[:5] = lattice[:5]  # exact members: distance 0
        gt[5] = 0.5 * (lattice[7] + lattice[8])  # a near tie
        brute = set_distances(lattice, gt)[0].argmin(1)
        assert torch.equal(closest_index(lattice, gt), brute)
    far = torch.full((3, 12, 2), 500.0)  # far from everything: bounds are loose, the fallback decides
    assert torch.equal(closest_index(lattice, far), set_distances(lattice, far)[0].argmin(1))
