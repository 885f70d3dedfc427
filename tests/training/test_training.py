"""The training harness: determinism, resume after a kill mid-epoch, torchrun DDP with gloo
(training and sharded evaluation equal a single process), and CLI errors.

The torchrun and streamed-inputs tests start 5 to 7 processes each (about a minute each on
2 cores) and are `slow`: `tox -e nightly` runs them (`pytest -m slow`); the default suite
keeps the determinism and SIGKILL-resume test."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from tests.reliability.conftest import assert_user_error, run_cli

REPO = Path(__file__).resolve().parents[2]


def config_file(tmp_path: Path, name: str, **fields) -> Path:
    path = tmp_path / f"{name}.json"
    path.write_text(json.dumps({"name": name, "method": "covernet", "raster": "tiny", "hidden": 64, **fields}))
    return path


def cli(args, env=None, check=True):
    full_env = {**os.environ, **(env or {})}
    return subprocess.run(
        [sys.executable, "-m", "bench", *args], capture_output=True, text=True, cwd=REPO, env=full_env, check=check
    )


def killed_cli(at, args):
    """`cli(args)` with the training run SIGKILLed before batch `at` ("epoch:batch")."""
    return subprocess.run(
        [sys.executable, str(REPO / "tests" / "training" / "kill_at_batch.py"), at, *args],
        capture_output=True,
        text=True,
        cwd=REPO,
    )


def final_weights(run: Path) -> dict:
    return torch.load(run / "final.pt", weights_only=True)["model"]


def same_weights(a: dict, b: dict) -> bool:
    return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


def test_same_seed_same_metrics_and_resume_after_kill(embedded_root, tmp_path):
    """A run killed (SIGKILL) in the middle of its second epoch and resumed ends with the very
    weights of an uninterrupted run of the same seed: the determinism check and the resume
    check in one (an undeterministic loop would fail the equality too)."""
    cfg = config_file(tmp_path, "det", epochs=3, offroad_lambda=1.0)
    a, killed = tmp_path / "a", tmp_path / "killed"
    cli(["train", "--config", str(cfg), "--out", str(a)])
    metrics = json.loads(cli(["eval", "--run", str(a), "--json"]).stdout)
    assert 0 <= metrics["DAC_1"] <= 1
    assert (a / "plots" / "loss.png").is_file() and (a / "plots" / "dac_by_rank_val.png").is_file()
    # SIGKILL in the middle of the second epoch, then resume
    died = killed_cli("1:3", ["train", "--config", str(cfg), "--out", str(killed)])
    assert died.returncode == -9 and (killed / "checkpoint.pt").is_file() and not (killed / "final.pt").exists()
    assert torch.load(killed / "checkpoint.pt", weights_only=True)["epoch"] == 0
    refused = cli(["train", "--config", str(cfg), "--out", str(killed)], check=False)
    assert refused.returncode == 2 and "--resume" in refused.stderr
    cli(["train", "--config", str(cfg), "--out", str(killed), "--resume"])
    assert same_weights(final_weights(a), final_weights(killed))
    log = [json.loads(line) for line in (killed / "log.jsonl").read_text().splitlines()]
    assert [r["epoch"] for r in log] == [0, 1, 2] and all(r["samples_per_s"] > 0 for r in log)


def torchrun(args, nproc=2):
    cmd = [
        sys.executable,
        "-m",
        "torch.distributed.run",
        "--nproc_per_node",
        str(nproc),
        "--master_port",
        "29517",
        "-m",
        "bench",
        *args,
    ]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    return subprocess.run(cmd, capture_output=True, text=True, cwd=REPO, env=env, check=True)


@pytest.mark.slow
def test_torchrun_gloo_matches_single_process(embedded_root, tmp_path):
    cfg = config_file(tmp_path, "ddp", epochs=2, method="multipath", set_epsilon_m=None, set_size=8)
    single, double = tmp_path / "single", tmp_path / "double"
    cli(["train", "--config", str(cfg), "--out", str(single)], env={"OMP_NUM_THREADS": "1"})
    torchrun(["train", "--config", str(cfg), "--out", str(double)])
    wa, wb = final_weights(single), final_weights(double)
    assert all(torch.allclose(wa[k], wb[k], atol=1e-5) for k in wa)  # same global batches, summed in another order
    one = json.loads(cli(["eval", "--run", str(single), "--json"]).stdout)
    two = json.loads(cli(["eval", "--run", str(double), "--json"]).stdout)
    assert one["samples"] == two["samples"] == 100
    assert abs(one["minADE_5"] - two["minADE_5"]) < 1e-3
    # evaluation sharded over 2 ranks scores every sample once and gives the single-process numbers
    sharded = torchrun(["eval", "--run-dir", str(single), "--json"])
    lines = [json.loads(line) for line in sharded.stdout.splitlines() if line.startswith("{")]
    assert len(lines) == 1 and lines[0] == one


def test_training_cli_errors(embedded_root, tmp_path, capsys):
    """In this process (`run_cli`): each error is one line and exit 2, before any training."""
    bad = run_cli(["train", "--config", "no_such_config"], capsys)
    assert_user_error(bad, "named configs")
    (tmp_path / "broken.json").write_text('{"name": "x", "epoch": 3}')
    assert_user_error(run_cli(["train", "--config", tmp_path / "broken.json"], capsys), "unknown config keys ['epoch']")
    assert_user_error(run_cli(["eval", "--run", tmp_path], capsys), "not a finished run")


@pytest.mark.realdata
def test_training_on_the_forecasting_sample_is_refused(embedded_root, shared_sample, tmp_path, capsys):
    """The Argoverse 1.1 forecasting sample has no train split (and no maps): one line, exit 2."""
    sample = shared_sample("argoverse1", "forecasting_sample")
    nomap = ["train", "--config", "covernet_cpu", "--dataset", "argoverse1", "--dataroot", sample]
    assert_user_error(run_cli([*nomap, "--out", tmp_path / "nomap"], capsys), f"{sample}: no train split here")


@pytest.mark.slow
def test_streamed_inputs_train_the_cached_weights_and_resume(embedded_root, tmp_path):
    """A run whose items are drawn on the fly in 2 DataLoader workers (map-only pretraining,
    then training with the off-road loss) trains the very weights of the cached run, builds
    no train feature cache, and resumes after a kill to the same weights."""
    fields = dict(epochs=1, map_only_epochs=1, offroad_lambda=1.0, set_epsilon_m=3.0)
    cached = config_file(tmp_path, "cached", **fields)
    streamed = config_file(tmp_path, "streamed", inputs="streamed", workers=2, **fields)
    a, b, killed = tmp_path / "a", tmp_path / "b", tmp_path / "killed"
    cli(["train", "--config", str(cached), "--out", str(a)])
    cli(["train", "--config", str(streamed), "--out", str(b)])
    assert same_weights(final_weights(a), final_weights(b))
    assert (a / "features" / "train").is_dir() and not (b / "features" / "train").exists()
    assert json.loads((b / "config.json").read_text())["inputs"] == "streamed"
    died = killed_cli("1:2", ["train", "--config", str(streamed), "--out", str(killed)])
    assert died.returncode == -9 and torch.load(killed / "checkpoint.pt", weights_only=True)["epoch"] == 0
    cli(["train", "--config", str(streamed), "--out", str(killed), "--resume"])
    assert same_weights(final_weights(b), final_weights(killed))


@pytest.mark.skipif(
    not torch.cuda.is_available() or torch.cuda.device_count() < 2, reason="needs 2 CUDA GPUs; this machine has fewer"
)
def test_torchrun_nccl_trains_on_two_gpus(embedded_root, tmp_path):
    """DDP on GPUs: two ranks, one GPU each (LOCAL_RANK), joined over nccl; the run scores
    within float noise of the same run scored on the CPU."""
    cfg = config_file(tmp_path, "nccl", epochs=1)
    out = tmp_path / "nccl"
    torchrun(["train", "--config", str(cfg), "--out", str(out), "--device", "cuda"])
    sharded = torchrun(["eval", "--run-dir", str(out), "--json", "--device", "cuda"]).stdout.splitlines()
    gpu = next(json.loads(line) for line in sharded if line.startswith("{"))
    cpu = json.loads(cli(["eval", "--run", str(out), "--json", "--device", "cpu"]).stdout)
    assert abs(gpu["minADE_5"] - cpu["minADE_5"]) <= 1e-3
