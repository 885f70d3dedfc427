"""Headings from positions: the per-track rule, and its batched form, which every Argoverse
1.1 sample now uses and which must give the very same floats."""

from __future__ import annotations

import numpy as np
import pytest

from bench.core.kinematics import headings_from_positions, headings_from_positions_batch


def test_the_rule_prefers_the_stride_then_the_longest_earlier_one_then_the_previous_heading():
    xy = np.array([[0.0, 0.0], [0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [1.0, 1.0]])
    valid = np.ones(5, dtype=bool)
    got = headings_from_positions(xy, valid, stride_steps=2, min_displacement_m=0.5)
    # frame 0 and 1: no earlier frame far enough -> 0; frame 2: stride 2 from (0, 0) -> 0 rad;
    # frame 3: stride 2 from (0, 0) -> 45 degrees; frame 4: stride 2 from (1, 0) -> 90 degrees
    assert np.allclose(got, [0.0, 0.0, 0.0, np.pi / 4, np.pi / 2])
    parked = headings_from_positions(np.zeros((4, 2)), np.ones(4, dtype=bool), 2)
    assert np.array_equal(parked, np.zeros(4))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_batched_form_gives_the_same_floats_as_the_rule(seed):
    rng = np.random.default_rng(seed)
    for _ in range(200):
        n, h, stride = int(rng.integers(0, 8)), int(rng.integers(1, 25)), int(rng.integers(1, 8))
        xy = np.cumsum(rng.normal(scale=rng.choice([0.01, 0.3, 2.0]), size=(n, h, 2)), axis=1)
        if n and rng.random() < 0.3:
            xy[rng.integers(0, n)] = xy[0, 0]  # a parked track
        valid = rng.random((n, h)) > rng.choice([0.0, 0.3, 0.8])
        expected = np.array([headings_from_positions(x, v, stride) for x, v in zip(xy, valid, strict=True)])
        got = headings_from_positions_batch(xy, valid, stride)
        assert got.shape == (n, h)
        assert np.array_equal(got, expected.reshape(n, h))


@pytest.mark.parametrize("seed", [0, 1])
def test_the_batched_form_decides_like_the_rule_at_the_threshold(seed):
    """Pairs at or within a few ulp of min_displacement_m, where the squared distance cannot
    decide and the batched form must take the hypot as the rule does; also steps along the
    axes, where the squares are exact."""
    rng = np.random.default_rng(seed)
    h, n = 20, 40
    angle = rng.uniform(-np.pi, np.pi, size=(n, 1))
    step = 0.5 * (1.0 + rng.integers(-4, 5, size=(n, h)) * np.finfo(float).eps)
    step[: n // 4] = 0.5  # exact steps along +x
    angle[: n // 4] = 0.0
    xy = np.cumsum(np.stack([step * np.cos(angle), step * np.sin(angle)], axis=-1), axis=1)
    xy[n // 2 :: 3] = np.round(xy[n // 2 :: 3] / 0.25) * 0.25  # on a 0.25 m grid
    valid = rng.random((n, h)) > 0.2
    for stride in (1, 2, 5):
        expected = np.array([headings_from_positions(x, v, stride) for x, v in zip(xy, valid, strict=True)])
        assert np.array_equal(headings_from_positions_batch(xy, valid, stride), expected)


@pytest.mark.parametrize("min_displacement_m", [0.0, 1e-300, 1e-3, 7.0, 1e200])
def test_the_batched_form_follows_any_threshold(min_displacement_m):
    rng = np.random.default_rng(3)
    xy = np.cumsum(rng.normal(scale=rng.choice([1e-4, 1.0, 10.0], size=(30, 1, 1)), size=(30, 20, 2)), axis=1)
    valid = rng.random((30, 20)) > 0.3
    expected = np.array([headings_from_positions(x, v, 5, min_displacement_m) for x, v in zip(xy, valid, strict=True)])
    assert np.array_equal(headings_from_positions_batch(xy, valid, 5, min_displacement_m), expected)


def test_the_distance_test_on_squares_is_the_hypot_test():
    from bench.core.kinematics import _reaches

    rng = np.random.default_rng(4)
    m = 0.5
    angle = rng.uniform(-np.pi, np.pi, 20000)
    r = m * (1.0 + rng.integers(-50, 51, 20000) * np.finfo(float).eps)
    dx, dy = r * np.cos(angle), r * np.sin(angle)
    dx[:4], dy[:4] = [np.nan, np.inf, -np.inf, 1e300], [1.0, np.nan, 0.0, 1e300]
    dx[4:8], dy[4:8] = [0.5, 0.3, 0.0, 1e-320], [0.0, 0.4, -0.5, 0.0]
    assert np.array_equal(_reaches(dx, dy, m), np.hypot(dx, dy) >= m)
    assert np.array_equal(_reaches(dx, dy, 1e-200), np.hypot(dx, dy) >= 1e-200)


def _state_by_definition(xy, heading, valid, hz, stride):
    """finite_difference_state's formulas on numpy scalars, as first written (SPEC 2.4)."""
    from bench.core.geometry import wrap_angle

    dt, t = stride / hz, xy.shape[0] - 1

    def speed(i):
        j = i - stride
        return np.nan if j < 0 or not (valid[i] and valid[j]) else float(np.hypot(*(xy[i] - xy[j]))) / dt

    v_now, v_prev = speed(t), speed(t - stride)
    j = t - stride
    yaw = float(wrap_angle(heading[t] - heading[j])) / dt if j >= 0 and valid[t] and valid[j] else np.nan
    return tuple(0.0 if np.isnan(v) else float(v) for v in (v_now, (v_now - v_prev) / dt, yaw))


@pytest.mark.parametrize("seed", [0, 1])
def test_the_state_is_its_definition_to_the_bit(seed):
    from bench.core.kinematics import finite_difference_state

    rng = np.random.default_rng(seed)
    for _ in range(300):
        h, stride = int(rng.integers(1, 25)), int(rng.integers(1, 8))
        xy = np.cumsum(rng.normal(scale=2.0, size=(h, 2)), axis=0) + rng.uniform(-1e5, 1e5, size=2)
        heading = rng.uniform(-4.0, 4.0, size=h)
        valid = rng.random(h) > rng.choice([0.0, 0.3])
        got = finite_difference_state(xy, heading, valid, 10.0, stride)
        assert (got.speed_mps, got.accel_mps2, got.yaw_rate_radps) == _state_by_definition(
            xy, heading, valid, 10.0, stride
        )
