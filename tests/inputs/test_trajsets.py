"""Greedy epsilon-covers (exact coverage, brute-force neighbours, monotone size), anchors,
set files, and nuscenes-devkit's published .pkl sets through the restricted unpickler."""

from __future__ import annotations

import json
import pickle
from itertools import islice

import numpy as np
import pytest
from numpy.testing import assert_allclose

from adapters.synthetic.futures import kinematic_futures
from bench.core.errors import DataFormatError, SetMismatchError, UnknownNameError, UnsafePickleError
from bench.core.protocols import ARGOVERSE1, NUSCENES_CHALLENGE
from bench.inputs.trajsets import (
    TrajectorySet,
    build_trajectory_set,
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
    few = futures[:400]  # fixed_size_cover bisects over eps: a few hundred futures keep it quick
    idx, eps = fixed_size_cover(few, 16, seed=0)
    assert idx.size == 16 and eps > 0
    assert greedy_cover(few, eps * 1.05, seed=0, max_size=17).size <= 17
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
    from bench.cli.main import main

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


# --- candidate pools (issue 9, section 4) ---------------------------------------------------


def brute_cover_ok(x, idx, eps):
    """Every trajectory within eps of some member, by brute force over all members."""
    d = np.min(np.stack([trajectory_distance(x, x[k][None]) for k in idx]), axis=0)
    return bool((d <= eps).all())


@pytest.mark.parametrize("pool", ["uncovered", "all"])
@pytest.mark.parametrize("eps", [1.0, 3.0])
def test_both_pools_give_exact_distinct_deterministic_covers(futures, pool, eps):
    idx = greedy_cover(futures, eps, seed=0, pool=pool)
    assert brute_cover_ok(futures, idx, eps) and coverage(futures[idx], futures, eps).all()
    assert np.unique(idx).size == idx.size  # no candidate picked twice
    assert np.array_equal(idx, greedy_cover(futures, eps, seed=0, pool=pool))
    # greedy stops at a cover: dropping the last pick leaves something uncovered
    assert not coverage(futures[idx[:-1]], futures, eps).all()


def test_default_pool_is_uncovered(futures):
    few = futures[:400]  # fixed_size_cover bisects over eps: a few hundred futures keep it quick
    assert np.array_equal(greedy_cover(futures, 2.0, seed=1), greedy_cover(futures, 2.0, seed=1, pool="uncovered"))
    assert fixed_size_cover(few, 16, seed=0)[1] == fixed_size_cover(few, 16, seed=0, pool="uncovered")[1]


def offset_lines(offsets):
    """Two-point trajectories (agent frame, metres) translated by `offsets`: delta between
    two of them is the Euclidean distance between their offsets."""
    o = np.asarray(offsets, dtype=np.float64)
    return np.stack([o, o + [0.0, 1.0]], axis=1)


# A hand-built instance where the textbook pool is larger (eps 1 m; offsets in metres):
# c = (0, 0.9) with five points C around (0, 1.6) and w = (0, 0) is the unique best first pick
# (score 7: itself, w and C; w scores 6, a C point 6, an A or B point at most 4). Left are the
# clusters A = {0.7, 0.9, 1.3} and B = {-0.7, -0.9, -1.3} on the x-axis, each a clique. The
# `uncovered` pool must pick inside A or B (score 3) and then the other cluster: 3 members.
# The `all` pool picks the covered w (score 4: 0.7, 0.9, -0.7, -0.9), which leaves 1.3 and -1.3
# (2.6 m apart) for two more picks: 4 members. Every step has a unique best score (or ties
# that lead to the same count), so the sizes hold for every shuffle seed.
POOL_COUNTEREXAMPLE = [
    (0.0, 0.9),
    *[(dx, 1.6) for dx in (-0.2, -0.1, 0.0, 0.1, 0.2)],
    (0.0, 0.0),
    (0.7, 0.0),
    (0.9, 0.0),
    (1.3, 0.0),
    (-0.7, 0.0),
    (-0.9, 0.0),
    (-1.3, 0.0),
]


@pytest.mark.parametrize("seed", range(5))
def test_textbook_pool_is_not_always_smaller(seed):
    x = offset_lines(POOL_COUNTEREXAMPLE)
    uncovered = greedy_cover(x, 1.0, seed=seed, pool="uncovered")
    textbook = greedy_cover(x, 1.0, seed=seed, pool="all")
    assert uncovered.size == 3 and textbook.size == 4
    assert uncovered[0] == textbook[0] == 0  # both start at c
    assert textbook[1] == 6  # the already covered w
    assert brute_cover_ok(x, uncovered, 1.0) and brute_cover_ok(x, textbook, 1.0)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_textbook_pool_smaller_on_kinematic_futures(seed):
    # empirical, not a theorem (see the counterexample above): on these seeded futures the
    # textbook pool gives at most as many members, and strictly fewer somewhere
    x = kinematic_futures(1500, 30, 10.0, seed=seed)
    sizes = [
        (greedy_cover(x, eps, pool="all").size, greedy_cover(x, eps, pool="uncovered").size) for eps in (1.0, 2.0, 3.0)
    ]
    assert all(a <= u for a, u in sizes) and any(a < u for a, u in sizes)


def textbook_greedy_cover(x, eps, *, seed=0, pool="all"):
    """Greedy set cover as the textbook states it, by brute force on the full (N, N) cover
    matrix: each step picks, among the candidates (`all`: every trajectory; `uncovered`:
    the still-uncovered ones), the one that covers the most still-uncovered trajectories
    (ties: the lowest position in the seeded shuffle, `greedy_cover`'s rule), then removes
    what it covers from the uncovered ones, until none is left."""
    n = x.shape[0]
    covers = brute_distances(x) <= eps
    position = np.empty(n, dtype=np.int64)
    position[np.random.default_rng(seed).permutation(n)] = np.arange(n)
    uncovered = np.ones(n, dtype=bool)
    picks = []
    while uncovered.any():
        gain = (covers & uncovered).sum(1)
        if pool == "uncovered":
            gain[~uncovered] = -1
        tied = np.flatnonzero(gain == gain.max())
        best = int(tied[np.argmin(position[tied])])
        picks.append(best)
        uncovered &= ~covers[best]
    return np.asarray(picks, dtype=np.int64)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_greedy_cover_is_the_textbook_greedy(seed):
    # random sets: smooth kinematic futures, and clustered ones with many tied scores
    # (before the fix, an already covered pick was decremented twice under `all`, and the
    # picks drifted from the textbook's on every one of these kinematic sets)
    sets = [kinematic_futures(400, 12, 10.0, seed=seed), clustered_futures(seed, n=400)]
    for x in sets:
        for eps in (0.5, 1.0, 2.0, 3.0):
            for pool in ("all", "uncovered"):
                want = textbook_greedy_cover(x, eps, seed=seed, pool=pool)
                got = greedy_cover(x, eps, seed=seed, pool=pool)
                assert np.array_equal(got, want), (eps, pool, got.size, want.size)


def test_fixed_size_cover_with_textbook_pool(futures):
    few = futures[:400]
    idx, eps = fixed_size_cover(few, 16, seed=0, pool="all")
    assert idx.size == 16 and np.unique(idx).size == 16 and eps > 0
    # at a slightly larger radius the textbook cover needs no more than 16 picks
    assert greedy_cover(few, eps * 1.05, seed=0, max_size=17, pool="all").size <= 17


def test_unknown_pool_and_method_are_refused(futures):
    with pytest.raises(
        UnknownNameError, match=r"unknown trajectory-set pool 'everything'; known pools: uncovered, all"
    ):
        greedy_cover(futures, 2.0, pool="everything")  # type: ignore[arg-type]

    def no_samples():
        raise AssertionError("samples were read before the names were checked")
        yield

    with pytest.raises(UnknownNameError, match=r"pool 'textbook'; known pools: uncovered, all"):
        build_trajectory_set(no_samples(), ARGOVERSE1, dataset="argoverse1", epsilon_m=2.0, pool="textbook")  # type: ignore[arg-type]
    with pytest.raises(UnknownNameError, match=r"method 'kmedoids'; known methods: greedy, kmeans"):
        build_trajectory_set(no_samples(), ARGOVERSE1, dataset="argoverse1", size=8, method="kmedoids")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="applies to greedy sets only"):
        build_trajectory_set(no_samples(), ARGOVERSE1, dataset="argoverse1", size=8, method="kmeans", pool="all")
    with pytest.raises(UnknownNameError, match="unknown trajectory-set method 'spline'"):
        TrajectorySet(futures[:2], 2.0, "spline", "argoverse1", "argoverse1", 10.0, 30, 2)


