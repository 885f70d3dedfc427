"""`bench.evaluation.checks.check_method`: every registered method passes every named check, and a
method broken in one way fails exactly the check that names that way."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pytest

from baselines.constant_velocity import ConstantVelocity
from bench.core.method import PredictionBatch
from bench.core.schema import Sample
from bench.evaluation.checks import MethodCheckError, check_method, check_samples


@pytest.fixture(scope="module")
def samples(embedded_root):
    return {p: check_samples(p) for p in ("nuscenes", "argoverse1")}


class _Broken(ConstantVelocity):
    """Constant velocity, then broken in one way (`fault`)."""

    name = "broken"
    fault = ""

    def predict(self, samples: Sequence[Sample]) -> PredictionBatch:
        out = super().predict(samples)
        traj, probs = out.trajectories.copy(), np.concatenate([out.probabilities, np.zeros_like(out.probabilities)], 1)
        traj = np.concatenate([traj, traj + 1.0], 1)
        if self.fault == "shapes":
            traj = traj[:, :, :-1]
            probs = probs[:, :]
        elif self.fault == "finite":
            traj[0, 0, 3, 1] = np.nan
        elif self.fault == "probabilities":
            probs = np.full_like(probs, 0.6)
        elif self.fault == "deterministic":
            traj = traj + np.random.default_rng().normal(size=traj.shape)
        elif self.fault == "no_future":
            traj[:, 1] = np.stack([s.future_xy for s in samples])
        elif self.fault == "batch_independent":
            traj = traj + len(samples)
        elif self.fault == "no_mutation":
            object.__setattr__(samples[0], "speed_mps", samples[0].speed_mps)
            arr = samples[0].history_xy
            if arr.flags.writeable:
                arr[0] += 1.0
            else:  # the schema freezes arrays; a method that thaws and writes one is caught too
                arr.setflags(write=True)
                arr[0] += 1.0
                arr.setflags(write=False)
        return PredictionBatch(traj, probs)


@pytest.mark.parametrize(
    "fault", ["shapes", "finite", "probabilities", "deterministic", "no_future", "batch_independent", "no_mutation"]
)
def test_a_broken_method_fails_the_check_named_for_its_fault(fault, embedded_root):
    broken = type(f"Broken_{fault}", (_Broken,), {"fault": fault})
    fresh = {"nuscenes": check_samples("nuscenes")}  # no_mutation writes into its samples
    with pytest.raises(MethodCheckError) as caught:
        check_method(broken, protocols=("nuscenes",), samples=fresh)
    assert caught.value.check == f"{fault}[nuscenes]", str(caught.value)
    results = check_method(broken, protocols=("nuscenes",), samples=fresh, raise_on_failure=False)
    assert f"{fault}[nuscenes]" in {r.check for r in results if not r.passed}


def test_a_name_the_registry_gives_to_another_class_fails_registry_name(samples):
    impostor = type("Impostor", (ConstantVelocity,), {"name": "physics_oracle"})
    with pytest.raises(MethodCheckError, match=r"registry_name failed: the registry resolves 'physics_oracle'"):
        check_method(impostor, samples=samples)
