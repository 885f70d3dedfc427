"""Launchers: runs trained as submitit jobs equal the inline runs bit for bit, a killed job
resumes to the uninterrupted result, a failed job names its log, one run trains once under
its key's lock, and the SLURM parameters are sbatch's own (checked without a cluster)."""

from __future__ import annotations

import fcntl
import functools
import json
import os
import signal
import threading
import time
from dataclasses import dataclass, replace
from pathlib import Path

import pytest
import torch
from submitit import SlurmExecutor

import bench.training
import bench.training.store
from bench.core.errors import BenchError
from bench.training.launch import (
    Launcher,
    RunJob,
    launch_runs,
    make_executor,
    make_launcher,
    read_launcher_config,
    sbatch_script,
    slurm_parameters,
    torchrun_command,
)
from bench.training.store import _train_and_record, ensure_runs, is_complete, lock_path, run_dir_for, run_lock
from methods.config import config_from_dict, make_config

TINY = make_config("covernet", name="launch-test", raster="tiny", hidden=64, epochs=1, set_epsilon_m=3.0)
TINY_MP = make_config("multipath", name="launch-test-mp", raster="tiny", hidden=64, epochs=1, set_size=8)


def _weights(run: Path) -> dict[str, torch.Tensor]:
    """The model's tensors of a run's final weights."""
    state = torch.load(run / "final.pt", map_location="cpu", weights_only=True)
    return dict(state["model"])


def _same_weights(a: Path, b: Path) -> None:
    wa, wb = _weights(a), _weights(b)
    assert wa.keys() == wb.keys() and wa
    for name in wa:
        assert torch.equal(wa[name], wb[name]), name


def test_local_executor_runs_equal_inline_runs(embedded_root, tmp_path):
    pending = [(TINY, None), (TINY_MP, None)]
    ensure_runs(pending, store=tmp_path / "inline")
    launch_runs(pending, store=tmp_path / "local", launcher=Launcher("local", logs=tmp_path / "logs"), jobs=2)
    for config, _ in pending:
        local = run_dir_for(config, None, tmp_path / "local")
        assert is_complete(local)
        _same_weights(run_dir_for(config, None, tmp_path / "inline"), local)
    assert list((tmp_path / "logs").glob("*/*_log.out")), "each job leaves submitit's log"


def _kill_at(epoch: int, batch: int, at_epoch: int, at_batch: int) -> None:
    if (at_epoch, at_batch) == (epoch, batch):
        os.kill(os.getpid(), signal.SIGKILL)


@dataclass(frozen=True)
class KilledJob(RunJob):
    """A `RunJob` whose training process is SIGKILLed before batch `at` (epoch, batch)."""

    at: tuple[int, int] = (1, 1)

    def __call__(self) -> str:
        hook = functools.partial(_kill_at, *self.at)
        bench.training.train_run = functools.partial(bench.training.train_run, on_batch=hook)
        return super().__call__()


def test_a_killed_job_relaunched_gives_the_uninterrupted_run(embedded_root, tmp_path, monkeypatch):
    # the job's process unpickles KilledJob from this module, by name
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(Path(__file__).parent), os.environ.get("PYTHONPATH", "")]))
    config = replace(TINY, epochs=2)
    launcher = Launcher("local", logs=tmp_path / "logs")
    job = make_executor(launcher).submit(KilledJob(config, None, tmp_path / "local", threads=1))
    with pytest.raises(Exception, match="(?i)killed|signal|failed"):
        job.result()
    run = run_dir_for(config, None, tmp_path / "local")
    assert not is_complete(run) and (run / "checkpoint.pt").is_file(), "killed after epoch 0's checkpoint"
    launch_runs([(config, None)], store=tmp_path / "local", launcher=launcher, jobs=1)
    assert is_complete(run)
    ensure_runs([(config, None)], store=tmp_path / "inline")
    _same_weights(run_dir_for(config, None, tmp_path / "inline"), run)


def test_a_failed_job_is_one_line_naming_its_log(embedded_root, tmp_path):
    missing = tmp_path / "no-such-data"
    with pytest.raises(BenchError) as caught:
        launch_runs([(TINY, missing)], store=tmp_path / "runs", launcher=Launcher("local", logs=tmp_path / "logs"))
    message = str(caught.value)
    assert "\n" not in message and "1 of 1 runs failed" in message and "launch-test" in message
    assert "dataroot does not exist" in message, "the reason is the traceback's last line"
    log = Path(message.rsplit("log: ", 1)[1])
    assert log.is_file() and log.name.endswith("_log.err")


