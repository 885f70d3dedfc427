"""How many worker processes the suite may start: one bound for every option and API that
takes a process count (`--workers`, `--jobs`, `DatasetAdapter.samples(workers)`), so a bad
count is refused the same way on every path, before anything forks."""

from __future__ import annotations

import os
from typing import Final

from bench.core.errors import BenchError

# More processes than this only thrash: a pool over scenes or runs gains nothing past the
# CPUs it may use, and 64 bounds the fork count on a many-core host.
MAX_PROCESSES: Final = 64


def max_processes() -> int:
    """The most worker processes an option may ask for: the CPUs this process may run on,
    at most `MAX_PROCESSES`."""
    return max(1, min(MAX_PROCESSES, len(os.sched_getaffinity(0))))


def check_process_count(value: object, what: str = "workers") -> int:
    """`value` as a process count from 1 to `max_processes()`, else `BenchError` naming `what`."""
    if isinstance(value, bool) or not isinstance(value, int):
        raise BenchError(f"{what} must be a whole number of processes, got {value!r}")
    if not 1 <= value <= max_processes():
        raise BenchError(
            f"{what} must be between 1 and {max_processes()} here (the CPUs this process may use, at most "
            f"{MAX_PROCESSES}), got {value}"
        )
    return value
