"""Devices and precision: `--device` on train, eval, table and compare; learned-run scoring
on the device, in batches; bf16 evaluation against fp32; `python -m bench.gpu_check`.

The CUDA tests skip here with the reason (no GPU on this machine); on a GPU machine they
train and score on the GPU and compare with the CPU."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from bench.cli.main import main
from bench.core.compute import Compute
from bench.core.errors import BenchError
from bench.inputs.feature_cache import FeatureCache
from bench.training import evaluate_run, predict_cache, train_run
from bench.training.device import resolve_device
from bench.training.rundir import RunDir, load_trained
from methods.config import make_config

NO_CUDA = pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA GPU; this machine has none")
# bf16 keeps 8 bits of mantissa (a relative error of 2^-8 = 0.4 %): the probabilities move by
# at most 1e-2 and the displacement metrics by at most the golden floors of a learned row
# (0.05 m, rates 0.03; bench.paper.specs), well inside the seed spread those floors bound.
BF16_PROBABILITY_TOL = 1e-2
BF16_METRES_TOL = 0.05
BF16_RATE_TOL = 0.03


@pytest.fixture(scope="module")
def tiny_run(embedded_root: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A MultiPath run (classification and residual regression) trained one epoch on the CPU."""
    config = make_config("multipath", name="devices", raster="tiny", hidden=64, epochs=1, set_size=16)
    run = tmp_path_factory.mktemp("devices") / "run"
    summary = train_run(config, run, progress=False, device="cpu")
    assert summary["device"] == "cpu"
    return run


def _is_rate(key: str) -> bool:
    return key.startswith(("MissRate", "DAC"))


def test_cpu_device_is_the_default_here_and_bit_identical(tiny_run: Path) -> None:
    default = evaluate_run(tiny_run).metrics
    assert evaluate_run(tiny_run, compute=Compute("cpu", "fp32")).metrics == default
    # another inference batch size gives the same numbers to float rounding
    batched = evaluate_run(tiny_run, compute=Compute("cpu", "fp32", batch_size=7)).metrics
    assert batched.keys() == default.keys()
    assert all(abs(batched[k] - default[k]) < 1e-6 for k in default)


def test_bf16_evaluation_agrees_with_fp32_within_the_stated_tolerance(tiny_run: Path) -> None:
    _, head, trunk, _ = load_trained(tiny_run)
    cache = RunDir(tiny_run).features("val")
    indices = np.arange(len(FeatureCache(cache)))
    fp32 = predict_cache(head, trunk, cache, indices, Compute("cpu", "fp32"))
    bf16 = predict_cache(head, trunk, cache, indices, Compute("cpu", "bf16"))
    moved = np.abs(fp32["probabilities"] - bf16["probabilities"]).max()
    assert 0 < moved <= BF16_PROBABILITY_TOL  # autocast ran (the numbers moved), and not far
    a = evaluate_run(tiny_run, compute=Compute("cpu", "fp32")).metrics
    b = evaluate_run(tiny_run, compute=Compute("cpu", "bf16")).metrics
    for key in a:
        if key.startswith(("minADE", "minFDE", "MissRate", "DAC")):
            assert abs(a[key] - b[key]) <= (BF16_RATE_TOL if _is_rate(key) else BF16_METRES_TOL), key


def test_the_scores_record_their_precision(tiny_run: Path) -> None:
    assert evaluate_run(tiny_run, compute=Compute("cpu", "bf16")).details["precision"] == "bf16"
    assert json.loads(RunDir(tiny_run).metrics("val").read_text())["precision"] == "bf16"


