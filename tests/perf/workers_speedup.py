"""How near-linear `--workers 2` is: the split read with no parsed-sample cache by one process
and by a pool of 2, in alternating rounds, with the wall time and the CPU time (user + sys) of
the parent and of each worker, and the speed-up both imply.

    python -m tests.perf.workers_speedup /tmp/av1-40k val --rounds 3

(the tree from `trajset-bench data generate --dataset argoverse1 --train 0 --val 40000 --out
/tmp/av1-40k --workers 2`). It prints one line per read, then the medians:

- the wall ratio, one-process wall / 2-worker wall (the figure of issue 21, on a quiet machine);
- the CPU split: the parent's CPU and each worker's (`/proc/<pid>/stat`, sampled while it
  runs; the workers' total from `RUSAGE_CHILDREN`, exact);
- the speed-up the CPU accounting implies with one core per process,
  T1_cpu / max(parent, slowest worker), and with the machine's own cores,
  T1_cpu / max(parent, slowest worker, (parent + workers) / cores): on a shared or busy
  machine the wall ratio falls below these, the accounting does not.

Setting `PROFILE=DIR` writes cProfile dumps of the parent's 2-worker read and of one worker's
tasks there instead (`python -m pstats DIR/parent.prof`).
"""

from __future__ import annotations

import argparse
import cProfile
import os
import resource
import statistics
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import adapters.base as base
from adapters.argoverse1 import Argoverse1Adapter

TICKS_PER_S = os.sysconf("SC_CLK_TCK")


def _cpu_s(who: int) -> float:
    usage = resource.getrusage(who)
    return usage.ru_utime + usage.ru_stime


class _ChildCpu:
    """The CPU seconds of each child of this process, sampled from /proc every `period_s`
    while it runs (a worker's last few tens of milliseconds may be missed)."""

    def __init__(self, period_s: float = 0.05) -> None:
        self.period_s = period_s
        self.seen: dict[int, float] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def __enter__(self) -> _ChildCpu:
        self._thread.start()
        return self

    def __exit__(self, *_: object) -> None:
        self._stop.set()
        self._thread.join()

    def _children(self) -> list[int]:
        pids: list[int] = []
        for tid in os.listdir("/proc/self/task"):
            try:
                with open(f"/proc/self/task/{tid}/children") as f:
                    pids += [int(p) for p in f.read().split()]
            except OSError:
                continue
        return pids

    def _run(self) -> None:
        while not self._stop.wait(self.period_s):
            for pid in self._children():
                try:
                    with open(f"/proc/{pid}/stat") as f:
                        fields = f.read().rsplit(")", 1)[1].split()
                except OSError:
                    continue
                # fields[11], fields[12]: utime, stime (fields 14 and 15 of proc(5))
                self.seen[pid] = (int(fields[11]) + int(fields[12])) / TICKS_PER_S


@dataclass(frozen=True)
class Read:
    """One read of the split."""

    workers: int
    samples: int
    wall_s: float
    parent_cpu_s: float
    children_cpu_s: float  # exact total over the workers (RUSAGE_CHILDREN)
    per_worker_cpu_s: tuple[float, ...]  # sampled from /proc


