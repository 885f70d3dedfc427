import numpy as np
import pytest
from numpy.testing import assert_allclose

from bench.core.geometry import (
    agent_to_global,
    global_to_agent,
    quaternion_yaw,
    wrap_angle,
    yaw_to_quaternion,
)
from tests.factories import make_sample


def test_point_ahead_maps_to_plus_y():
    origin, yaw = np.array([10.0, -5.0]), 0.3
    ahead = origin + 10 * np.array([np.cos(yaw), np.sin(yaw)])
    right = origin + 2 * np.array([np.sin(yaw), -np.cos(yaw)])
    assert_allclose(global_to_agent(ahead, origin, yaw), [0, 10], atol=1e-12)
    assert_allclose(global_to_agent(right, origin, yaw), [2, 0], atol=1e-12)


def test_frames_round_trip():
    rng = np.random.default_rng(1)
    pts = rng.normal(size=(7, 5, 2)) * 50
    assert_allclose(agent_to_global(global_to_agent(pts, np.array([3.0, 4.0]), 2.0), np.array([3.0, 4.0]), 2.0), pts)


def test_quaternion_yaw_round_trip():
    yaws = np.linspace(-3.1, 3.1, 13)
    assert_allclose(quaternion_yaw(yaw_to_quaternion(yaws)), yaws, atol=1e-12)
    assert_allclose(wrap_angle(np.array([3 * np.pi, -3 * np.pi / 2])), [-np.pi, np.pi / 2])


def test_sample_is_frozen_and_read_only():
    s = make_sample()
    with pytest.raises(ValueError, match="read-only"):
        s.history_xy[0, 0] = 5.0
    assert s.key == "a_f"
    assert_allclose(s.to_agent(s.present_xy), [0, 0])


def test_sample_rejects_bad_shapes():
    with pytest.raises(ValueError, match=r"history_heading: expected shape \(2,\)"):
        make_sample(history_heading=[0.0])
    with pytest.raises(ValueError, match="present frame"):
        make_sample(history_valid=[True, False])