@pytest.mark.skipif(torch.cuda.is_available(), reason="this machine has a GPU: the refusal is for CPU machines")
@pytest.mark.parametrize(
    "argv",
    [
        ["eval", "--device", "cuda", "--dataset", "argoverse1", "--method", "cv"],
        ["train", "--config", "covernet_cpu", "--device", "cuda:0"],
        ["table", "test", "--device", "cuda"],
        ["compare", "--method", "cv", "--table", "test", "--device", "cuda"],
    ],
)
def test_a_gpu_asked_for_without_one_is_one_line_and_exit_2(
    argv: list[str], capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "CUDA is not available" in err[0] and "Traceback" not in err[0]


def test_a_malformed_device_is_a_usage_error(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["eval", "--device", "gpu0", "--dataset", "argoverse1", "--method", "cv"]) == 2
    assert "expected auto, cpu, cuda or cuda:N" in capsys.readouterr().err


def test_resolve_device() -> None:
    assert resolve_device("cpu") == torch.device("cpu")
    if not torch.cuda.is_available():
        assert resolve_device("auto") == torch.device("cpu")
        with pytest.raises(BenchError, match="CUDA is not available"):
            resolve_device("cuda")
    with pytest.raises(ValueError, match="device must be"):
        Compute("tpu")
    with pytest.raises(ValueError, match="precision must be"):
        Compute("cpu", "int8")  # type: ignore[arg-type]


def test_the_trained_run_method_runs_on_the_device(tiny_run: Path, embedded_root: Path) -> None:
    import bench

    data = bench.open_dataset("argoverse1")
    fp32 = bench.evaluate(tiny_run, data, device="cpu", ks=(1, 5))
    bf16 = bench.evaluate(tiny_run, data, device="cpu", precision="bf16", ks=(1, 5))
    assert abs(fp32.metrics["minADE_5"] - bf16.metrics["minADE_5"]) <= BF16_METRES_TOL


def test_gpu_check_records_its_figures(embedded_root: Path, tmp_path: Path) -> None:
    """The check runs anywhere with --device cpu (here on the CPU config, so it is quick) and
    records one JSON object whose figures are positive and finite."""
    from bench.gpu_check import run_check

    record = run_check(
        device_name="cpu",
        precisions=("fp32", "bf16"),
        steps=1,
        warmup=0,
        eval_batch=4,
        streamed_steps=1,
        config_name="covernet_offroad_cpu",
        set_size=16,
    )
    assert record["device"] == "cpu" and record["gpu"] is None
    for key in ("train_step_s", "train_samples_per_s", "eval_samples_per_s"):
        assert set(record[key]) == {"fp32", "bf16"} and all(np.isfinite(v) and v > 0 for v in record[key].values())
    assert record["streamed_samples_per_s"] > 0


def test_gpu_check_command_line_writes_the_record(embedded_root: Path, tmp_path: Path) -> None:
    from bench.gpu_check import main as gpu_check

    out = tmp_path / "gpu_check.json"
    argv = ["--device", "cpu", "--steps", "1", "--warmup", "0", "--eval-batch", "2", "--streamed-steps", "0"]
    assert gpu_check([*argv, "--config", "covernet_cpu", "--precisions", "fp32", "--out", str(out)]) == 0
    assert json.loads(out.read_text())["train_step_s"]["fp32"] > 0
    assert gpu_check([*argv, "--precisions", "int4", "--out", str(out)]) == 2


@NO_CUDA
def test_training_and_scoring_on_the_gpu_agree_with_the_cpu(embedded_root: Path, tmp_path: Path) -> None:
    config = make_config("covernet", name="gpu", raster="tiny", hidden=64, epochs=1)
    run = tmp_path / "run"
    assert train_run(config, run, progress=False, device="cuda")["device"].startswith("cuda")
    cpu = evaluate_run(run, compute=Compute("cpu")).metrics
    gpu = evaluate_run(run, compute=Compute("cuda")).metrics
    assert all(abs(cpu[k] - gpu[k]) <= 1e-3 for k in cpu if k.startswith(("minADE", "minFDE")))


@NO_CUDA
def test_gpu_check_on_the_gpu(embedded_root: Path, tmp_path: Path) -> None:
    from bench.gpu_check import run_check

    record = run_check(device_name="cuda", steps=2, warmup=1, streamed_steps=1)
    assert record["gpu"] and record["train_step_s"]["bf16"] > 0