def read_once(root: str, split: str, workers: int, consume: Callable[[object], None] | None = None) -> Read:
    """Read the split once with no cache, timing the wall and the CPU of the parent and workers."""
    adapter = Argoverse1Adapter(root, split)
    parent, children = _cpu_s(resource.RUSAGE_SELF), _cpu_s(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    n = 0
    with _ChildCpu() as sampler:
        for sample in adapter.samples(workers, cache=False):
            n += 1
            if consume is not None:
                consume(sample)
    wall = time.perf_counter() - start
    parent = _cpu_s(resource.RUSAGE_SELF) - parent
    children = _cpu_s(resource.RUSAGE_CHILDREN) - children
    per_worker = tuple(sorted(sampler.seen.values(), reverse=True))
    return Read(workers, n, wall, parent, children, per_worker)


def report(reads: list[Read], cores: int) -> str:
    """The medians over the rounds: wall ratio, CPU split and the implied speed-ups."""
    ones = [r for r in reads if r.workers == 1]
    pools = [r for r in reads if r.workers > 1]
    t1 = statistics.median(r.wall_s for r in ones)
    t1_cpu = statistics.median(r.parent_cpu_s for r in ones)
    tn = statistics.median(r.wall_s for r in pools)
    parent = statistics.median(r.parent_cpu_s for r in pools)
    total_workers = statistics.median(r.children_cpu_s for r in pools)
    slowest = statistics.median(max(r.per_worker_cpu_s, default=0.0) for r in pools)
    workers = pools[0].workers
    per_core = t1_cpu / max(parent, slowest)
    on_cores = t1_cpu / max(parent, slowest, (parent + total_workers) / cores)
    return "\n".join(
        [
            f"medians over {len(ones)} + {len(pools)} reads of {ones[0].samples} samples, {cores} cores, "
            f"load average now {os.getloadavg()[0]:.2f}",
            f"1 process: wall {t1:.2f} s, CPU {t1_cpu:.2f} s",
            f"{workers} workers: wall {tn:.2f} s, CPU parent {parent:.2f} s + workers {total_workers:.2f} s "
            f"(slowest worker {slowest:.2f} s, overhead over 1 process {parent + total_workers - t1_cpu:+.2f} s)",
            f"wall ratio {t1 / tn:.2f}x; CPU-implied {per_core:.2f}x with a core per process, "
            f"{on_cores:.2f}x on {cores} cores",
        ]
    )


def main() -> None:
    """Alternate 1-process and pool reads, print each, then the medians (`report`)."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("root")
    parser.add_argument("split", nargs="?", default="val")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    profile_dir = os.environ.get("PROFILE")
    if profile_dir:
        _profile(args.root, args.split, args.workers, profile_dir)
        return
    reads = []
    for _ in range(args.rounds):
        for workers in (1, args.workers):
            r = read_once(args.root, args.split, workers)
            reads.append(r)
            split = " + ".join(f"{c:.2f}" for c in r.per_worker_cpu_s)
            print(
                f"{r.workers} worker(s): {r.samples} samples, wall {r.wall_s:.2f} s, CPU parent "
                f"{r.parent_cpu_s:.2f} s, workers {r.children_cpu_s:.2f} s ({split or '-'})",
                flush=True,
            )
    print(report(reads, os.cpu_count() or 1))


def _profile(root: str, split: str, workers: int, out: str) -> None:
    """cProfile dumps of the parent's pool read (`parent.prof`) and of each worker's tasks
    (`worker-<pid>.prof`, through the pool's reader `adapters.base._read_scenes`)."""
    global _PROFILE_DIR
    os.makedirs(out, exist_ok=True)
    _PROFILE_DIR = out
    read_scenes = base._read_scenes
    profiler = cProfile.Profile()

    base._read_scenes = _profiled_read  # type: ignore[assignment]
    try:
        profiler.enable()
        n = sum(1 for _ in Argoverse1Adapter(root, split).samples(workers, cache=False))
        profiler.disable()
    finally:
        base._read_scenes = read_scenes
    profiler.dump_stats(os.path.join(out, "parent.prof"))
    print(f"{n} samples; profiles in {out}")


_PROFILE_DIR = ""
_WORKER_PROFILE: cProfile.Profile | None = None
_READ_SCENES = base._read_scenes


def _profiled_read(scene_ids: list[str]) -> object:
    """In a pool worker: the pool's reader under this worker's profile, dumped after each task
    (the pool ends its workers without a hook)."""
    global _WORKER_PROFILE
    if _WORKER_PROFILE is None:
        _WORKER_PROFILE = cProfile.Profile()
    _WORKER_PROFILE.enable()
    try:
        return _READ_SCENES(scene_ids)
    finally:
        _WORKER_PROFILE.disable()
        _WORKER_PROFILE.dump_stats(os.path.join(_PROFILE_DIR, f"worker-{os.getpid()}.prof"))


if __name__ == "__main__":
    main()
