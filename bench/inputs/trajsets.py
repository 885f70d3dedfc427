"""Trajectory sets: the greedy epsilon-cover, fixed-size anchor sets, and set files.

All trajectories are (N, T, 2) agent-frame futures, metres (agent at the origin heading
+y; SPEC 2.1). The distance is the paper's delta(a, b) = max over the T points of the
pointwise L2 distance, and a covers b iff delta(a, b) <= epsilon (CoverNet / [S] 3).

Neighbour lists are found without an N x N matrix: delta(a, b) <= eps implies every
coordinate differs by at most eps, so a KD-tree under the L-infinity norm on a few of the
points (`PROBE_POINTS` of them) yields a superset of the pairs, which is then filtered
exactly in vectorised chunks. Greedy selection keeps, per candidate, the number of its
still-uncovered neighbours and updates it as elements get covered: O(nnz + |K| N).
The tree is queried in blocks of about `PAIR_BLOCK` candidate pairs, so memory is bounded
by a block and by `ADJACENCY_BUDGET_BYTES` (an int32 CSR adjacency kept while it fits;
beyond it the neighbours of newly covered elements are fetched again from the tree),
never by the number of pairs (at epsilon = 2 m on 60,000 Argoverse futures, hundreds of
millions).

Two candidate pools (`SetPool`): `uncovered` (the default, the suite's construction since
its first set files) picks only among still-uncovered trajectories, so members never cover
each other; `all` is the textbook greedy set cover, which may pick an already covered
trajectory when it covers more of the remainder. Greedy guarantees neither pool the
smaller set (see tests/inputs/test_trajsets.py for an instance where `all` is larger).
"""

from __future__ import annotations

import zipfile
import zlib
from collections.abc import Callable, Iterable, Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Final, Literal, cast, get_args

import numpy as np

from bench.core.atomic import atomic_path
from bench.core.errors import DataFormatError, MissingDataError, SetMismatchError, UnknownNameError
from bench.core.jsonio import JsonType, check_fields, json_kind, parse_json_bytes
from bench.core.protocols import Protocol
from bench.core.safe_pickle import safe_load_pickle
from bench.core.typing import NDArrayAny, NDArrayFloat, NDArrayInt
from bench.core.validate import bad_coordinate_rows, check_coordinates, dumps_strict

FORMAT_VERSION: Final = 1
PROBE_POINTS: Final = 6  # points per trajectory the KD-tree indexes
PAIR_CHUNK: Final = 400_000  # candidate pairs filtered per vectorised step
PAIR_BLOCK: Final = 2_000_000  # candidate pairs per KD-tree query block
# the greedy cover keeps an int32 CSR adjacency up to this size; beyond it, it re-queries the tree
ADJACENCY_BUDGET_BYTES: Final = 1 << 30
Progress = Callable[[int], None]
SetPool = Literal["uncovered", "all"]
SET_POOLS: Final[tuple[str, ...]] = get_args(SetPool)
DEFAULT_POOL: Final[SetPool] = "uncovered"  # what a set file without a `pool` key was built with
BuildMethod = Literal["greedy", "kmeans"]
BUILD_METHODS: Final[tuple[str, ...]] = get_args(BuildMethod)
# `TrajectorySet.method` values: how the members were made (a set file records one of these)
SET_METHODS: Final = ("greedy", "greedy_truncated", "kmeans", "devkit_pkl")
GREEDY_METHODS: Final = frozenset({"greedy", "greedy_truncated"})


def trajectory_distance(a: NDArrayFloat, b: NDArrayFloat) -> NDArrayFloat:
    """delta: (...,) max over points of the L2 distance between (..., T, 2) trajectories."""
    d = np.asarray(a, dtype=np.float64) - np.asarray(b, dtype=np.float64)
    return np.asarray(np.sqrt((d * d).sum(-1)).max(-1))


def _probe(trajectories: NDArrayFloat) -> NDArrayFloat:
    t = trajectories.shape[1]
    steps = np.unique(np.linspace(0, t - 1, min(PROBE_POINTS, t)).round().astype(np.int64))
    return np.ascontiguousarray(trajectories[:, steps].reshape(trajectories.shape[0], -1))


