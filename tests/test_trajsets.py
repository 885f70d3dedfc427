"""Greedy epsilon-covers (exact coverage, brute-force neighbours, monotone size), anchors,
set files, and nuscenes-devkit's published .pkl sets through the restricted unpickler."""

from __future__ import annotations

import json
import pickle

import numpy as np
import pytest
from numpy.testing import assert_allclose

from adapters.synthetic.futures import kinematic_futures
from bench.errors import DataFormatError, SetMismatchError, UnsafePickleError
from bench.protocols import ARGOVERSE1, NUSCENES_CHALLENGE
from bench.trajsets import (
    TrajectorySet,
    coverage,
    fixed_size_cover,
    greedy_cover,
    kmeans_anchors,
    load_trajectory_set,
    neighbour_pairs,
    save_trajectory_set,
    trajectory_distance,
)


@pytest.fixture(scope="module")
def futures():
    return kinematic_futures(1500, 30, 10.0, seed=3)


def brute_distances(x):
    return np.stack([trajectory_distance(x, x[i][None]) for i in range(x.shape[0])])


def test_neighbour_pairs_match_brute_force():
    x = kinematic_futures(300, 12, 2.0, seed=1)
    d = brute_distances(x)
    for eps in (0.5, 2.0, 5.0):
        src, dst = neighbour_pairs(x, eps)
        want = {(i, j) for i, j in zip(*np.nonzero(d <= eps), strict=True) if i != j}
        assert set(zip(src.tolist(), dst.tolist(), strict=True)) == want


@pytest.mark.parametrize("eps", [1.0, 2.0, 3.0])
def test_cover_is_exact_and_deterministic(futures, eps):
    idx = greedy_cover(futures, eps, seed=0)
    # every trajectory within eps of a member, by brute force over all members
    d = np.min(np.stack([trajectory_distance(futures, futures[k][None]) for k in idx]), axis=0)
    assert (d <= eps).all()
    assert coverage(futures[idx], futures, eps).all()
    assert np.array_equal(idx, greedy_cover(futures, eps, seed=0))
    # members do not cover each other: each was still uncovered when it was picked
    assert (brute_distances(futures[idx]) + np.eye(idx.size) * 1e9 > eps).all()


def test_size_monotone_in_epsilon(futures):
    sizes = [greedy_cover(futures, eps, seed=0).size for eps in (0.5, 1.0, 1.5, 2.0, 3.0, 5.0, 8.0)]
    assert sizes == sorted(sizes, reverse=True) and sizes[0] > sizes[-1]


def test_greedy_hand_computed():
    # five straight trajectories offset sideways by 0, 1, 2, 3 and 10 m: at eps 1 the best
    # first pick is the one at 1 m (covers 0, 1, 2) or 2 m (covers 1, 2, 3); then 3 or 0, then 10
    base = np.stack([np.zeros(4), np.arange(1, 5.0)], -1)
    x = np.stack([base + [off, 0] for off in (0.0, 1.0, 2.0, 3.0, 10.0)])
    idx = greedy_cover(x, 1.0, seed=0)
    assert idx.size == 3 and idx[0] in (1, 2) and 4 in idx
    assert coverage(x[idx], x, 1.0).all() and not coverage(x[idx[:2]], x, 1.0).all()


def test_fixed_size_and_kmeans(futures):
    idx, eps = fixed_size_cover(futures, 16, seed=0)
    assert idx.size == 16 and eps > 0
    assert greedy_cover(futures, eps * 1.05, seed=0, max_size=17).size <= 17
    centres = kmeans_anchors(futures, 16, seed=0)
    assert centres.shape == (16, 30, 2) and np.array_equal(centres, kmeans_anchors(futures, 16, seed=0))


def test_set_file_round_trip_and_protocol_check(futures, tmp_path):
    idx = greedy_cover(futures, 2.0)
    ts = TrajectorySet(futures[idx], 2.0, "greedy", "argoverse1", "argoverse1", 10.0, 30, futures.shape[0])
    save_trajectory_set(ts, tmp_path / "s.npz")
    back = load_trajectory_set(tmp_path / "s.npz", ARGOVERSE1)
    assert back.size == ts.size and back.epsilon_m == 2.0 and back.source_samples == 1500
    assert_allclose(back.trajectories, ts.trajectories, atol=1e-5)  # stored as float32
    with pytest.raises(SetMismatchError, match="cannot be used with nuscenes_challenge"):
        load_trajectory_set(tmp_path / "s.npz", NUSCENES_CHALLENGE)
    with np.load(tmp_path / "s.npz") as z:
        meta = json.loads(bytes(z["metadata"]).decode())
        traj = z["trajectories"]
    meta["format_version"] = 99
    np.savez(tmp_path / "v99.npz", trajectories=traj, metadata=np.frombuffer(json.dumps(meta).encode(), np.uint8))
    with pytest.raises(SetMismatchError, match="format version 99"):
        load_trajectory_set(tmp_path / "v99.npz")
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(DataFormatError, match="not a trajectory-set file"):
        load_trajectory_set(tmp_path / "junk.npz")


def test_devkit_pkl_sets(tmp_path):
    rng = np.random.default_rng(0)
    members = np.cumsum(rng.normal(size=(64, 12, 2)), axis=1)
    path = tmp_path / "epsilon_8.pkl"
    with path.open("wb") as fh:
        pickle.dump([m.tolist() for m in members], fh)  # the devkit's format: a list of 12 x 2 lists
    ts = load_trajectory_set(path, NUSCENES_CHALLENGE)
    assert ts.size == 64 and ts.epsilon_m == 8.0 and ts.horizon_s == 6.0
    assert_allclose(ts.trajectories, members)
    with pytest.raises(SetMismatchError):
        load_trajectory_set(path, ARGOVERSE1)
    with (tmp_path / "arrays.pkl").open("wb") as fh:
        pickle.dump([m for m in members], fh)  # numpy arrays are admitted too
    assert load_trajectory_set(tmp_path / "arrays.pkl").size == 64
    with (tmp_path / "wrong.pkl").open("wb") as fh:
        pickle.dump([[1.0, 2.0]], fh)
    with pytest.raises(DataFormatError, match="12 x 2"):
        load_trajectory_set(tmp_path / "wrong.pkl")


class Exploit:
    def __reduce__(self):
        import os

        return (os.system, ("touch /tmp/trajset-bench-pwned",))


def test_malicious_pkl_is_refused_without_running(tmp_path):
    path = tmp_path / "epsilon_2.pkl"
    with path.open("wb") as fh:
        pickle.dump([Exploit()], fh)
    with pytest.raises(UnsafePickleError, match="refused without running it"):
        load_trajectory_set(path)


def test_cli_sets_build_and_info(embedded_root, tmp_path, capsys):
    from bench.cli import main

    out = tmp_path / "av1.npz"
    assert main(["sets", "build", "--dataset", "argoverse1", "--epsilon", "2", "--out", str(out)]) == 0
    assert "from 200 argoverse1/train futures" in capsys.readouterr().out
    assert main(["sets", "info", str(out), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["size"] > 0 and info["epsilon_m"] == 2.0 and info["horizon_s"] == 3.0 and info["coverage"] == 1.0
    assert main(["sets", "info", str(out), "--dataset", "nuscenes"]) == 2
    assert "cannot be used with nuscenes_challenge" in capsys.readouterr().err
    assert main(["sets", "build", "--dataset", "argoverse1", "--out", str(tmp_path / "x.npz")]) == 2
    assert "needs --epsilon (metres) or --size" in capsys.readouterr().err