def _rewrite_metadata(src, dst, edit):
    with np.load(src) as z:
        meta = json.loads(bytes(z["metadata"]).decode())
        traj = z["trajectories"]
    edit(meta)
    np.savez(dst, trajectories=traj, metadata=np.frombuffer(json.dumps(meta).encode(), np.uint8))


def test_pool_metadata_round_trip_and_old_files(embedded_root, tmp_path):
    from bench.datasets import open_dataset

    samples = list(islice(open_dataset("argoverse1", None, "train"), 120))
    built = {
        pool: build_trajectory_set(samples, ARGOVERSE1, dataset="argoverse1", epsilon_m=1.0, pool=pool)
        for pool in ("uncovered", "all")
    }
    for pool, ts in built.items():
        assert ts.pool == pool and ts.metadata()["pool"] == pool and ts.extra["coverage"] == 1.0
        save_trajectory_set(ts, tmp_path / f"{pool}.npz")
        back = load_trajectory_set(tmp_path / f"{pool}.npz", ARGOVERSE1)
        assert back.pool == pool and back.size == ts.size and back.method == "greedy"
    truncated = build_trajectory_set(samples, ARGOVERSE1, dataset="argoverse1", size=8, pool="all")
    save_trajectory_set(truncated, tmp_path / "t.npz")
    assert load_trajectory_set(tmp_path / "t.npz").pool == "all"
    km = build_trajectory_set(samples, ARGOVERSE1, dataset="argoverse1", size=8, method="kmeans")
    save_trajectory_set(km, tmp_path / "km.npz")
    assert km.pool is None and load_trajectory_set(tmp_path / "km.npz").pool is None

    # a file written before the option has no `pool` key: a greedy one reads as `uncovered`
    def drop(meta):
        del meta["pool"]

    _rewrite_metadata(tmp_path / "uncovered.npz", tmp_path / "old.npz", drop)
    _rewrite_metadata(tmp_path / "km.npz", tmp_path / "old_km.npz", drop)
    assert load_trajectory_set(tmp_path / "old.npz", ARGOVERSE1).pool == "uncovered"
    assert load_trajectory_set(tmp_path / "old_km.npz").pool is None

    cases = [
        ({"pool": "everything"}, "uncovered.npz", r"unknown pool 'everything'; known pools: uncovered, all"),
        ({"pool": 3}, "uncovered.npz", r"unknown pool 3; known pools"),
        ({"pool": "all"}, "km.npz", "a kmeans set records pool 'all'"),
        (
            {"method": "spline"},
            "uncovered.npz",
            r"unknown method 'spline'; known methods: greedy, greedy_truncated, kmeans, devkit_pkl",
        ),
    ]
    for i, (change, src, message) in enumerate(cases):
        bad = tmp_path / f"bad{i}.npz"
        _rewrite_metadata(tmp_path / src, bad, lambda meta, change=change: meta.update(change))
        with pytest.raises(DataFormatError, match=message) as info:
            load_trajectory_set(bad)
        assert str(bad) in str(info.value)


