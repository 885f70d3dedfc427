"""Sanity checks on measured numbers after training on the embedded dataset (Argoverse 1.1
format, 200 training / 100 validation samples, the `tiny` raster): the learned methods beat
constant velocity, the off-road loss raises the DAC of the top-ranked modes, and
MultiPath's residuals shrink as its anchor set grows. Nothing here is hard-coded: every
number is trained and measured in the test.

All three are `slow` (`tox -e nightly` runs them): CI checks the learned rows more tightly
through `tox -e table_main` (every learned cell of the main table, trained, against its golden's
seed spread), and `tox -e tables` checks the same two directions on the regenerated figure and table
(tests/paper/test_figures.py: `test_offroad_loss_raises_dac_on_the_regenerated_csv`, DAC over the
ranks rises with lambda, seeds 0 1 2; `test_residuals_shrink_on_the_regenerated_csv`, residual
l1 falls from 16 to 64 anchors and from eps 3 to eps 2, seeds 0 1 2)."""

from __future__ import annotations

import numpy as np
import pytest

SEEDS = (0, 1, 2)


@pytest.fixture(scope="module")
def trained(embedded_root, tmp_path_factory):
    """Lazily trained and evaluated runs, shared by the checks below."""
    from bench.training import evaluate_run, train_run
    from methods.config import make_config

    root = tmp_path_factory.mktemp("sanity")
    cache: dict[tuple, dict] = {}

    def get(**fields):
        key = tuple(sorted(fields.items()))
        if key not in cache:
            config = make_config(name="sanity", raster="tiny", **fields)
            run = root / f"run{len(cache)}"
            train_run(config, run, progress=False)
            cache[key] = evaluate_run(run).as_dict()
        return cache[key]

    return get


@pytest.fixture(scope="module")
def cv_minade5(embedded_root):
    from bench.datasets import open_dataset
    from bench.evaluation.harness import evaluate_method

    return evaluate_method(open_dataset("argoverse1", None, "val"), "cv", dac="off").metrics["minADE_5"]


@pytest.mark.slow
def test_covernet_and_multipath_beat_constant_velocity(trained, cv_minade5):
    covernet = trained(method="covernet", seed=0)
    multipath = trained(method="multipath", set_epsilon_m=None, set_size=16, seed=0)
    assert covernet["minADE_5"] < cv_minade5, (covernet["minADE_5"], cv_minade5)
    assert multipath["minADE_5"] < cv_minade5, (multipath["minADE_5"], cv_minade5)


@pytest.mark.slow
def test_offroad_loss_raises_dac_of_top_modes(trained):
    top = 3
    without = np.array([trained(method="covernet", seed=s)["DAC_by_rank"][:top] for s in SEEDS])
    with_loss = np.array([trained(method="covernet", offroad_lambda=1.0, seed=s)["DAC_by_rank"][:top] for s in SEEDS])
    assert with_loss.mean() > without.mean(), (with_loss.mean(), without.mean())
    assert (with_loss[:, 0] >= without[:, 0]).all()  # the most likely mode, seed by seed


@pytest.mark.slow
def test_multipath_residuals_shrink_as_anchors_grow(trained):
    sizes = (4, 16)
    runs = [trained(method="multipath", set_epsilon_m=None, set_size=k, seed=0) for k in sizes]
    runs.append(trained(method="multipath", set_epsilon_m=2.0, set_size=None, seed=0))  # the epsilon = 2 m cover
    assert [r["set_size"] for r in runs][:2] == list(sizes) and runs[2]["set_size"] > sizes[-1]
    l1 = [r["residual_l1"] for r in runs]
    assert l1 == sorted(l1, reverse=True) and l1[0] > l1[-1], l1