def test_a_run_another_process_holds_is_waited_for_then_reused(embedded_root, tmp_path, monkeypatch):
    store = tmp_path / "runs"
    run = run_dir_for(TINY, None, store)
    calls = []
    real = bench.training.train_run
    monkeypatch.setattr(bench.training, "train_run", lambda *a, **k: calls.append(a) or real(*a, **k))
    result: list[Path] = []
    lock = lock_path(run)
    lock.parent.mkdir(parents=True)
    with lock.open("a") as handle:
        fcntl.flock(handle, fcntl.LOCK_EX)  # another process's lock: a separate open file
        waiter = threading.Thread(target=lambda: result.append(bench.training.store.ensure_run(TINY, store=store)))
        waiter.start()
        time.sleep(1.0)
        assert waiter.is_alive() and not result, "ensure_run waits for the holder"
        _train_and_record(TINY, None, run, False, "cpu")  # the holder trains it
        fcntl.flock(handle, fcntl.LOCK_UN)
    waiter.join(60)
    assert result == [run] and len(calls) == 1, "the waiter reuses the run: trained once"


def test_run_lock_is_skipped_inside_torchrun(tmp_path, monkeypatch):
    run = tmp_path / "runs" / "x-argoverse1-seed0-0123456789abcdef"
    monkeypatch.setenv("WORLD_SIZE", "2")
    with run_lock(run):
        assert not lock_path(run).exists()
    monkeypatch.delenv("WORLD_SIZE")
    with run_lock(run):
        assert lock_path(run) == tmp_path / "runs" / ".locks" / "0123456789abcdef.lock" and lock_path(run).is_file()


def test_slurm_parameters_are_sbatch_ones_checked_without_a_cluster(tmp_path):
    launcher = Launcher(
        "slurm",
        logs=tmp_path / "logs",
        partition="gpu",
        account="proj",
        gpus_per_job=4,
        cpus_per_job=32,
        time_min=600,
        mem_gb=64,
        setup=("module load cuda",),
    )
    params = slurm_parameters(launcher)
    assert set(params) <= SlurmExecutor._valid_parameters(), "every key is one update_parameters takes"
    script = sbatch_script(launcher)
    for line in (
        "#SBATCH --partition=gpu",
        "#SBATCH --account=proj",
        "#SBATCH --gpus-per-node=4",
        "#SBATCH --cpus-per-task=32",
        "#SBATCH --time=600",
        "#SBATCH --mem=64GB",
        "#SBATCH --nodes=1",
        "#SBATCH --ntasks-per-node=1",
        "#SBATCH --signal=USR2@120",
        "module load cuda",
    ):
        assert line in script, line
    assert str(tmp_path / "logs" / "%j") in script
    if not SlurmExecutor.affinity() > 0:  # no srun here: refused on one line, before any job
        with pytest.raises(BenchError, match="srun"):
            make_executor(launcher)


def test_a_multi_gpu_job_runs_torchrun_whose_ranks_read_the_same_config(tmp_path):
    command = torchrun_command(RunJob(TINY_MP, None, tmp_path), 4)
    assert command[1:6] == ["-m", "torch.distributed.run", "--standalone", "--nproc_per_node=4", "-m"]
    assert command[6] == "bench.training.launch" and command[-1] == str(tmp_path)
    assert config_from_dict(json.loads(command[7]), complete=True) == TINY_MP


def test_launcher_options_are_checked_up_front(tmp_path):
    with pytest.raises(BenchError, match="SLURM options, for --launcher slurm only"):
        Launcher("local", partition="gpu")
    with pytest.raises(BenchError, match="gpus_per_job must be a positive"):
        Launcher("slurm", gpus_per_job=0)
    with pytest.raises(BenchError, match="time_min must be a whole"):
        Launcher("slurm", time_min=1.5)  # type: ignore[arg-type]
    with pytest.raises(BenchError, match="expected one of inline, local, slurm"):
        Launcher("pbs")  # type: ignore[arg-type]
    toml = tmp_path / "cluster.toml"
    toml.write_text('kind = "slurm"\npartition = "a100"\ngpus_per_job = 4\nsetup = ["source venv/bin/activate"]\n')
    launcher = make_launcher(toml, partition="h100", time_min=None)
    assert (launcher.kind, launcher.partition, launcher.gpus_per_job) == ("slurm", "h100", 4)
    assert launcher.setup == ("source venv/bin/activate",)
    bad = tmp_path / "bad.json"
    bad.write_text('{"kind": "slurm", "gpus": 4}')
    with pytest.raises(BenchError, match="unknown key 'gpus'; known: kind, logs"):
        read_launcher_config(bad)
    bad.write_text("{not json")
    with pytest.raises(BenchError, match="bad.json"):
        read_launcher_config(bad)