def _exact_filter(a: NDArrayFloat, b: NDArrayFloat, i: NDArrayInt, j: NDArrayInt, eps: float) -> NDArrayAny:
    keep = np.zeros(i.shape[0], dtype=bool)
    for lo in range(0, i.shape[0], PAIR_CHUNK):
        hi = lo + PAIR_CHUNK
        d = a[i[lo:hi]] - b[j[lo:hi]]
        keep[lo:hi] = ((d * d).sum(-1) <= eps * eps).all(-1)
    return keep


def _candidates(queries: NDArrayFloat, tree: Any, eps: float) -> tuple[NDArrayInt, NDArrayInt]:
    """(i, j): every query row i and tree point j whose probes lie within eps (L-infinity),
    a superset of the pairs with delta <= eps; a zero distance (i's own point) is kept."""
    from scipy.spatial import cKDTree

    found = cKDTree(queries).sparse_distance_matrix(tree, eps, p=np.inf, output_type="ndarray")
    return found["i"].astype(np.int64), found["j"].astype(np.int64)


def _next_rows(rows: int, found: int, budget: int) -> int:
    """Rows for the next query block so that it yields about `budget` candidate pairs, from
    the last block's `rows` and the `found` candidates they yielded."""
    return int(min(max(budget * rows // max(found, 1), 1), 4 * rows, 1 << 20))


def _unordered_pairs(
    x: NDArrayFloat, probe: NDArrayFloat, eps: float, block_pairs: int
) -> Iterator[tuple[NDArrayInt, NDArrayInt]]:
    """Every pair i < j with delta(i, j) <= eps exactly once, as chunks of (i, j).

    Rows go in blocks [lo, hi), each queried against a tree of the rows >= lo, so a pair is
    found once and a block's candidates stay near `block_pairs`: memory is bounded by the
    block, not by the number of pairs.
    """
    from scipy.spatial import cKDTree

    n, lo, rows = x.shape[0], 0, 256
    while lo < n:
        hi = min(lo + rows, n)
        i, j = _candidates(probe[lo:hi], cKDTree(probe[lo:]), eps)
        found = i.shape[0]
        upper = j > i
        i, j = i[upper] + lo, j[upper] + lo
        keep = _exact_filter(x, x, i, j, eps)
        yield i[keep], j[keep]
        lo, rows = hi, _next_rows(hi - lo, found, block_pairs)


def neighbour_pairs(trajectories: NDArrayFloat, epsilon_m: float) -> tuple[NDArrayInt, NDArrayInt]:
    """All ordered pairs (i, j), i != j, with delta(i, j) <= epsilon_m (each pair both ways).

    This holds every pair in memory (16 bytes per ordered pair); `greedy_cover` does not
    call it and stays within a memory budget instead.
    """
    x = np.ascontiguousarray(trajectories, dtype=np.float64)
    chunks = list(_unordered_pairs(x, _probe(x), epsilon_m, PAIR_BLOCK))
    i = np.concatenate([c[0] for c in chunks])
    j = np.concatenate([c[1] for c in chunks])
    return np.concatenate([i, j]), np.concatenate([j, i])


class _Neighbourhoods:
    """Exact neighbour lists of the rows of x (each row among its own neighbours), with
    memory bounded by `budget_bytes`, not by the number of pairs.

    Construction counts every row's neighbours (`degree`, itself included) in one pass over
    the unordered pairs. While the pairs fit in `budget_bytes` it also keeps them and then
    holds an int32 CSR adjacency (4 bytes per ordered pair); past the budget it drops them
    and `touched` re-queries the KD-tree in blocks of about `block_pairs` candidates.
    """

    def __init__(self, x: NDArrayFloat, eps: float, *, budget_bytes: int, block_pairs: int) -> None:
        from scipy.spatial import cKDTree

        n = x.shape[0]
        self.x, self.eps, self.block_pairs = x, eps, block_pairs
        self.probe = _probe(x)
        degree = np.ones(n, dtype=np.int64)
        kept: list[tuple[NDArrayInt, NDArrayInt]] | None = []
        held = 0
        for i, j in _unordered_pairs(x, self.probe, eps, block_pairs):
            degree += np.bincount(i, minlength=n) + np.bincount(j, minlength=n)
            if kept is not None:
                held += 8 * i.shape[0]  # two int32 per pair, as the CSR will hold them
                if held > budget_bytes:
                    kept = None
                else:
                    kept.append((i.astype(np.int32), j.astype(np.int32)))
        self.degree = degree
        self.indptr: NDArrayInt | None = None
        self.adjacency: NDArrayAny | None = None
        if kept is not None:
            self._build_csr(kept)
        else:
            self.tree = cKDTree(self.probe)

    def _build_csr(self, kept: list[tuple[NDArrayInt, NDArrayInt]]) -> None:
        """The int32 CSR adjacency (itself excluded) from the kept chunks, freed one by one."""
        n = self.degree.shape[0]
        indptr = np.concatenate([[0], np.cumsum(self.degree - 1)])
        adjacency = np.empty(int(indptr[-1]), dtype=np.int32)
        cursor = indptr[:-1].copy()
        while kept:
            i, j = kept.pop(0)
            rows, cols = np.concatenate([i, j]), np.concatenate([j, i])
            order = np.argsort(rows, kind="stable")
            rows, cols = rows[order], cols[order]
            counts = np.bincount(rows, minlength=n)
            first = np.concatenate([[0], np.cumsum(counts)])[rows]  # each row's start in this chunk
            adjacency[cursor[rows] + np.arange(rows.shape[0]) - first] = cols
            cursor += counts
        self.indptr, self.adjacency = indptr, adjacency

    def neighbours(self, e: int) -> NDArrayInt:
        """Row e's neighbours, itself excluded."""
        if self.adjacency is not None and self.indptr is not None:
            return np.asarray(self.adjacency[self.indptr[e] : self.indptr[e + 1]], dtype=np.int64)
        return next(self._ball_blocks(np.array([e])))[1]

    def uncover(self, score: NDArrayInt, rows: NDArrayInt) -> None:
        """Subtract from `score` (in place) one per neighbour of each row in `rows`, each row
        itself included: what covering `rows` takes from every candidate's count. Rows go
        in blocks of about `block_pairs` neighbours, so memory stays bounded."""
        n = score.shape[0]
        score -= np.bincount(rows, minlength=n)
        if self.adjacency is None or self.indptr is None:
            for _, j in self._ball_blocks(rows):
                score -= np.bincount(j, minlength=n)
            return
        adjacency, indptr = self.adjacency, self.indptr
        for block in self._row_blocks(rows):
            score -= np.bincount(np.concatenate([adjacency[indptr[e] : indptr[e + 1]] for e in block]), minlength=n)

    def _row_blocks(self, rows: NDArrayInt) -> Iterator[NDArrayInt]:
        """Consecutive slices of `rows` whose degrees sum to about `block_pairs` (one row at least)."""
        ends = np.cumsum(self.degree[rows])
        lo = 0
        while lo < rows.shape[0]:
            start = ends[lo] - self.degree[rows[lo]]
            hi = max(int(np.searchsorted(ends, start + self.block_pairs, "right")), lo + 1)
            yield rows[lo:hi]
            lo = hi

    def _ball_blocks(self, rows: NDArrayInt) -> Iterator[tuple[NDArrayInt, NDArrayInt]]:
        """(i, j) per block of `rows` (`_row_blocks`): the neighbours j != rows[i] of each
        row, exactly, from the KD-tree (the candidates before the exact test are a few
        times more than the neighbours)."""
        for block in self._row_blocks(rows):
            i, j = _candidates(self.probe[block], self.tree, self.eps)
            keep = (j != block[i]) & _exact_filter(self.x[block], self.x, i, j, self.eps)
            yield i[keep], j[keep]


def check_pool(pool: str) -> SetPool:
    """`pool` as a `SetPool`, or an `UnknownNameError` naming it and the known pools."""
    if pool not in SET_POOLS:
        raise UnknownNameError(f"unknown trajectory-set pool {pool!r}; known pools: {', '.join(SET_POOLS)}")
    return cast(SetPool, pool)


def check_build_method(method: str) -> BuildMethod:
    """`method` as a `BuildMethod`, or an `UnknownNameError` naming it and the known ones."""
    if method not in BUILD_METHODS:
        raise UnknownNameError(f"unknown trajectory-set method {method!r}; known methods: {', '.join(BUILD_METHODS)}")
    return cast(BuildMethod, method)


def greedy_cover(
    trajectories: NDArrayFloat,
    epsilon_m: float,
    *,
    seed: int = 0,
    max_size: int | None = None,
    progress: Progress | None = None,
    pool: SetPool = DEFAULT_POOL,
    budget_bytes: int = ADJACENCY_BUDGET_BYTES,
) -> NDArrayInt:
    """Indices into `trajectories` of the greedy epsilon-cover, in pick order.

    Each step takes, among the candidates of `pool` (`uncovered`: the still-uncovered
    trajectories; `all`: every trajectory), the one covering the most uncovered
    trajectories (ties: the lowest position after a seeded shuffle, SPEC 3), then marks it
    and its neighbours covered, until nothing is uncovered (or `max_size` picks).
    `progress(n)` is called with the number of newly covered trajectories.

    Memory is bounded, not by the number of neighbour pairs: the neighbour lists are an
    int32 CSR adjacency while it fits `budget_bytes` (4 bytes per ordered pair; about twice
    that while it is built), and are otherwise fetched from the KD-tree when needed, in
    blocks of about `PAIR_BLOCK` pairs (`_Neighbourhoods`). The picks are the same either way.
    """
    restrict = check_pool(pool) == "uncovered"
    x = np.asarray(trajectories, dtype=np.float64)
    n = x.shape[0]
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    order = np.random.default_rng(seed).permutation(n)
    hoods = _Neighbourhoods(
        np.ascontiguousarray(x[order]), epsilon_m, budget_bytes=budget_bytes, block_pairs=PAIR_BLOCK
    )
    covered = np.zeros(n, dtype=bool)
    score = hoods.degree.copy()  # uncovered neighbours, itself included
    picks: list[int] = []
    while not covered.all() and (max_size is None or len(picks) < max_size):
        best = int(np.argmax(score))
        picks.append(best)
        nbrs = hoods.neighbours(best)
        # the newly covered: the pick's still-uncovered neighbours, and the pick itself unless
        # it was covered already (pool `all`), whose coverage was already taken off the scores
        newly = np.concatenate([[best], nbrs])
        newly = newly[~covered[newly]]
        covered[newly] = True
        # every neighbour of a newly covered element now covers one uncovered element fewer
        hoods.uncover(score, newly)
        if restrict:
            score[covered] = -1  # only uncovered candidates may be picked
        # with pool `all` a picked candidate's score is now 0 and an uncovered one's >= 1, so
        # no candidate is picked twice
        if progress is not None:
            progress(int(newly.size))
    return np.asarray(order[np.asarray(picks, dtype=np.int64)], dtype=np.int64)


def coverage(members: NDArrayFloat, trajectories: NDArrayFloat, epsilon_m: float) -> NDArrayAny:
    """(N,) whether each trajectory lies within epsilon_m of some member (exact test)."""
    from scipy.spatial import cKDTree

    m = np.ascontiguousarray(members, dtype=np.float64)
    x = np.ascontiguousarray(trajectories, dtype=np.float64)
    out = np.zeros(x.shape[0], dtype=bool)
    if m.shape[0] == 0:
        return out
    tree, probe = cKDTree(_probe(m)), _probe(x)
    lo, rows = 0, 4096
    while lo < x.shape[0]:  # blocks of trajectories, so memory is bounded by PAIR_BLOCK candidates
        hi = min(lo + rows, x.shape[0])
        i, j = _candidates(probe[lo:hi], tree, epsilon_m)
        keep = _exact_filter(x[lo:hi], m, i, j, epsilon_m)
        out[lo + i[keep]] = True
        lo, rows = hi, _next_rows(hi - lo, i.shape[0], PAIR_BLOCK)
    return out


def fixed_size_cover(
    trajectories: NDArrayFloat, size: int, *, seed: int = 0, tolerance_m: float = 0.01, pool: SetPool = DEFAULT_POOL
) -> tuple[NDArrayInt, float]:
    """The first `size` greedy picks (candidates from `pool`) at the largest epsilon whose
    cover has >= `size` members (bisection to `tolerance_m`, metres), and that epsilon
    (SPEC 3: 16 / 64 anchors)."""
    x = np.asarray(trajectories, dtype=np.float64)
    if size > x.shape[0]:
        raise ValueError(f"fixed_size_cover: {size} anchors from {x.shape[0]} trajectories")
    lo, hi = 0.0, 2 * float(np.sqrt((x * x).sum(-1)).max()) + 1.0  # at hi one trajectory covers all
    while hi - lo > tolerance_m:
        mid = (lo + hi) / 2
        # with at most `size` picks, fewer than `size` means the cover is complete below `size`
        if greedy_cover(x, mid, seed=seed, max_size=size, pool=pool).size >= size:
            lo = mid
        else:
            hi = mid
    return greedy_cover(x, lo, seed=seed, max_size=size, pool=pool), lo


def kmeans_anchors(trajectories: NDArrayFloat, size: int, *, seed: int = 0, iterations: int = 50) -> NDArrayFloat:
    """(size, T, 2) k-means centres of the flattened trajectories (MultiPath's anchors),
    k-means++ initialisation with a seeded generator, Lloyd iterations."""
    x = np.asarray(trajectories, dtype=np.float64).reshape(trajectories.shape[0], -1)
    rng = np.random.default_rng(seed)
    centres = [x[rng.integers(x.shape[0])]]
    d2 = ((x - centres[0]) ** 2).sum(1)
    for _ in range(1, size):
        centres.append(x[rng.choice(x.shape[0], p=d2 / d2.sum())] if d2.sum() > 0 else x[rng.integers(x.shape[0])])
        d2 = np.minimum(d2, ((x - centres[-1]) ** 2).sum(1))
    c = np.stack(centres)
    for _ in range(iterations):
        dist = (x * x).sum(1)[:, None] - 2 * x @ c.T + (c * c).sum(1)[None]
        assign = dist.argmin(1)
        sums = np.zeros_like(c)
        np.add.at(sums, assign, x)
        counts = np.bincount(assign, minlength=size)[:, None]
        new = np.where(counts > 0, sums / np.maximum(counts, 1), c)
        if np.allclose(new, c):
            break
        c = new
    return np.asarray(c.reshape(size, *trajectories.shape[1:]), dtype=np.float64)


@dataclass(frozen=True)
class TrajectorySet:
    """A trajectory set and where it came from.

    Attributes:
        trajectories: (K, T, 2) agent-frame metres, in pick order (greedy) or centre order.
        epsilon_m: the cover radius (None for k-means sets).
        method: `greedy`, `greedy_truncated`, `kmeans` or `devkit_pkl`.
        dataset, protocol: what the source futures were cut from.
        hz, future_steps: the protocol's sampling, which any use must match.
        source_samples: number of training futures the set was built from.
        seed: shuffle / initialisation seed.
        extra: anything else worth recording (coverage, build time).
        pool: the greedy cover's candidate pool (`SetPool`); a greedy set given none is
            `uncovered` (what every set before the option was built with), any other set
            has none.
    """

    trajectories: NDArrayFloat
    epsilon_m: float | None
    method: str
    dataset: str
    protocol: str
    hz: float
    future_steps: int
    source_samples: int
    seed: int = 0
    extra: dict[str, Any] = field(default_factory=dict)
    pool: SetPool | None = None

    def __post_init__(self) -> None:
        if self.method not in SET_METHODS:
            raise UnknownNameError(
                f"unknown trajectory-set method {self.method!r}; known methods: {', '.join(SET_METHODS)}"
            )
        if self.method in GREEDY_METHODS:
            object.__setattr__(self, "pool", check_pool(self.pool or DEFAULT_POOL))
        elif self.pool is not None:
            raise ValueError(f"TrajectorySet: a {self.method} set has no candidate pool, got {self.pool!r}")
        t = np.ascontiguousarray(self.trajectories, dtype=np.float64)
        if t.ndim != 3 or t.shape[1:] != (self.future_steps, 2):
            raise ValueError(f"TrajectorySet: expected (K, {self.future_steps}, 2) trajectories, got {t.shape}")
        t.setflags(write=False)
        object.__setattr__(self, "trajectories", t)

    @property
    def size(self) -> int:
        """|K|."""
        return int(self.trajectories.shape[0])

    @property
    def horizon_s(self) -> float:
        """Seconds covered by each trajectory."""
        return self.future_steps / self.hz

    def metadata(self) -> dict[str, Any]:
        """Everything but the trajectories, JSON-ready."""
        meta = {k: v for k, v in asdict(self).items() if k != "trajectories"}
        meta.update(format_version=FORMAT_VERSION, size=self.size, horizon_s=self.horizon_s)
        return meta

    def check_protocol(self, protocol: Protocol, *, source: str | Path | None = None) -> None:
        """Refuse a set whose sampling differs from `protocol`'s."""
        if abs(self.hz - protocol.hz) > 1e-9 or self.future_steps != protocol.future_steps:
            raise SetMismatchError(
                f"set was built for protocol {self.protocol} ({self.future_steps} steps at {self.hz:g} Hz) and cannot be "
                f"used with {protocol.name} ({protocol.future_steps} steps at {protocol.hz:g} Hz)",
                path=source,
            )


def save_trajectory_set(ts: TrajectorySet, path: Path) -> None:
    """Write `ts` as a versioned .npz (trajectories + JSON metadata), atomically."""
    with atomic_path(path, suffix=".npz") as tmp:
        np.savez_compressed(
            tmp,
            trajectories=ts.trajectories.astype(np.float32),
            metadata=np.frombuffer(dumps_strict(ts.metadata()).encode(), dtype=np.uint8),
        )


def load_trajectory_set(path: str | Path, protocol: Protocol | None = None) -> TrajectorySet:
    """Read a set file (ours, .npz) or a nuscenes-devkit CoverNet set (.pkl: a pickled list
    of 12 x 2 trajectories, 6 s at 2 Hz), refusing one built for another protocol.

    This is the one reader of set files: a truncated or foreign archive, metadata with a
    missing key or a value of the wrong type, or a member with a NaN, an infinity or a
    coordinate beyond `bench.core.validate.MAX_ABS_COORD_M` is refused naming the file.
    """
    p = Path(path)
    if not p.exists():
        raise MissingDataError("trajectory-set file does not exist", path=p)
    if not p.is_file():
        raise DataFormatError("is not a trajectory-set file (not a regular file)", path=p)
    ts = _load_devkit_pkl(p) if p.suffix == ".pkl" else _load_npz(p)
    if protocol is not None:
        ts.check_protocol(protocol, source=p)
    return ts


# What every set file's metadata records (`TrajectorySet.metadata`), with JSON types.
SET_METADATA: Final[dict[str, JsonType]] = {
    "epsilon_m": (float, type(None)),
    "method": str,
    "dataset": str,
    "protocol": str,
    "hz": float,
    "future_steps": int,
    "source_samples": int,
    "seed": int,
    "extra": dict,
    "size": int,
}
NPZ_MEMBERS: Final = ("trajectories", "metadata")


def _read_npz_members(p: Path) -> tuple[NDArrayAny, NDArrayAny]:
    """The raw (trajectories, metadata) arrays of a set archive, or a one-line refusal."""
    try:
        loaded = np.load(p, allow_pickle=False)
        if not isinstance(loaded, np.lib.npyio.NpzFile):
            raise DataFormatError("is a single numpy array, not a trajectory-set archive", path=p)
        with loaded as z:
            absent = [m for m in NPZ_MEMBERS if m not in z.files]
            if absent:
                held = ", ".join(z.files[:4]) + (f" and {len(z.files) - 4} more" if len(z.files) > 4 else "")
                raise DataFormatError(
                    f"not a trajectory-set file: the archive lacks {', '.join(absent)} (it holds {held or 'nothing'})",
                    path=p,
                )
            return np.asarray(z["trajectories"]), np.asarray(z["metadata"])
    except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile, zlib.error) as exc:
        # a truncated or foreign file: numpy raises whichever its reader meets first
        raise DataFormatError(
            f"not a trajectory-set file, or truncated ({type(exc).__name__}: {exc})".splitlines()[0], path=p
        ) from None


def _load_npz(p: Path) -> TrajectorySet:
    raw, meta_bytes = _read_npz_members(p)
    if meta_bytes.dtype != np.uint8 or meta_bytes.ndim != 1:
        raise DataFormatError(
            f"set metadata is a {meta_bytes.dtype} array of shape {list(meta_bytes.shape)}, expected JSON bytes", path=p
        )
    meta = parse_json_bytes(meta_bytes.tobytes(), what="set metadata", path=p)
    if not isinstance(meta, dict):
        raise DataFormatError(f"set metadata holds a JSON {json_kind(meta)}, not an object", path=p)
    version = meta.get("format_version")
    if version != FORMAT_VERSION:
        raise SetMismatchError(
            f"set file format version {version!r}; this trajset-bench reads version {FORMAT_VERSION}", path=p
        )
    check_fields(meta, SET_METADATA, what="set metadata", path=p)
    eps, hz = meta["epsilon_m"], float(meta["hz"])
    if eps is not None and not eps > 0:
        raise DataFormatError(f"set metadata: epsilon_m is {eps}, expected a positive radius or null", path=p)
    if not hz > 0:
        raise DataFormatError(f"set metadata: hz is {hz:g}, expected a positive rate", path=p)
    if meta["future_steps"] < 1 or meta["source_samples"] < 0:
        raise DataFormatError(
            f"set metadata: future_steps {meta['future_steps']} and source_samples "
            f"{meta['source_samples']} must be positive and non-negative",
            path=p,
        )
    trajectories = _checked_members(raw, p, future_steps=int(meta["future_steps"]))
    if meta["size"] != trajectories.shape[0]:
        raise DataFormatError(
            f"set metadata records {meta['size']} trajectories, the archive holds {trajectories.shape[0]}", path=p
        )
    method, pool = _checked_method_and_pool(meta, p)
    return TrajectorySet(
        trajectories,
        None if eps is None else float(eps),
        method,
        meta["dataset"],
        meta["protocol"],
        hz,
        int(meta["future_steps"]),
        int(meta["source_samples"]),
        int(meta["seed"]),
        dict(meta["extra"]),
        pool,
    )


def _checked_method_and_pool(meta: dict[str, Any], p: Path) -> tuple[str, SetPool | None]:
    """The recorded method and pool, refused naming the file unless known. A file without
    a `pool` key predates the option: a greedy one was built from the uncovered pool."""
    method = meta["method"]
    if method not in SET_METHODS:
        raise DataFormatError(
            f"set metadata: unknown method {method!r}; known methods: {', '.join(SET_METHODS)}", path=p
        )
    pool = meta.get("pool")
    if pool is None:  # TrajectorySet gives a greedy set the default pool
        return method, None
    if not isinstance(pool, str) or pool not in SET_POOLS:
        raise DataFormatError(f"set metadata: unknown pool {pool!r}; known pools: {', '.join(SET_POOLS)}", path=p)
    if method not in GREEDY_METHODS:
        raise DataFormatError(
            f"set metadata: a {method} set records pool {pool!r}, but only greedy sets have one", path=p
        )
    return method, cast(SetPool, pool)


def _checked_members(raw: NDArrayAny, p: Path, *, future_steps: int) -> NDArrayFloat:
    """(K, T, 2) float64 members, refused unless numeric, of that shape and all coordinates
    finite and within `MAX_ABS_COORD_M` (the first bad member and point are named)."""
    if raw.dtype.kind not in "fiu":
        raise DataFormatError(f"set trajectories are {raw.dtype} values, expected numbers", path=p)
    if raw.ndim != 3 or raw.shape[1:] != (future_steps, 2) or raw.shape[0] == 0:
        raise DataFormatError(
            f"set trajectories have shape {list(raw.shape)}, expected [K >= 1, {future_steps}, 2]", path=p
        )
    trajectories = np.asarray(raw, dtype=np.float64)
    bad = bad_coordinate_rows(trajectories.reshape(trajectories.shape[0], -1))
    if bad.any():
        k = int(np.argmax(bad))
        check_coordinates(trajectories[k], what=f"set member {k} of {trajectories.shape[0]}", path=p)
    return trajectories


DEVKIT_SET_SHAPE: Final = (12, 2)


def _load_devkit_pkl(p: Path) -> TrajectorySet:
    obj = safe_load_pickle(p)
    if not isinstance(obj, (list, tuple, np.ndarray)) or len(obj) == 0:
        what = "an empty container" if isinstance(obj, (list, tuple, np.ndarray)) else f"a {type(obj).__name__}"
        raise DataFormatError(f"expected a non-empty list of 12 x 2 trajectories, the pickle holds {what}", path=p)
    try:
        raw = np.asarray(obj)
    except (ValueError, TypeError):
        raise DataFormatError(
            "the list holds something other than 12 x 2 numeric trajectories (ragged or mixed)", path=p
        ) from None
    if raw.dtype.kind not in "fiu":
        # strings such as "1.5" would convert silently; the devkit writes numbers
        raise DataFormatError(f"the list holds {raw.dtype} values, expected 12 x 2 numeric trajectories", path=p)
    if raw.ndim != 3 or raw.shape[1:] != DEVKIT_SET_SHAPE:
        raise DataFormatError(f"expected trajectories of shape 12 x 2, got {list(raw.shape[1:])}", path=p)
    traj = _checked_members(raw, p, future_steps=DEVKIT_SET_SHAPE[0])
    stem_eps = p.stem.removeprefix("epsilon_")
    eps = float(stem_eps) if stem_eps.replace(".", "", 1).isdigit() else None
    return TrajectorySet(
        traj,
        eps if eps else None,
        "devkit_pkl",
        "nuscenes",
        "nuscenes_challenge",
        2.0,
        12,
        0,
        extra={"source_file": p.name},
    )


def futures_in_agent_frame(samples: Iterable[Any], future_steps: int) -> NDArrayFloat:
    """(N, T, 2) agent-frame futures of the samples whose future is fully observed."""
    out = [s.future_agent_xy for s in samples if s.future_valid.all() and s.future_xy.shape[0] == future_steps]
    return np.stack(out) if out else np.zeros((0, future_steps, 2))


def build_trajectory_set(
    samples: Iterable[Any],
    protocol: Protocol,
    *,
    dataset: str,
    epsilon_m: float | None = None,
    size: int | None = None,
    method: BuildMethod = "greedy",
    max_samples: int | None = None,
    seed: int = 0,
    progress: Progress | None = None,
    on_total: Callable[[int], None] | None = None,
    pool: SetPool = DEFAULT_POOL,
) -> TrajectorySet:
    """A set from the samples' fully observed agent-frame futures.

    `greedy` with `epsilon_m` (metres): the full cover. `greedy` with `size`: the first
    `size` picks at the bisected epsilon (`fixed_size_cover`). Both draw candidates from
    `pool` (`SetPool`), which the set records. `kmeans` with `size`: k-means centres.
    `max_samples` draws a seeded subset of the futures first (the paper: 60,000 on Argoverse).
    `on_total(n)` receives the number of futures before the cover starts. An unknown
    method or pool raises `UnknownNameError` before any sample is read.
    """
    import time

    check_build_method(method)
    check_pool(pool)
    if method == "greedy" and (epsilon_m is None) == (size is None):
        raise ValueError("a greedy set needs exactly one of an epsilon (the full cover) or a size (a truncated cover)")
    if method == "kmeans" and (size is None or epsilon_m is not None):
        raise ValueError("a k-means set needs a size and no epsilon")
    if method == "kmeans" and pool != DEFAULT_POOL:
        raise ValueError(f"the candidate pool ({pool!r}) applies to greedy sets only, not to a k-means set")
    if epsilon_m is not None and epsilon_m <= 0:
        raise ValueError(f"epsilon must be positive, got {epsilon_m}")
    futures = futures_in_agent_frame(samples, protocol.future_steps)
    if max_samples is not None and futures.shape[0] > max_samples:
        futures = futures[np.sort(np.random.default_rng(seed).choice(futures.shape[0], max_samples, replace=False))]
    if futures.shape[0] == 0:
        raise MissingDataError(f"no fully observed futures to build a set from ({dataset})", dataset=dataset)
    if on_total is not None:
        on_total(int(futures.shape[0]))
    start = time.perf_counter()
    extra: dict[str, Any] = {}
    if method == "kmeans":
        assert size is not None
        members = kmeans_anchors(futures, size, seed=seed)
        kind = "kmeans"
    elif size is not None:
        idx, epsilon_m = fixed_size_cover(futures, size, seed=seed, pool=pool)
        members, kind = futures[idx], "greedy_truncated"
    else:
        assert epsilon_m is not None
        idx = greedy_cover(futures, epsilon_m, seed=seed, progress=progress, pool=pool)
        members, kind = futures[idx], "greedy"
    extra["build_s"] = round(time.perf_counter() - start, 3)
    if epsilon_m is not None:
        extra["coverage"] = float(coverage(members, futures, epsilon_m).mean())
    return TrajectorySet(
        members,
        epsilon_m,
        kind,
        dataset,
        protocol.name,
        protocol.hz,
        protocol.future_steps,
        int(futures.shape[0]),
        seed,
        extra,
        None if kind == "kmeans" else pool,
    )
