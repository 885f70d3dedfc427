"""Paired bootstrap intervals for metrics that are means of per-sample values (numpy only).

Every metric of the tables (minADE_k, minFDE_k, the miss indicator of MissRate_k, the
on-road indicator of DAC_k, the diagnostics) is the plain mean over a split of one value
per sample (`bench.core.scoring.Scorer`), and a row computed at several training seeds reports
the mean over seeds of those means (`bench.paper.tables.seed_means`). So a row is an (S, N)
array: S seeds, N samples in one fixed order (sorted by sample id), and its metric is
`values.mean(axis=1).mean()`.

The bootstrap (Efron and Tibshirani, *An Introduction to the Bootstrap*, 1993) redraws the
N samples with replacement R times. The redrawn indices are drawn once per block, (R, N),
and reused for every row, metric and seed of the block, so two rows' replicates are paired:
their difference is the bootstrap of the per-sample differences, and the sample-to-sample
variation that both rows share cancels. With S > 1 seeds the seeds are redrawn too, (R, S),
and the same sample indices serve every seed (seeds x samples is a crossed design: every
seed is scored on the same samples; Owen, "The pigeonhole bootstrap", Ann. Appl. Stat.
2007), so a replicate is the mean over redrawn seeds of the mean over redrawn samples and
the interval carries both spreads. Rows with the same seed count share the seed indices
(seed j of one row beside seed j of another, as the run store trains them from the same
seed).

Intervals are percentile intervals (numpy's linear interpolation) of the replicates at
`CONFIDENCE`. The p-value of a difference is the two-sided percentile-bootstrap p-value,
`min(1, 2 min(1 + #{d* <= 0}, 1 + #{d* >= 0}) / (R + 1))` over the R replicate differences
d* (Davison and Hinkley, *Bootstrap Methods and their Application*, 1997, section 4.4: the
smallest level at which the percentile interval excludes 0, with the +1 so that a finite
bootstrap never reports p = 0). A difference is tied when its interval contains 0.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Final

import numpy as np

from bench.core.typing import NDArrayFloat, NDArrayInt

DEFAULT_RESAMPLES: Final = 1000  # issue 18, section 3: 1,000 resamples by default
DEFAULT_SEED: Final = 0
CONFIDENCE: Final = 0.95  # issue 18, section 3: 95% intervals
# Redraws are generated and applied in chunks of at most this many indices, so a
# 40,000-sample split needs tens of megabytes, not R x N at once (the chunks consume the
# generator's stream in order, so the result does not depend on the chunk size).
_CHUNK_INDICES: Final = 4_000_000


@dataclass(frozen=True)
class Interval:
    """A bootstrap percentile interval of a mean (the metric's unit: metres or a fraction).

    Attributes:
        low: the lower end, the (1 - confidence) / 2 quantile of the replicates.
        high: the upper end, the (1 + confidence) / 2 quantile.
    """

    low: float
    high: float

    def contains(self, value: float) -> bool:
        """Whether `value` lies in [low, high]."""
        return self.low <= value <= self.high


@dataclass(frozen=True)
class Difference:
    """The paired bootstrap of a difference of two rows' metrics (a - b).

    Attributes:
        estimate: the observed difference of the two rows' means.
        interval: its percentile interval.
        p_value: the two-sided bootstrap p-value of "no difference" (module docstring).
    """

    estimate: float
    interval: Interval
    p_value: float

    @property
    def tied(self) -> bool:
        """Whether the interval contains 0: the data cannot tell the two rows apart."""
        return self.interval.contains(0.0)


def _as_seeds_by_samples(values: NDArrayFloat, n: int) -> NDArrayFloat:
    """`values` as an (S, N) float64 array; (N,) is one seed."""
    a = np.asarray(values, dtype=np.float64)
    if a.ndim == 1:
        a = a[None]
    if a.ndim != 2 or a.shape[1] != n or a.shape[0] < 1:
        raise ValueError(f"expected per-sample values (S, {n}) or ({n},), got {a.shape}")
    if not np.isfinite(a).all():
        raise ValueError("per-sample values must be finite")
    return a


class PairedBootstrap:
    """Replicate means of rows over one block's N samples, all from the same redraws.

    Args:
        samples: N, the number of samples every row of the block is scored on.
        resamples: R, the number of bootstrap replicates.
        seed: seeds the `np.random.Generator` of the redraws: the same (seed, N, R) give
            the same replicates, for any rows.
    """

    def __init__(self, samples: int, *, resamples: int = DEFAULT_RESAMPLES, seed: int = DEFAULT_SEED) -> None:
        if samples < 1:
            raise ValueError(f"a bootstrap needs at least one sample, got {samples}")
        if resamples < 1:
            raise ValueError(f"resamples must be >= 1, got {resamples}")
        self.samples = samples
        self.resamples = resamples
        self.seed = seed
        self._counts: list[NDArrayFloat] | None = None
        self._seed_indices: dict[int, NDArrayInt] = {}

    def _sample_counts(self) -> list[NDArrayFloat]:
        """(R, N) in chunks of rows: how often each sample is drawn in each replicate."""
        if self._counts is None:
            rng = np.random.default_rng([self.seed, 0])
            n = self.samples
            step = max(1, _CHUNK_INDICES // n)
            chunks = []
            for start in range(0, self.resamples, step):
                rows = min(step, self.resamples - start)
                idx = rng.integers(0, n, size=(rows, n), dtype=np.int64)
                flat = (idx + (np.arange(rows, dtype=np.int64) * n)[:, None]).ravel()
                chunks.append(np.bincount(flat, minlength=rows * n).reshape(rows, n).astype(np.float64))
            self._counts = chunks
        return self._counts

    def _seeds(self, count: int) -> NDArrayInt:
        """(R, S) redrawn seed indices, shared by every row with S seeds."""
        if count not in self._seed_indices:
            rng = np.random.default_rng([self.seed, 1, count])
            self._seed_indices[count] = rng.integers(0, count, size=(self.resamples, count), dtype=np.int64)
        return self._seed_indices[count]

    def replicates(self, values: NDArrayFloat) -> NDArrayFloat:
        """(R,) replicate means of one row's (S, N) (or (N,)) per-sample values: the mean
        over redrawn seeds of the mean over redrawn samples."""
        return self.replicates_many([values])[0]

    def replicates_many(self, rows: Sequence[NDArrayFloat]) -> list[NDArrayFloat]:
        """(R,) replicate means of each row, from one matrix product per chunk of redraws."""
        arrays = [_as_seeds_by_samples(v, self.samples) for v in rows]
        if not arrays:
            return []
        stacked = np.concatenate(arrays).T  # (N, sum of S)
        per_seed = np.concatenate([c @ stacked for c in self._sample_counts()]) / self.samples  # (R, sum S)
        out = []
        start = 0
        for a in arrays:
            s = a.shape[0]
            block = per_seed[:, start : start + s]
            start += s
            if s == 1:
                out.append(block[:, 0].copy())
            else:
                chosen = np.take_along_axis(block, self._seeds(s), axis=1)
                out.append(chosen.mean(axis=1))
        return out


def percentile_interval(replicates: NDArrayFloat, confidence: float = CONFIDENCE) -> Interval:
    """The percentile interval of (R,) bootstrap replicates at `confidence`."""
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence}")
    tail = (1.0 - confidence) / 2.0 * 100.0
    low, high = np.percentile(np.asarray(replicates, dtype=np.float64), [tail, 100.0 - tail])
    return Interval(float(low), float(high))


def bootstrap_p_value(differences: NDArrayFloat) -> float:
    """The two-sided percentile-bootstrap p-value of a zero difference from (R,) replicate
    differences (module docstring)."""
    d = np.asarray(differences, dtype=np.float64)
    below, above = int((d <= 0.0).sum()), int((d >= 0.0).sum())
    return min(1.0, 2.0 * (1 + min(below, above)) / (d.size + 1))


def paired_difference(a: NDArrayFloat, b: NDArrayFloat, estimate: float, confidence: float = CONFIDENCE) -> Difference:
    """The bootstrap of a - b from two rows' (R,) replicates drawn by one `PairedBootstrap`
    (`estimate`: the observed difference of their metrics)."""
    d = np.asarray(a, dtype=np.float64) - np.asarray(b, dtype=np.float64)
    return Difference(estimate, percentile_interval(d, confidence), bootstrap_p_value(d))


def row_mean(values: NDArrayFloat) -> float:
    """A row's metric from its (S, N) (or (N,)) per-sample values, as the tables form it: the
    mean over seeds of each seed's mean over samples."""
    a = np.asarray(values, dtype=np.float64)
    if a.ndim == 1:
        return float(a.mean())
    return float(np.array([float(s.mean()) for s in a]).mean())
