"""Loss throughput beside nuscenes-devkit's per-sample loops, same batch, same run:
CoverNet (batch 32, |K| = 2206, the devkit's epsilon = 2 m set size) and MTP (batch 32,
16 modes). Run with `pytest tests/perf --benchmark-enable`; README quotes the ratios."""

from __future__ import annotations

import pytest
import torch

B, K, T, MODES = 32, 2206, 12, 16


@pytest.fixture(scope="module")
def lattice_case():
    g = torch.Generator().manual_seed(0)
    lattice = torch.cumsum(torch.randn(K, T, 2, generator=g), 1)
    gt = lattice[torch.randint(0, K, (B,), generator=g)] + 0.3 * torch.randn(B, T, 2, generator=g)
    return lattice, gt, torch.randn(B, K, generator=g, requires_grad=True)


@pytest.fixture(scope="module")
def mtp_case():
    g = torch.Generator().manual_seed(1)
    gt = torch.cumsum(torch.randn(B, T, 2, generator=g) + torch.tensor([0.0, 3.0]), 1)
    modes = (gt[:, None] + torch.randn(B, MODES, T, 2, generator=g)).requires_grad_(True)
    return modes, gt, torch.randn(B, MODES, generator=g, requires_grad=True)


@pytest.mark.benchmark(group="loss-covernet")
def test_covernet_ours(benchmark, lattice_case):
    from methods.losses import covernet_ce

    lattice, gt, logits = lattice_case
    assert benchmark(lambda: covernet_ce(logits, lattice, gt).backward()) is None


@pytest.mark.benchmark(group="loss-covernet")
def test_covernet_devkit(benchmark, lattice_case):
    from nuscenes.prediction.models.covernet import ConstantLatticeLoss

    lattice, gt, logits = lattice_case
    loss = ConstantLatticeLoss(lattice)
    assert benchmark(lambda: loss(logits, gt[:, None]).backward()) is None


@pytest.mark.benchmark(group="loss-mtp")
def test_mtp_ours(benchmark, mtp_case):
    from methods.losses import mtp_loss

    modes, gt, logits = mtp_case
    assert benchmark(lambda: mtp_loss(logits, modes, gt)[0].backward()) is None


@pytest.mark.benchmark(group="loss-mtp")
def test_mtp_devkit(benchmark, mtp_case):
    from nuscenes.prediction.models.mtp import MTPLoss

    modes, gt, logits = mtp_case
    loss = MTPLoss(MODES)
    flat = torch.cat([modes.reshape(B, -1), logits], 1)
    assert benchmark(lambda: loss(flat, gt[:, None]).backward(retain_graph=True)) is None
