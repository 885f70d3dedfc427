"""The paper's largest set construction: 60,000 Argoverse-length futures (30 steps at
10 Hz) at epsilon = 1 m, on this machine's cores.

The Argoverse 1.1 train split is not available offline, so the futures come from
`adapters.synthetic.futures.kinematic_futures`. Run with `pytest tests/perf
--benchmark-enable`; `extra_info` records the set size and the process's peak RSS, quoted
in the README. Without --benchmark-enable the body runs once on 5,000 futures as a check.

The second benchmark builds the same cover with no adjacency budget, so that neighbours are
fetched again from the KD-tree as elements get covered (the mode a cover too large for the
budget runs in): the same members, in a time to compare with the first's in the same run.
"""

from __future__ import annotations

import resource

import pytest

from adapters.synthetic.futures import kinematic_futures
from bench.inputs.trajsets import ADJACENCY_BUDGET_BYTES, coverage, greedy_cover
from tests.perf.helpers import benchmarks_disabled

PAPER_CANDIDATES = 60_000


@pytest.mark.benchmark(group="trajset-cover")
@pytest.mark.parametrize("budget", ["csr", "requery"])
def test_greedy_cover_60k_eps1(benchmark, request, budget):
    n = 5_000 if benchmarks_disabled(request.config) else PAPER_CANDIDATES
    futures = kinematic_futures(n, 30, 10.0, seed=0)
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    kwargs = {"seed": 0, "budget_bytes": ADJACENCY_BUDGET_BYTES if budget == "csr" else 0}
    idx = benchmark.pedantic(greedy_cover, args=(futures, 1.0), kwargs=kwargs, rounds=1, iterations=1)
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    benchmark.extra_info.update(
        candidates=n, set_size=int(idx.size), peak_rss_mb=round(peak_mb), rss_before_mb=round(before / 1024)
    )
    assert coverage(futures[idx], futures, 1.0).all()
