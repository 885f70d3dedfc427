"""Baselines against nuscenes-devkit's physics models on nuScenes-format data read through
PredictHelper (the embedded nuScenes dataroot)."""

import numpy as np
import pytest
from numpy.testing import assert_allclose

from adapters.nuscenes import NuScenesAdapter
from baselines.constant_velocity import ConstantVelocity
from baselines.physics_oracle import PhysicsOracle


@pytest.fixture(scope="module")
def nusc(embedded_root):
    adapter = NuScenesAdapter(embedded_root / "nuscenes", split="mini_train")
    return adapter, list(adapter)


def test_cv_and_devkit_rule_oracle_equal_devkit(nusc):
    from nuscenes.prediction.models.physics import ConstantVelocityHeading
    from nuscenes.prediction.models.physics import PhysicsOracle as DevkitOracle

    adapter, samples = nusc
    cv = ConstantVelocity(adapter.protocol).predict(samples)
    oracle = PhysicsOracle(adapter.protocol, selection="frobenius").predict(samples)
    dk_cv = ConstantVelocityHeading(6, adapter.helper)
    dk_oracle = DevkitOracle(6, adapter.helper)
    for b, s in enumerate(samples):
        assert_allclose(cv.trajectories[b, 0], dk_cv(s.key).prediction[0], atol=1e-6)
        assert_allclose(oracle.trajectories[b, 0], dk_oracle(s.key).prediction[0], atol=1e-6)


def test_paper_rule_oracle_ade_never_worse(nusc):
    adapter, samples = nusc
    gt = np.stack([s.future_xy for s in samples])
    ade = {}
    for rule in ("ade", "frobenius"):
        pred = PhysicsOracle(adapter.protocol, selection=rule).predict(samples).trajectories[:, 0]
        ade[rule] = np.linalg.norm(pred - gt, axis=-1).mean(-1)
    assert (ade["ade"] <= ade["frobenius"] + 1e-12).all()
    assert (ade["ade"] < ade["frobenius"] - 1e-9).any()  # the rules do differ somewhere


def test_oracle_beats_cv(nusc):
    adapter, samples = nusc
    gt = np.stack([s.future_xy for s in samples])
    cv = ConstantVelocity(adapter.protocol).predict(samples).trajectories[:, 0]
    orc = PhysicsOracle(adapter.protocol).predict(samples).trajectories[:, 0]
    assert np.linalg.norm(orc - gt, axis=-1).mean() < np.linalg.norm(cv - gt, axis=-1).mean()
