"""`cache du` and `cache gc`: what the shared caches and the run store hold on disk, and
reclaiming it.

What is counted: the shared feature caches (`$TRAJSET_BENCH_CACHE/features`,
`bench.inputs.shared_features`), the parsed-sample caches (`$TRAJSET_BENCH_CACHE/samples`) and
the run store (`--runs`, default `bench.training.store.store_dir`). Sizes are the disk blocks
of each file, counted once per inode and without following links (a run's feature view links
to a shared cache and costs only its labels), as `du` counts them.

`cache gc` removes only what the suite created (`bench.core.outputs`): a shared feature cache
(a folder carrying the `feature_cache` marker) not used for `--older-than` days (its lock file's
time, `shared_features.touch_used`) and not being built (its lock is free), the temporaries of
dead writers on this host (`bench.core.atomic.sweep_dead_temporaries`), and, unless
`--keep-runs`, the run folders (`run` marker) of the store not touched for as long. With
`--keep-runs` the runs stay, and so does every shared cache a run's view links to. Anything
without the suite's marker is left alone and listed as such.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import re
import shutil
import time
from collections.abc import Iterator
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Final

from bench.cli.options import float_in, run_store_path
from bench.core.atomic import HOST, sweep_dead_temporaries
from bench.core.locks import try_lock
from bench.core.outputs import MARKER_NAME, read_marker
from bench.core.sample_cache import cache_root
from bench.inputs.shared_features import features_root, lock_path

DAY_S: Final = 86400.0
_TEMPORARY = re.compile(r"^\.(?P<name>.+)\.(?:tmp|old)-(?P<host>[A-Za-z0-9]+)-(?P<pid>\d+)-")


@dataclass(frozen=True)
class Entry:
    """One folder the suite keeps: `kind` (`shared_features`, `samples`, `run`, `temporary`,
    `foreign`), its path, bytes on disk, last use (Unix seconds) and, for a shared cache,
    how many runs of the store link to it."""

    kind: str
    path: str
    bytes: int
    last_used: float
    runs_using: int = 0


def disk_bytes(path: Path, seen: set[tuple[int, int]] | None = None) -> int:
    """Bytes on disk (512-byte blocks) of `path` and everything under it, links not followed
    and each inode counted once within `seen`."""
    seen = set() if seen is None else seen
    total = 0
    stack = [path]
    while stack:
        p = stack.pop()
        try:
            st = p.lstat()
        except OSError:
            continue
        if (st.st_dev, st.st_ino) in seen:
            continue
        seen.add((st.st_dev, st.st_ino))
        total += st.st_blocks * 512
        if p.is_dir() and not p.is_symlink():
            with contextlib.suppress(OSError):
                stack.extend(p.iterdir())
    return total


def _mtime(path: Path) -> float:
    try:
        return path.lstat().st_mtime
    except OSError:
        return 0.0


def _run_last_used(run: Path) -> float:
    """The newest modification time of a run folder's top-level entries (metrics are written
    on every evaluation, checkpoints on every epoch)."""
    with contextlib.suppress(OSError):
        return max([_mtime(run), *(_mtime(p) for p in run.iterdir())])
    return _mtime(run)


def _linked_caches(run: Path) -> set[str]:
    """The shared caches (resolved paths) that the feature views of `run` link to."""
    out: set[str] = set()
    with contextlib.suppress(OSError):
        for view in (run / "features").iterdir():
            for f in view.iterdir():
                if f.is_symlink():
                    out.add(str(Path(os.readlink(f)).parent))
    return out


def _temporary(entry: Path) -> Entry | None:
    if _TEMPORARY.match(entry.name) is None:
        return None
    return Entry("temporary", str(entry), disk_bytes(entry), _mtime(entry))


def scan(runs: Path) -> list[Entry]:
    """Every folder the suite keeps under the shared caches and the run store `runs`."""
    seen: set[tuple[int, int]] = set()
    users: dict[str, int] = {}
    entries: list[Entry] = []
    run_entries: list[Entry] = []
    if runs.is_dir():
        for run in sorted(runs.iterdir()):
            if (tmp := _temporary(run)) is not None:
                run_entries.append(tmp)
            elif run.is_dir() and read_marker(run) == "run":
                for cache in _linked_caches(run):
                    users[cache] = users.get(cache, 0) + 1
                run_entries.append(Entry("run", str(run), disk_bytes(run, seen), _run_last_used(run)))
            elif run.name != MARKER_NAME and not run.name.endswith(".lock"):
                run_entries.append(Entry("foreign", str(run), disk_bytes(run, seen), _mtime(run)))
    root = features_root()
    if root.is_dir():
        for folder in sorted(root.iterdir()):
            if folder.name.endswith(".lock"):
                continue
            if (tmp := _temporary(folder)) is not None:
                entries.append(tmp)
            elif folder.is_dir() and read_marker(folder) == "feature_cache":
                last = max(_mtime(lock_path(folder)), _mtime(folder))
                used = users.get(str(folder.resolve()), 0)
                entries.append(Entry("shared_features", str(folder), disk_bytes(folder, seen), last, used))
            else:
                entries.append(Entry("foreign", str(folder), disk_bytes(folder, seen), _mtime(folder)))
    samples = cache_root()
    if samples.is_dir():
        entries.append(Entry("samples", str(samples), disk_bytes(samples, seen), _mtime(samples)))
    return entries + run_entries


def human(n: float) -> str:
    """Bytes as `du -h` writes them (1024-based): 512, 3.4K, 35M, 19G."""
    for unit in ("", "K", "M", "G", "T"):
        if n < 1024 or unit == "T":
            return f"{n:.0f}{unit}" if unit == "" or n >= 10 else f"{n:.1f}{unit}"
        n /= 1024
    return f"{n:.0f}T"


def _age_days(entry: Entry, now: float) -> float:
    return (now - entry.last_used) / DAY_S


def cmd_du(args: argparse.Namespace) -> int:
    """`cache du`: one line per shared cache, temporary and run, and the totals."""
    runs = args.runs if args.runs is not None else _store_dir()
    entries = scan(runs)
    now = time.time()
    totals: dict[str, int] = {}
    for e in entries:
        totals[e.kind] = totals.get(e.kind, 0) + e.bytes
    if args.json:
        doc = {
            "features_root": str(features_root()),
            "runs": str(runs),
            "entries": [asdict(e) for e in entries],
            "totals": totals,
            "total": sum(totals.values()),
        }
        print(json.dumps(doc, indent=1))
        return 0
    for e in entries:
        used = f", used by {e.runs_using} run(s)" if e.kind == "shared_features" else ""
        print(f"{human(e.bytes):>7}  {e.kind:<15} {e.path}  (last used {_age_days(e, now):.1f} days ago{used})")
    for kind, n in sorted(totals.items()):
        print(f"{human(n):>7}  total {kind}")
    print(f"{human(sum(totals.values())):>7}  total (shared caches {features_root()}, run store {runs})")
    return 0


@contextlib.contextmanager
def _free_lock(folder: Path) -> Iterator[bool]:
    """Whether the shared cache's lock could be taken now (held for the body): a cache being
    built or repaired is not removed."""
    path = lock_path(folder)
    if not path.exists():
        yield True
        return
    with try_lock(path) as held:
        yield held


def _dead_temporary(entry: Entry) -> bool:
    match = _TEMPORARY.match(Path(entry.path).name)
    if match is None or match["host"] != HOST:
        return False
    try:
        os.kill(int(match["pid"]), 0)
    except ProcessLookupError:
        return True
    except PermissionError:
        return False
    return False


def cmd_gc(args: argparse.Namespace) -> int:
    """`cache gc`: remove what the suite created and nothing has used for `--older-than` days."""
    runs = args.runs if args.runs is not None else _store_dir()
    entries = scan(runs)
    now = time.time()
    removed: list[Entry] = []
    kept_foreign: list[Entry] = []
    for e in entries:
        path = Path(e.path)
        if e.kind == "foreign":
            kept_foreign.append(e)
            continue
        if e.kind == "temporary":
            if not _dead_temporary(e):
                continue
            if not args.dry_run:
                match = _TEMPORARY.match(path.name)
                assert match is not None  # _dead_temporary matched it
                sweep_dead_temporaries(path.with_name(match["name"]))
            removed.append(e)
            continue
        if e.kind == "samples" or _age_days(e, now) < args.older_than:
            continue
        if e.kind == "run" and args.keep_runs:
            continue
        if e.kind == "shared_features" and args.keep_runs and e.runs_using:
            continue
        if e.kind == "shared_features":
            with _free_lock(path) as free:
                if not free:
                    continue
                if not args.dry_run:
                    shutil.rmtree(path)
            if not args.dry_run:
                lock_path(path).unlink(missing_ok=True)
        elif not args.dry_run:
            shutil.rmtree(path)
        removed.append(e)
    _remove_orphan_locks(now, args)
    freed = sum(e.bytes for e in removed)
    verb = "would remove" if args.dry_run else "removed"
    if args.json:
        doc = {
            "dry_run": args.dry_run,
            "removed": [asdict(e) for e in removed],
            "bytes": freed,
            "not_ours": [e.path for e in kept_foreign],
        }
        print(json.dumps(doc, indent=1))
        return 0
    for e in removed:
        print(f"{verb} {e.kind} {e.path} ({human(e.bytes)})")
    for e in kept_foreign:
        print(f"left alone (not created by trajset-bench): {e.path}")
    print(f"{verb} {len(removed)} folder(s), {human(freed)}")
    return 0


def _remove_orphan_locks(now: float, args: argparse.Namespace) -> None:
    """Remove the lock files (empty) of shared caches that are gone, unused as long and not
    held: what a killed first build or an earlier `gc` leaves."""
    root = features_root()
    if args.dry_run or not root.is_dir():
        return
    for lock in root.glob("*.lock"):
        folder = lock.with_name(lock.name[: -len(".lock")])
        if folder.exists() or (now - _mtime(lock)) / DAY_S < args.older_than:
            continue
        with _free_lock(folder) as free:
            if free:
                lock.unlink(missing_ok=True)


def _store_dir() -> Path:
    from bench.training.store import store_dir  # the training stack (torch) only when no --runs

    return store_dir()


def add_parser(sub: Any) -> None:
    """Add `cache du` and `cache gc` to the subcommands `sub`."""
    cache = sub.add_parser("cache", help="disk used by the shared caches and the run store, and reclaiming it")
    cache_sub = cache.add_subparsers(dest="cache_command", required=True)
    runs_help = "run store (default $TRAJSET_BENCH_RUNS or $TRAJSET_BENCH_CACHE/runs)"
    du = cache_sub.add_parser("du", help="what each shared cache, each run and the run store use on disk")
    du.add_argument("--runs", type=run_store_path, default=None, help=runs_help)
    du.add_argument("--json", action="store_true", help="print JSON (bytes, last use in Unix seconds)")
    du.set_defaults(func=cmd_du)
    gc = cache_sub.add_parser(
        "gc", help="remove shared caches, dead temporaries and runs unused for --older-than days (only the suite's)"
    )
    gc.add_argument("--runs", type=run_store_path, default=None, help=runs_help)
    gc.add_argument(
        "--older-than",
        type=float_in(0.0, 1e6, low_open=False, unit=" days"),
        default=30.0,
        metavar="DAYS",
        help="remove what was last used more than DAYS ago (default 30; 0: everything the suite made)",
    )
    gc.add_argument(
        "--keep-runs",
        action="store_true",
        help="keep every run of the store, and every shared cache that one of them links to",
    )
    gc.add_argument("--dry-run", action="store_true", help="list what would be removed; remove nothing")
    gc.add_argument("--json", action="store_true", help="print JSON")
    gc.set_defaults(func=cmd_gc)
