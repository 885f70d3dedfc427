"""The run store: every trained model a table needs, trained once and found again.

A run is keyed by a hash of the resolved config, the data's identity and the code version
(`bench.core.provenance.code_version`). `ensure_run(config)` returns the run folder, training it
only when no complete run with that key exists (an interrupted one is resumed from its
checkpoint), so two tables that share a model train it once and rebuilding a CSV never
retrains. A complete run's `run.json` records its provenance: key, config hash, code
version, git SHA, package versions, dataset, dataroot, splits, sample counts, seed, date.

The store lives in `$TRAJSET_BENCH_RUNS`, else `$TRAJSET_BENCH_CACHE/runs` (default
`~/.cache/trajset-bench/runs`); each run folder carries the suite's `run` marker.

The key is the unit of work: `ensure_run` trains under an exclusive `fcntl.flock` on
`<store>/.locks/<key>.lock`, so two processes (two `--jobs`, two cluster jobs, two tables)
never train one run; the second waits, then finds the run complete and reuses it. The
kernel drops the lock when its holder dies, so a killed job leaves no stale lock.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import sys
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any, Final

from bench.core.atomic import write_text_atomic
from bench.core.jsonio import read_json_object
from bench.core.locks import exclusive_lock
from bench.core.provenance import code_version, provenance
from bench.core.validate import dumps_strict
from methods.config import TrainConfig

RUNS_ENV: Final = "TRAJSET_BENCH_RUNS"


def store_dir() -> Path:
    """The run store folder (see the module docstring)."""
    if env := os.environ.get(RUNS_ENV):
        return Path(env)
    base = Path(os.environ.get("TRAJSET_BENCH_CACHE", Path.home() / ".cache" / "trajset-bench"))
    return base / "runs"


def config_hash(config: TrainConfig) -> str:
    """16 hex digits of SHA-256 over the config's canonical JSON."""
    return hashlib.sha256(config.to_json().encode()).hexdigest()[:16]


def data_identity(dataset: str, dataroot: str | Path | None) -> dict[str, Any]:
    """What identifies a run's data: the embedded generator's version and seed, or the
    real dataroot's resolved path."""
    if dataroot is None:
        from adapters.synthetic.generate import GENERATOR_VERSION

        return {"dataset": dataset, "data": "embedded", "generator_version": GENERATOR_VERSION, "seed": 0}
    return {"dataset": dataset, "data": "real", "dataroot": str(Path(dataroot).expanduser().resolve())}


def run_key(config: TrainConfig, dataroot: str | Path | None) -> str:
    """16 hex digits identifying (config, data, code)."""
    ident = {"config": config_hash(config), "data": data_identity(config.dataset, dataroot), "code": code_version()}
    return hashlib.sha256(json.dumps(ident, sort_keys=True).encode()).hexdigest()[:16]


def run_dir_for(config: TrainConfig, dataroot: str | Path | None, store: Path | None = None) -> Path:
    """`<store>/<config name>-<dataset>-seed<seed>-<key>`."""
    root = store if store is not None else store_dir()
    return root / f"{config.name}-{config.dataset}-seed{config.seed}-{run_key(config, dataroot)}"


def is_complete(run_dir: Path) -> bool:
    """Whether `run_dir` holds a finished run recorded by `ensure_run`."""
    from bench.training.rundir import RunDir

    run = RunDir(run_dir)
    if not run.final.is_file() or not run.meta.is_file():
        return False
    try:
        return read_json_object(run.meta, what="run metadata").get("complete") is True
    except Exception:  # noqa: BLE001 - an unreadable record means: not complete, train again
        return False


LOCKS_DIR: Final = ".locks"


def lock_path(run_dir: Path) -> Path:
    """`<store>/.locks/<key>.lock`: the lock file of the run in `run_dir` (its key is the
    folder name's last part)."""
    return run_dir.parent / LOCKS_DIR / f"{run_dir.name.rsplit('-', 1)[-1]}.lock"


