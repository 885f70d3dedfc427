"""`bench.core.bootstrap`: the paired bootstrap on cases whose answer is known by hand."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from bench.core import bootstrap
from bench.core.bootstrap import (
    PairedBootstrap,
    bootstrap_p_value,
    paired_difference,
    percentile_interval,
    row_mean,
)


def _errors(n: int, seed: int = 1) -> np.ndarray:
    return np.random.default_rng(seed).gamma(2.0, 0.7, size=n)


def test_constant_errors_give_a_zero_width_interval():
    boot = PairedBootstrap(50, resamples=200)
    for value in (1.5, 0.8648):  # 1.5 sums exactly in binary; 0.8648 to within rounding
        interval = percentile_interval(boot.replicates(np.full(50, value)))
        assert_allclose([interval.low, interval.high], [value, value], rtol=0, atol=1e-12)


def test_replicates_are_the_means_of_the_stated_redraws():
    """The redraws are `default_rng([seed, 0]).integers(0, N, (R, N))`, one row per replicate."""
    x = _errors(7)
    reps = PairedBootstrap(7, resamples=30, seed=3).replicates(x)
    idx = np.random.default_rng([3, 0]).integers(0, 7, size=(30, 7), dtype=np.int64)
    assert_allclose(reps, x[idx].mean(axis=1), rtol=0, atol=1e-14)


def test_identical_rows_are_tied_with_p_one():
    x = _errors(100)
    boot = PairedBootstrap(100)
    a, b = boot.replicates_many([x, x.copy()])
    d = paired_difference(a, b, 0.0)
    assert (d.interval.low, d.interval.high) == (0.0, 0.0) and d.p_value == 1.0 and d.tied


def test_a_clearly_better_row_is_not_tied_and_p_is_small():
    x = _errors(100)
    better = x - 0.3 - 0.05 * _errors(100, seed=2)  # better on every sample
    boot = PairedBootstrap(100)
    a, b = boot.replicates_many([better, x])
    d = paired_difference(a, b, float(better.mean() - x.mean()))
    assert not d.tied and d.interval.high < 0
    assert d.p_value == pytest.approx(2 / 1001)  # no replicate at or above 0: the smallest p of 1,000 redraws


def test_pairing_removes_the_spread_both_rows_share():
    """Two rows with a small constant gap on very spread samples: unpaired intervals overlap,
    the paired difference does not contain 0."""
    x = _errors(60) * 10
    boot = PairedBootstrap(60)
    a, b = boot.replicates_many([x, x + 0.1])
    ia, ib = percentile_interval(a), percentile_interval(b)
    assert ia.high > ib.low  # the rows' own intervals overlap
    d = paired_difference(a, b, -0.1)
    assert not d.tied and d.interval.low == pytest.approx(-0.1) and d.interval.high == pytest.approx(-0.1)


def test_the_seed_determines_the_output():
    x = _errors(40)
    same = [PairedBootstrap(40, resamples=100, seed=7).replicates(x) for _ in range(2)]
    assert_array_equal(same[0], same[1])
    other = PairedBootstrap(40, resamples=100, seed=8).replicates(x)
    assert not np.array_equal(same[0], other)


def test_chunking_does_not_change_the_replicates(monkeypatch):
    x = _errors(30)
    whole = PairedBootstrap(30, resamples=50).replicates(x)
    monkeypatch.setattr(bootstrap, "_CHUNK_INDICES", 30 * 7)  # 7 replicates per chunk
    chunked = PairedBootstrap(30, resamples=50).replicates(x)
    assert_allclose(chunked, whole, rtol=0, atol=1e-15)


def test_percentile_interval_and_p_value_by_hand():
    interval = percentile_interval(np.arange(101, dtype=float))  # the q-th percentile of 0..100 is q
    assert (interval.low, interval.high) == pytest.approx((2.5, 97.5))
    d = np.array([-1.0] * 3 + [1.0] * 7)  # 3 replicates at or below 0, 7 at or above
    assert bootstrap_p_value(d) == pytest.approx(2 * (1 + 3) / 11)
    assert bootstrap_p_value(np.zeros(10)) == 1.0


def test_seeds_add_their_spread_and_equal_seeds_add_none():
    x = _errors(80)
    boot = PairedBootstrap(80)
    one = boot.replicates(x)
    assert_allclose(boot.replicates(np.stack([x, x, x])), one, rtol=0, atol=1e-14)
    spread = boot.replicates(np.stack([x - 0.5, x, x + 0.5]))  # three seeds 0.5 m apart
    narrow, wide = percentile_interval(one), percentile_interval(spread)
    assert wide.high - wide.low > narrow.high - narrow.low + 0.3
    assert row_mean(np.stack([x - 0.5, x, x + 0.5])) == pytest.approx(float(x.mean()))


def test_rows_of_other_lengths_are_refused():
    with pytest.raises(ValueError, match=r"\(S, 5\)"):
        PairedBootstrap(5).replicates(np.zeros(4))
    with pytest.raises(ValueError, match="finite"):
        PairedBootstrap(2).replicates(np.array([0.0, np.nan]))
