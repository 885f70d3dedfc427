"""The contract every registered method (baselines included) honours."""

from __future__ import annotations

import abc
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import ClassVar, Self

import numpy as np

from bench.core.protocols import Protocol
from bench.core.schema import Sample
from bench.core.typing import NDArrayFloat


@dataclass(frozen=True)
class PredictionBatch:
    """Predictions for B samples.

    Attributes:
        trajectories: (B, K, T, 2) global-frame positions, metres, for the T future frames.
        probabilities: (B, K) mode probabilities; each row sums to 1.
        diagnostics: named (B,) per-sample values the method reports about itself
            (MultiPath: `residual_l1`, `residual_linf`, metres; none for the baselines); the
            scorer (`bench.core.scoring.Scorer`) averages each over the split beside the metrics.
    """

    trajectories: NDArrayFloat
    probabilities: NDArrayFloat
    diagnostics: Mapping[str, NDArrayFloat] = field(default_factory=dict)

    def __post_init__(self) -> None:
        t, p = np.asarray(self.trajectories), np.asarray(self.probabilities)
        if t.ndim != 4 or t.shape[-1] != 2 or p.shape != t.shape[:2]:
            raise ValueError(f"PredictionBatch: expected (B, K, T, 2) and (B, K), got {t.shape} and {p.shape}")
        for name, values in self.diagnostics.items():
            if np.shape(values) != t.shape[:1]:
                raise ValueError(
                    f"PredictionBatch: diagnostic {name!r} has shape {np.shape(values)}, expected ({t.shape[0]},)"
                )


class Method(abc.ABC):
    """A prediction method.

    `__init__` stores configuration only; `fit` learns from training samples and returns
    self; `predict` maps samples to a `PredictionBatch` without mutating them.
    """

    name: ClassVar[str]
    # An oracle chooses by the ground truth by definition (the physics oracle); every other
    # method must not read it (`bench.evaluation.checks.check_method`, check `no_future`).
    reads_ground_truth: ClassVar[bool] = False

    def __init__(self, protocol: Protocol, *, seed: int = 0) -> None:
        self.protocol = protocol
        self.seed = seed

    def fit(self, samples: Iterable[Sample]) -> Self:  # noqa: ARG002 - baselines learn nothing
        """Learn from training samples (baselines: nothing)."""
        return self

    @abc.abstractmethod
    def predict(self, samples: Sequence[Sample]) -> PredictionBatch:
        """Predict the protocol's future frames for each sample."""