@contextlib.contextmanager
def run_lock(run_dir: Path) -> Iterator[None]:
    """Hold the exclusive lock of the run in `run_dir` for the body, waiting for another
    holder to finish. Under torchrun (WORLD_SIZE > 1) the ranks take none: the process
    that started torchrun holds it (`bench.training.launch`), and one rank waiting on a lock
    another rank holds would stall the collectives."""
    if int(os.environ.get("WORLD_SIZE", "1")) > 1:
        yield
        return
    with exclusive_lock(lock_path(run_dir)):
        yield


def ensure_run(
    config: TrainConfig,
    dataroot: str | Path | None = None,
    *,
    store: Path | None = None,
    progress: bool = False,
    device: str = "auto",
) -> Path:
    """The folder of the complete run of `config` on `dataroot` (None: the embedded dataset),
    trained now (on `device`) only when the store has none; an interrupted one is resumed. It
    trains under the run's lock (`run_lock`): a run another process is training is waited for,
    then reused."""
    run_dir = run_dir_for(config, dataroot, store)
    if is_complete(run_dir):
        return run_dir
    with run_lock(run_dir):
        if not is_complete(run_dir):  # trained by the holder we waited for: reuse it
            _train_and_record(config, dataroot, run_dir, progress, device)
    return run_dir


def _train_and_record(
    config: TrainConfig, dataroot: str | Path | None, run_dir: Path, progress: bool, device: str
) -> None:
    """Train (or resume) the run in `run_dir` on `device` and mark its record complete."""
    from bench.training import train_run
    from bench.training.rundir import RunDir

    run = RunDir(run_dir)
    resume = run.checkpoint.is_file()
    summary = train_run(config, run_dir, dataroot=dataroot, resume=resume, progress=progress, device=device)
    if int(os.environ.get("RANK", "0")) == 0:
        from bench.inputs.feature_cache import read_cache_meta

        record = read_json_object(run.meta, what="run metadata")
        samples = {split: int(read_cache_meta(run.features(split))[0]["count"]) for split in ("train", "val")}
        record.update(
            complete=True,
            samples=samples,
            key=run_key(config, dataroot),
            config_hash=config_hash(config),
            data_identity=data_identity(config.dataset, dataroot),
            seed=config.seed,
            weights_origin=summary["weights_origin"],
            epochs=summary["epochs"],
            device=summary["device"],
            **provenance(),
        )
        write_text_atomic(run.meta, dumps_strict(record, indent=1) + "\n")


def _train_in_worker(
    config: TrainConfig, dataroot: str | Path | None, store: Path | None, threads: int, device: str
) -> str:
    import torch

    torch.set_num_threads(threads)
    return str(ensure_run(config, dataroot, store=store, device=device))


def ensure_runs(
    pending: Sequence[tuple[TrainConfig, str | Path | None]],
    *,
    store: Path | None = None,
    jobs: int = 1,
    progress: bool = False,
    device: str = "auto",
) -> None:
    """Train every run of `pending` (config, dataroot) that the store lacks, `jobs` at once,
    on `device`.

    Each of the `jobs` processes (spawned, so no torch state is forked) trains on
    cpus // jobs intra-op threads; the runs are independent folders of the store, so they
    do not meet. Two runs of different thread counts agree to rounding only (ATen reduces in
    another order), like runs on another CPU: within the golden tolerance, not bit for bit.
    With `jobs` 1, or one run to train, they train here, one after the other (`ensure_run`).
    """
    by_folder = {run_dir_for(c, r, store): (c, r) for c, r in pending}
    missing = [job for folder, job in by_folder.items() if not is_complete(folder)]
    if jobs <= 1 or len(missing) <= 1:
        for config, dataroot in missing:
            ensure_run(config, dataroot, store=store, progress=progress, device=device)
        return
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed

    threads = max(1, len(os.sched_getaffinity(0)) // jobs)
    workers = min(jobs, len(missing))
    with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn")) as pool:
        futures = [pool.submit(_train_in_worker, c, r, store, threads, device) for c, r in missing]
        try:
            for done, future in enumerate(as_completed(futures), 1):
                path = Path(future.result())
                if progress:
                    print(f"trained {path.name} ({done}/{len(missing)})", file=sys.stderr, flush=True)
        except BaseException:
            for future in futures:
                future.cancel()
            raise
