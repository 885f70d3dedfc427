"""Dispatch a table's missing runs: here (`inline`), as local processes or SLURM jobs (submitit).

The run store's key is the unit of work: each missing run is one job, a `RunJob` that calls
`bench.training.store.ensure_run` for one config, under the run's lock (`store.run_lock`), so
two jobs, or two tables, never train one run. When every job has finished, the caller builds
its table from the store exactly as after inline training: the launcher changes where a run
trains, never what it computes.

- `local`: `submitit.LocalExecutor`, at most `jobs` processes at once, each on CPUs // jobs
  torch threads (like `store.ensure_runs`).
- `slurm`: `submitit.SlurmExecutor`, one sbatch job per run (a job array), with the partition,
  GPUs, CPUs, time and memory of a `Launcher`. A job of several GPUs runs `torchrun --standalone
  --nproc_per_node G -m bench.training.launch` inside its allocation (one node, one task).

A job SLURM preempts or times out is requeued (`RunJob` is `submitit.helpers.Checkpointable`);
the rerun resumes the run from its last epoch checkpoint, as `ensure_run` resumes any
interrupted run. A failed job is reported on one line naming its log files.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any, Final, Literal, get_args

import submitit
from submitit.helpers import Checkpointable
from submitit.slurm.slurm import _make_sbatch_string

from bench.core.errors import BenchError
from bench.training.store import ensure_run, ensure_runs, is_complete, run_dir_for, run_lock, store_dir
from methods.config import TrainConfig, config_from_dict

LauncherKind = Literal["inline", "local", "slurm"]
LAUNCHERS: Final[tuple[str, ...]] = get_args(LauncherKind)
# LocalExecutor kills a job after `timeout_min` (2 minutes by default): a local run has no limit
# worth the name, so a week.
LOCAL_TIMEOUT_MIN: Final = 7 * 24 * 60
POLL_S: Final = 0.5


@dataclass(frozen=True)
class Launcher:
    """Where a table's missing runs train.

    Attributes:
        kind: `inline` (this process, `--jobs` at once: `store.ensure_runs`), `local`
            (submitit's LocalExecutor) or `slurm` (SlurmExecutor).
        logs: submitit's folder (pickled jobs, `<job id>_0_log.out/err`); None: the cache's
            `launch/` (`$TRAJSET_BENCH_CACHE/launch`). On SLURM it must be on a filesystem
            the nodes share.
        partition, account, qos, constraint: sbatch's options of those names (None: the
            cluster's default).
        gpus_per_job: GPUs of one job's node (SLURM `--gpus-per-node`); above 1 the job runs
            torchrun with one process per GPU.
        cpus_per_job: CPUs of the job (`--cpus-per-task`; None: the cluster's default).
        time_min: wall-clock limit of one job, minutes (`--time`); a job that reaches it is
            requeued and resumes from its checkpoint.
        mem_gb: memory of the job's node, GB (`--mem`; None: the cluster's default).
        setup: shell lines the sbatch script runs first (`module load`, activating a venv).
    """

    kind: LauncherKind = "inline"
    logs: Path | None = None
    partition: str | None = None
    account: str | None = None
    qos: str | None = None
    constraint: str | None = None
    gpus_per_job: int = 1
    cpus_per_job: int | None = None
    time_min: int = 24 * 60
    mem_gb: float | None = None
    setup: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if self.kind not in LAUNCHERS:
            raise BenchError(f"launcher {self.kind!r}: expected one of {', '.join(LAUNCHERS)}")
        positive: dict[str, float | None] = {
            "gpus_per_job": self.gpus_per_job,
            "cpus_per_job": self.cpus_per_job,
            "time_min": self.time_min,
            "mem_gb": self.mem_gb,
        }
        for name, value in positive.items():
            if value is not None and (isinstance(value, bool) or value <= 0):
                raise BenchError(f"launcher {name} must be a positive number; got {value!r}")
        for name in ("gpus_per_job", "cpus_per_job", "time_min"):
            value = getattr(self, name)
            if value is not None and not isinstance(value, int):
                raise BenchError(f"launcher {name} must be a whole number; got {value!r}")
        if not all(isinstance(line, str) for line in self.setup):
            raise BenchError("launcher setup must be a list of shell lines (strings)")
        if self.kind != "slurm":
            given = [f.name for f in fields(self) if f.name in SLURM_FIELDS and getattr(self, f.name) != f.default]
            if given:
                raise BenchError(f"{', '.join(given)}: SLURM options, for --launcher slurm only (got {self.kind})")

    def log_folder(self) -> Path:
        """The submitit folder of this launcher's jobs, `%j` (the job id) a subfolder."""
        if self.logs is not None:
            return Path(self.logs)
        base = Path(os.environ.get("TRAJSET_BENCH_CACHE", Path.home() / ".cache" / "trajset-bench"))
        return base / "launch"


SLURM_FIELDS: Final = frozenset(
    {"partition", "account", "qos", "constraint", "gpus_per_job", "cpus_per_job", "time_min", "mem_gb", "setup"}
)


def read_launcher_config(path: Path) -> dict[str, Any]:
    """The fields of a launcher config file: a JSON or TOML (`.toml`) object whose keys are
    `Launcher`'s fields (`kind`, `partition`, `gpus_per_job`, `time_min`, ...); an unreadable
    file or an unknown key is refused on one line."""
    try:
        text = Path(path).read_text(encoding="utf-8")
        data: Any = tomllib.loads(text) if Path(path).suffix == ".toml" else json.loads(text)
    except (OSError, ValueError) as exc:
        raise BenchError(f"launcher config {path}: {str(exc).splitlines()[0]}") from None
    if not isinstance(data, dict):
        raise BenchError(f"launcher config {path}: expected an object of launcher fields")
    known = [f.name for f in fields(Launcher)]
    unknown = sorted(set(data) - set(known))
    if unknown:
        raise BenchError(f"launcher config {path}: unknown key {unknown[0]!r}; known: {', '.join(known)}")
    if "setup" in data:
        if not isinstance(data["setup"], list):
            raise BenchError(f"launcher config {path}: setup must be a list of shell lines")
        data["setup"] = tuple(data["setup"])
    if "logs" in data:
        data["logs"] = Path(data["logs"])
    return data


def make_launcher(config_file: Path | None = None, **given: Any) -> Launcher:
    """A launcher from a config file's fields (`read_launcher_config`), overridden by the
    `given` ones that are not None (the command line's options)."""
    values = read_launcher_config(config_file) if config_file is not None else {}
    values.update({k: v for k, v in given.items() if v is not None})
    return Launcher(**values)


def slurm_parameters(
    launcher: Launcher, *, name: str = "trajset-run", array_parallelism: int | None = None
) -> dict[str, Any]:
    """The sbatch parameters of `launcher`, named as `submitit.SlurmExecutor.update_parameters`
    takes them: one node, one task (torchrun starts the per-GPU processes), the launcher's
    partition, GPUs, CPUs, time and memory, and a USR2 signal 120 s before the time limit so
    submitit requeues the job (`RunJob.checkpoint`)."""
    params: dict[str, Any] = {
        "job_name": name,
        "nodes": 1,
        "ntasks_per_node": 1,
        "gpus_per_node": launcher.gpus_per_job,
        "time": launcher.time_min,
        "signal_delay_s": 120,
    }
    optional = {
        "partition": launcher.partition,
        "account": launcher.account,
        "qos": launcher.qos,
        "constraint": launcher.constraint,
        "cpus_per_task": launcher.cpus_per_job,
        "mem": None if launcher.mem_gb is None else f"{launcher.mem_gb:g}GB",
        "setup": list(launcher.setup) or None,
        "array_parallelism": array_parallelism,
    }
    params.update({k: v for k, v in optional.items() if v is not None})
    return params


def sbatch_script(launcher: Launcher, command: str = "python -u -m submitit.core._submit FOLDER") -> str:
    """The sbatch script submitit writes for one job of `launcher` (what `--launcher slurm`
    submits), built without a cluster: the check that the parameters are sbatch's own."""
    return _make_sbatch_string(command=command, folder=str(launcher.log_folder() / "%j"), **slurm_parameters(launcher))


def make_executor(launcher: Launcher, *, jobs: int = 1) -> submitit.Executor:
    """The submitit executor of a `local` or `slurm` launcher (SLURM: on a machine with `srun`)."""
    folder = launcher.log_folder() / "%j"
    if launcher.kind == "local":
        local = submitit.LocalExecutor(folder=folder)
        local.update_parameters(timeout_min=LOCAL_TIMEOUT_MIN)
        return local
    if launcher.kind == "slurm":
        try:
            slurm = submitit.SlurmExecutor(folder=folder)
        except RuntimeError as exc:
            raise BenchError(f"--launcher slurm: {exc}") from None
        slurm.update_parameters(**slurm_parameters(launcher, array_parallelism=jobs if jobs > 1 else None))
        return slurm
    raise BenchError(f"launcher {launcher.kind!r} has no executor: it trains in this process")


@dataclass(frozen=True)
class RunJob(Checkpointable):
    """One job: train (or find) the run of `config` on `dataroot` in `store`.

    Picklable (configs are frozen dataclasses), so submitit ships it to a process or a node.
    `threads` sets torch's intra-op threads (None: torch's default). With `gpus` above 1 it
    holds the run's lock and runs torchrun with one process per GPU; each rank calls
    `ensure_run` (`python -m bench.training.launch CONFIG_JSON ...`).
    """

    config: TrainConfig
    dataroot: str | None
    store: Path
    threads: int | None = None
    gpus: int = 1
    device: str = "auto"

    def __call__(self) -> str:
        """Train the run if the store lacks it; returns its folder."""
        if self.gpus <= 1:
            import torch  # the job's process is fresh: torch loads here, not in the dispatcher

            if self.threads is not None:
                torch.set_num_threads(self.threads)
            return str(ensure_run(self.config, self.dataroot, store=self.store, device=self.device))
        run_dir = run_dir_for(self.config, self.dataroot, self.store)
        with run_lock(run_dir):
            if not is_complete(run_dir):
                subprocess.run(torchrun_command(self, self.gpus), check=True)
        return str(run_dir)


def torchrun_command(job: RunJob, gpus: int) -> list[str]:
    """The torchrun command over one node of `gpus` processes, each calling this module's `main`."""
    return [
        sys.executable,
        "-m",
        "torch.distributed.run",
        "--standalone",
        f"--nproc_per_node={gpus}",
        "-m",
        "bench.training.launch",
        job.config.to_json(),
        str(job.store),
        *([job.dataroot] if job.dataroot is not None else []),
    ]


def missing_runs(
    pending: Sequence[tuple[TrainConfig, str | Path | None]], store: Path | None
) -> list[tuple[TrainConfig, str | Path | None]]:
    """The (config, dataroot) of `pending` whose run the store lacks, once each, in order."""
    by_folder = {run_dir_for(c, r, store): (c, r) for c, r in pending}
    return [job for folder, job in by_folder.items() if not is_complete(folder)]


def _failure(job: submitit.Job[Any], config: TrainConfig, exc: BaseException) -> str:
    """One line: which run failed, the exception's last line, and the job's log files."""
    lines = [line.strip() for line in str(exc).splitlines() if line.strip()]
    # submitit's message: a header, the job's traceback between two rules of dashes, then the log
    # paths; the reason is the traceback's last line
    rules = [i for i, line in enumerate(lines) if line and set(line) == {"-"}]
    trace = lines[rules[0] + 1 : rules[1]] if len(rules) >= 2 else lines
    reason = trace[-1] if trace else type(exc).__name__
    return f"run {config.name} (seed {config.seed}) failed in job {job.job_id}: {reason}; log: {job.paths.stderr}"


def launch_runs(
    pending: Sequence[tuple[TrainConfig, str | Path | None]],
    *,
    store: Path | None = None,
    launcher: Launcher | None = None,
    jobs: int = 1,
    progress: bool = False,
    device: str = "auto",
) -> None:
    """Train every run of `pending` (config, dataroot) that the store lacks, on `device`
    (`auto`: each job's GPU when it has one), through `launcher` (None or inline:
    `store.ensure_runs`, `jobs` at once), and wait for them.

    `local` runs at most `jobs` jobs at once; `slurm` submits one job array (at most `jobs`
    running at once when `jobs` > 1). Any failed job raises one `BenchError` line naming
    every failed run and its log file."""
    if launcher is None or launcher.kind == "inline":
        ensure_runs(pending, store=store, jobs=jobs, progress=progress, device=device)
        return
    missing = missing_runs(pending, store)
    if not missing:
        return
    root = Path(store) if store is not None else store_dir()
    executor = make_executor(launcher, jobs=jobs)
    if launcher.kind == "local":
        threads = max(1, len(os.sched_getaffinity(0)) // max(1, jobs))
        work = [RunJob(c, None if r is None else str(r), root, threads=threads, device=device) for c, r in missing]
        submitted = _run_local(executor, work, max(1, jobs), progress)
    else:
        work = [
            RunJob(c, None if r is None else str(r), root, gpus=launcher.gpus_per_job, device=device)
            for c, r in missing
        ]
        with executor.batch():
            handles = [executor.submit(job) for job in work]
        if progress:
            print(f"submitted {len(handles)} SLURM jobs; logs in {launcher.log_folder()}", file=sys.stderr)
        submitted = list(zip(handles, work, strict=True))
    failures = []
    for done, (handle, job) in enumerate(submitted, 1):
        try:
            path = Path(handle.result())
        except Exception as exc:  # noqa: BLE001 - every failed job is reported, then the batch fails
            failures.append(_failure(handle, job.config, exc))
            continue
        if progress:
            print(f"trained {path.name} ({done}/{len(submitted)})", file=sys.stderr, flush=True)
    if failures:
        raise BenchError(f"{len(failures)} of {len(submitted)} runs failed: " + " | ".join(failures))


def _run_local(
    executor: submitit.Executor, work: Sequence[RunJob], jobs: int, progress: bool
) -> list[tuple[submitit.Job[Any], RunJob]]:
    """Submit `work` to a LocalExecutor, at most `jobs` running at once; returns every
    (job, work) once all have finished (a failure is read by the caller)."""
    queue = list(work)
    running: list[tuple[submitit.Job[Any], RunJob]] = []
    finished: list[tuple[submitit.Job[Any], RunJob]] = []
    try:
        while queue or running:
            while queue and len(running) < jobs:
                job = queue.pop(0)
                running.append((executor.submit(job), job))
            time.sleep(POLL_S)
            done = [pair[0].done() for pair in running]  # once each: a job may finish between two looks
            finished.extend(pair for pair, is_done in zip(running, done, strict=True) if is_done)
            running = [pair for pair, is_done in zip(running, done, strict=True) if not is_done]
    except BaseException:
        for handle, _ in running:
            handle.cancel(check=False)
        raise
    return finished


def main(argv: Sequence[str] | None = None) -> int:
    """One torchrun rank of a multi-GPU `RunJob`: `CONFIG_JSON STORE [DATAROOT]`."""
    args = list(sys.argv[1:] if argv is None else argv)
    if len(args) not in (2, 3):
        print("usage: python -m bench.training.launch CONFIG_JSON STORE [DATAROOT]", file=sys.stderr)
        return 2
    config = config_from_dict(json.loads(args[0]), complete=True)
    ensure_run(config, args[2] if len(args) == 3 else None, store=Path(args[1]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