def reference_greedy_cover(x, eps, *, seed=0, max_size=None, pool="uncovered"):
    """The cover as built before memory was bounded (all pairs, an int64 CSR), kept to check
    that the bounded construction picks the same members in the same order."""
    from scipy.spatial import cKDTree

    n = x.shape[0]
    order = np.random.default_rng(seed).permutation(n)
    y = x[order]
    steps = np.unique(np.linspace(0, y.shape[1] - 1, min(6, y.shape[1])).round().astype(np.int64))
    pairs = cKDTree(y[:, steps].reshape(n, -1)).query_pairs(r=eps, p=np.inf, output_type="ndarray").astype(np.int64)
    i, j = pairs[:, 0], pairs[:, 1]
    d = y[i] - y[j]
    keep = ((d * d).sum(-1) <= eps * eps).all(-1)
    src, dst = np.concatenate([i[keep], j[keep]]), np.concatenate([j[keep], i[keep]])
    indptr = np.concatenate([[0], np.cumsum(np.bincount(src, minlength=n))])
    adjacency = dst[np.argsort(src, kind="stable")]
    covered = np.zeros(n, dtype=bool)
    score = np.diff(indptr) + 1
    picks = []
    while not covered.all() and (max_size is None or len(picks) < max_size):
        best = int(np.argmax(score))
        picks.append(best)
        nbrs = adjacency[indptr[best] : indptr[best + 1]]
        newly = np.concatenate([[best], nbrs])
        newly = newly[~covered[newly]]  # an already covered pick (pool `all`) is not newly covered
        covered[newly] = True
        score -= np.bincount(
            np.concatenate([adjacency[indptr[e] : indptr[e + 1]] for e in newly] + [newly]), minlength=n
        )
        if pool == "uncovered":
            score[covered] = -1
    return order[np.asarray(picks, dtype=np.int64)]


def clustered_futures(seed, n=700):
    """Futures bunched around a few modes, with exact duplicates and points snapped to a
    0.25 m grid, so that many candidates tie on their score."""
    rng = np.random.default_rng(seed)
    modes = kinematic_futures(6, 12, 2.0, seed=seed)
    x = modes[rng.integers(0, 6, n)] + rng.normal(0, 0.8, (n, 1, 2)) * np.linspace(0, 1, 12)[:, None]
    x = np.round(x * 4) / 4
    x[n // 2 : n // 2 + 60] = x[:60]  # exact duplicates
    return x


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_bounded_cover_picks_the_reference_members(seed, monkeypatch):
    import bench.inputs.trajsets as trajsets

    x = clustered_futures(seed)
    # a tiny block forces many query blocks, in both the build pass and on-demand fetches
    monkeypatch.setattr(trajsets, "PAIR_BLOCK", 3_000)
    for eps in (0.5, 1.0, 2.5):
        for pool in ("uncovered", "all"):
            for max_size in (None, 5):
                want = reference_greedy_cover(x, eps, seed=seed, max_size=max_size, pool=pool)
                for budget in (1 << 30, 0):  # the CSR adjacency, and neighbours re-queried
                    got = greedy_cover(x, eps, seed=seed, max_size=max_size, pool=pool, budget_bytes=budget)
                    assert got.dtype == np.int64 and np.array_equal(got, want), (eps, pool, max_size, budget)
