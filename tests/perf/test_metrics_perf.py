"""Metric throughput beside nuscenes-devkit's per-sample metrics on the same inputs.

Run with `pytest tests/perf --benchmark-enable`; the two rows of group `metrics-nuscenes`
give the ratio quoted in the README, and group `metrics-paper-size` the same comparison at
the sizes of the paper's evaluation splits (nuScenes val, 9,041 samples at K = 10, T = 12;
Argoverse val, 39,472 samples at K = 6, T = 30). In the default (benchmark-disabled) run each
body executes once as a correctness check, the paper sizes on 50 samples.
"""

import numpy as np
import pytest

from bench.core.metrics import per_sample_displacement
from tests.perf.helpers import benchmarks_disabled

B, K, T = 2000, 10, 12
PAPER_SIZES = {"nuscenes-val": (9041, 10, 12), "argoverse-val": (39472, 6, 30)}


def make_case(b: int, k: int, t: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    gt = np.cumsum(rng.normal(size=(b, t, 2)), axis=1)
    pred = gt[:, None] + rng.normal(size=(b, k, t, 2))
    probs = rng.dirichlet(np.ones(k), size=b)
    return pred, probs, gt


@pytest.fixture(scope="module")
def case():
    return make_case(B, K, T)


def devkit_loop(pred, probs, gt):
    from nuscenes.eval.prediction import metrics as nm

    out = []
    for b in range(gt.shape[0]):
        stacked = nm.stack_ground_truth(gt[b], pred.shape[1])[None]
        out.append(
            (
                nm.min_ade_k(pred[b][None], stacked, probs[b][None])[0],
                nm.min_fde_k(pred[b][None], stacked, probs[b][None])[0],
                nm.miss_rate_top_k(pred[b][None], stacked, probs[b][None], 2.0)[0],
            )
        )
    return out


@pytest.mark.benchmark(group="metrics-nuscenes")
def test_ours(benchmark, case):
    out = benchmark(per_sample_displacement, *case, ks=(1, 5, 10), flavour="nuscenes_devkit")
    assert out["minADE_1"].shape == (B,)


@pytest.mark.benchmark(group="metrics-nuscenes")
def test_devkit_reference(benchmark, case):
    out = benchmark(devkit_loop, *case)
    assert len(out) == B


def paper_case(split: str, request: pytest.FixtureRequest):
    b, k, t = PAPER_SIZES[split]
    return make_case(50 if benchmarks_disabled(request.config) else b, k, t)


@pytest.mark.parametrize("split", PAPER_SIZES)
@pytest.mark.benchmark(group="metrics-paper-size")
def test_ours_at_paper_size(benchmark, request, split):
    pred, probs, gt = paper_case(split, request)
    ks = (1, 5, pred.shape[1])
    out = benchmark(per_sample_displacement, pred, probs, gt, ks=ks, flavour="nuscenes_devkit")
    assert out[f"minADE_{ks[-1]}"].shape == (gt.shape[0],)
    benchmark.extra_info["samples"] = gt.shape[0]


@pytest.mark.parametrize("split", PAPER_SIZES)
@pytest.mark.benchmark(group="metrics-paper-size")
def test_devkit_reference_at_paper_size(benchmark, request, split):
    pred, probs, gt = paper_case(split, request)
    out = benchmark.pedantic(devkit_loop, args=(pred, probs, gt), rounds=3, iterations=1)
    assert len(out) == gt.shape[0]
    benchmark.extra_info["samples"] = gt.shape[0]
