"""One contract check suite over every registered method (`bench.evaluation.checks.check_method`:
shapes, finite values, probabilities, determinism, no mutation, no ground-truth reads,
batch independence, the registry name, under both protocols), and over the learned heads
(shapes, probabilities, finite losses, seeds)."""

from __future__ import annotations

from itertools import islice

import numpy as np
import pytest
import torch

from bench.core.registry import LEARNED, METHODS, get_learned, get_method


@pytest.fixture(scope="module")
def samples(embedded_root):
    from bench.datasets import open_dataset

    adapter = open_dataset("nuscenes", None, "mini_val")
    return adapter.protocol, list(islice(adapter, 8))


@pytest.fixture(scope="module")
def options(embedded_root, tmp_path_factory):
    """Constructor options per registered method: a trained run needs its folder and maps."""
    from bench.datasets import open_dataset

    def make(name):
        if name != "run":
            return {}
        from bench.training.store import ensure_run
        from methods.config import make_config

        config = make_config(
            name="contract",
            method="covernet",
            dataset="nuscenes",
            raster="tiny",
            hidden=32,
            epochs=1,
            set_epsilon_m=4.0,
        )
        run = ensure_run(config, store=tmp_path_factory.mktemp("runs"))
        return {"run_dir": run, "map_loader": open_dataset("nuscenes", None, "mini_val").load_map}

    return make


@pytest.mark.parametrize("name", sorted(METHODS))
def test_method_contract(name, options):
    """Every registered method passes `bench.evaluation.checks.check_method` (every named check; a run
    under the protocol it was trained for, the baselines under both)."""
    from bench.evaluation.checks import CHECK_NAMES, check_method

    protocols = ("nuscenes",) if name == "run" else ("nuscenes", "argoverse1")
    results = check_method(get_method(name), options=options(name), protocols=protocols)
    assert all(r.passed for r in results) and len(results) == 1 + len(protocols) * (len(CHECK_NAMES) - 1)


@pytest.fixture(scope="module")
def feature_batch(embedded_root, tmp_path_factory):
    from bench.datasets import open_dataset
    from bench.inputs.feature_cache import build_feature_cache
    from bench.inputs.raster import Rasterizer, get_raster_config
    from bench.inputs.trajsets import build_trajectory_set
    from methods.data import CachedFeatures, model_batch

    adapter = open_dataset("argoverse1", None, "val")
    ts = build_trajectory_set(islice(adapter, 60), adapter.protocol, dataset="argoverse1", epsilon_m=3.0)
    folder = tmp_path_factory.mktemp("contract") / "f"
    build_feature_cache(
        islice(adapter, 6),
        folder,
        rasterizer=Rasterizer(get_raster_config("tiny"), adapter.load_map),
        drivable=adapter.drivable_raster,
        trajectory_set=ts,
        future_steps=30,
    )
    data = CachedFeatures(folder)
    batch = model_batch({k: torch.stack([data[i][k] for i in range(len(data))]) for k in data[0]})
    return ts, batch


@pytest.mark.parametrize("name", sorted(LEARNED))
def test_learned_contract(name, feature_batch):
    from dataclasses import replace

    import torch

    from bench.training import build_model
    from methods.config import make_config

    ts, batch = feature_batch
    extra = {"mtp_modes": 3} if name == "mtp" else {"offroad_lambda": 1.0}
    config = make_config(name, hidden=32, **extra)
    frozen = {k: v.clone() for k, v in batch.items()}

    def run(seed):
        head, trunk = build_model(replace(config, seed=seed), ts if get_learned(name).needs_set else None, 30)
        outputs = trunk(batch["image"], batch["state"])
        return head, outputs

    head, out_a = run(5)
    _, out_b = run(5)
    _, out_c = run(6)
    assert torch.equal(out_a, out_b) and not torch.equal(out_a, out_c)
    traj, probs = head.decode(out_a)
    assert traj.shape[0] == 6 and traj.shape[2:] == (30, 2) and probs.shape == traj.shape[:2]
    assert torch.allclose(probs.sum(1), torch.ones(6)) and torch.isfinite(traj).all()
    loss, parts = head.loss(out_a, batch, torch.Generator().manual_seed(0))
    loss.backward()
    assert torch.isfinite(loss) and all(np.isfinite(v) for v in parts.values())
    assert all(torch.equal(frozen[k], batch[k]) for k in batch)
