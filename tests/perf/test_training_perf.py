"""Training-step throughput: the CPU config (small CNN, 200 x 200 `cpu` raster, batch 32,
CoverNet over a 2206-member set) and, for reference, the paper config (ResNet-50, 400 x 400,
hidden 4096) on this CPU at a small batch. Random inputs of the right shapes; the numbers in
the README come from `pytest tests/perf --benchmark-enable`."""

from __future__ import annotations

import pytest
import torch

from tests.perf.helpers import benchmarks_disabled


def make_step(backbone: str, hidden: int, size: int, batch: int, k: int = 2206):
    from methods.config import make_config
    from methods.covernet import CoverNetHead
    from methods.trunk import Trunk, TrunkConfig

    g = torch.Generator().manual_seed(0)
    lattice = torch.cumsum(torch.randn(k, 12, 2, generator=g), 1)
    head = CoverNetHead(make_config("covernet", offroad_lambda=1.0), lattice, 12)
    trunk = Trunk(TrunkConfig(backbone=backbone, hidden=hidden), head.output_dim)
    opt = torch.optim.SGD(trunk.parameters(), lr=1e-3, momentum=0.9)
    data = {
        "image": torch.randn(batch, 3, size, size, generator=g),
        "state": torch.randn(batch, 3, generator=g),
        "future": lattice[torch.randint(0, k, (batch,), generator=g)],
        "onroad": (torch.rand(batch, k, generator=g) > 0.3).float(),
    }

    def step():
        loss, _ = head.loss(trunk(data["image"], data["state"]), data)
        opt.zero_grad()
        loss.backward()
        opt.step()

    return step


@pytest.mark.benchmark(group="train-step")
def test_cpu_config_step(benchmark):
    step = make_step("small_cnn", 256, 200, 32)
    benchmark.pedantic(step, rounds=5, iterations=1, warmup_rounds=1)
    benchmark.extra_info["batch"] = 32


@pytest.mark.benchmark(group="train-step")
def test_paper_config_step_cpu(benchmark, request):
    if benchmarks_disabled(request.config):
        pytest.skip("ResNet-50 at 400 x 400 is only timed with --benchmark-enable")
    step = make_step("resnet50", 4096, 400, 4)
    benchmark.pedantic(step, rounds=2, iterations=1, warmup_rounds=1)
    benchmark.extra_info["batch"] = 4
