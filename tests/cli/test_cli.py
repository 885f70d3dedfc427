"""The CLI: --help everywhere, JSON outputs, and one-line errors with exit status 2."""

import json
import pickle
import shutil
import subprocess
import sys

import numpy as np
import pytest

from bench.cli.main import build_parser, main


def run(args, capsys):
    code = main(args)
    out, err = capsys.readouterr()
    return code, out, err


@pytest.mark.parametrize("argv", [[], ["data"], ["data", "generate"], ["data", "summary"], ["eval"], ["table", "main"]])
def test_help_everywhere(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        build_parser().parse_args([*argv, "--help"])
    assert exc.value.code == 0
    assert "usage: trajset-bench" in capsys.readouterr().out


def test_python_dash_m_bench():
    out = subprocess.run([sys.executable, "-m", "bench", "--help"], capture_output=True, text=True, check=True).stdout
    assert "trajset-bench" in out


@pytest.mark.parametrize("dataset", ["nuscenes", "argoverse1", "argoverse2"])
def test_summary_and_eval_json(dataset, embedded_root, capsys):
    code, out, _ = run(["data", "summary", "--dataset", dataset, "--json"], capsys)
    summary = json.loads(out)
    assert code == 0 and {"dataset", "split", "samples", "hz", "history_steps", "future_steps"} <= set(summary)
    code, out, _ = run(["eval", "--dataset", dataset, "--method", "cv", "--json"], capsys)
    metrics = json.loads(out)
    assert code == 0 and {"minADE_1", "minADE_5", "minADE_10", "minFDE_1", "MissRate_5_2", "samples"} <= set(metrics)
    assert metrics["samples"] == summary["samples"]


def write_submission(path, adapter, tweak=None):
    from baselines.constant_velocity import ConstantVelocity

    samples = list(adapter)
    pred = ConstantVelocity(adapter.protocol).predict(samples)
    records = [
        {
            "instance": s.agent_id,
            "sample": s.frame_id,
            "prediction": pred.trajectories[i].tolist(),
            "probabilities": [1.0],
        }
        for i, s in enumerate(samples)
    ]
    if tweak:
        tweak(records)
    path.write_text(json.dumps(records))


def test_submission_scores_like_the_method(embedded_root, tmp_path, capsys):
    from bench.datasets import open_dataset

    adapter = open_dataset("nuscenes", None, "mini_val")
    write_submission(tmp_path / "sub.json", adapter)
    _, out, _ = run(
        ["eval", "--dataset", "nuscenes", "--split", "mini_val", "--submission", str(tmp_path / "sub.json"), "--json"],
        capsys,
    )
    _, ref, _ = run(["eval", "--dataset", "nuscenes", "--split", "mini_val", "--method", "cv", "--json"], capsys)
    a, b = json.loads(out), json.loads(ref)
    assert a["samples"] == b["samples"] and a["minADE_1"] == pytest.approx(b["minADE_1"], abs=1e-9)


def one_line_error(capsys, args, *needles):
    code, out, err = run(args, capsys)
    assert code == 2, (out, err)
    assert err.count("\n") == 1 and err.startswith("trajset-bench: error:"), err
    for n in needles:
        assert n in err, err
    return err


def nan_tweak(records):
    records[0]["prediction"][0][3][0] = float("nan")


def shape_tweak(records):
    records[0]["prediction"] = records[0]["prediction"][0][:5]


def prob_tweak(records):
    records[0]["probabilities"] = [0.7]


@pytest.mark.parametrize(
    ("tweak", "needle"), [(nan_tweak, "NaN"), (shape_tweak, "expected prediction"), (prob_tweak, "sum to 0.7")]
)
def test_bad_submissions(tweak, needle, embedded_root, tmp_path, capsys):
    from bench.datasets import open_dataset

    adapter = open_dataset("nuscenes", None, "mini_val")
    write_submission(tmp_path / "bad.json", adapter, tweak)
    one_line_error(
        capsys,
        ["eval", "--dataset", "nuscenes", "--split", "mini_val", "--submission", str(tmp_path / "bad.json")],
        "bad.json",
        needle,
    )


def test_missing_dataroot(capsys, tmp_path):
    one_line_error(
        capsys,
        ["data", "summary", "--dataset", "argoverse1", "--dataroot", str(tmp_path / "nope")],
        "argoverse1",
        "nope",
        "does not exist",
    )


def test_missing_nuscenes_version(embedded_root, capsys):
    one_line_error(
        capsys,
        [
            "data",
            "summary",
            "--dataset",
            "nuscenes",
            "--dataroot",
            str(embedded_root / "nuscenes"),
            "--version",
            "v1.0-trainval",
        ],
        "nuscenes",
        "v1.0-trainval",
        "not here",
    )


def test_truncated_nuscenes_table(embedded_root, tmp_path, capsys):
    root = tmp_path / "ns"
    shutil.copytree(embedded_root / "nuscenes", root)
    table = root / "v1.0-mini" / "sample_annotation.json"
    table.write_text(table.read_text()[:1000])
    one_line_error(
        capsys,
        ["data", "summary", "--dataset", "nuscenes", "--dataroot", str(root)],
        "sample_annotation.json",
        "malformed JSON",
    )


def test_non_numeric_csv(embedded_root, tmp_path, capsys):
    root = tmp_path / "av1"
    shutil.copytree(embedded_root / "argoverse1" / "val", root / "val")
    victim = sorted((root / "val" / "data").glob("*.csv"))[0]
    lines = victim.read_text().splitlines()
    parts = lines[3].split(",")
    parts[3] = "abc"
    lines[3] = ",".join(parts)
    victim.write_text("\n".join(lines) + "\n")
    one_line_error(
        capsys,
        ["eval", "--dataset", "argoverse1", "--dataroot", str(root), "--method", "cv"],
        victim.name,
        "non-numeric X",
        "argoverse1",
    )


def test_truncated_parquet(embedded_root, tmp_path, capsys):
    root = tmp_path / "av2"
    shutil.copytree(embedded_root / "argoverse2" / "val", root / "val")
    victim = sorted((root / "val").glob("*/scenario_*.parquet"))[0]
    victim.write_bytes(victim.read_bytes()[:200])
    one_line_error(
        capsys,
        ["eval", "--dataset", "argoverse2", "--dataroot", str(root), "--method", "cv"],
        victim.name,
        "unreadable scenario parquet",
    )


class Exploit:
    def __reduce__(self):
        return (print, ("owned",))


def test_malicious_pickle_refused(tmp_path, capsys):
    with (tmp_path / "sd_nuscenes_v1.0-mini_scene-0061.pkl").open("wb") as fh:
        pickle.dump({"metadata": {}, "tracks": {"a": Exploit()}}, fh)
    err = one_line_error(
        capsys,
        ["eval", "--dataset", "scenarionet", "--dataroot", str(tmp_path), "--method", "cv"],
        "builtins.print",
        "refused",
    )
    assert "owned" not in err


def test_safe_pickle_admits_numpy(tmp_path):
    from bench.core.safe_pickle import safe_load_pickle

    obj = {"a": np.arange(3.0), "b": [1, "x", (2.5,)]}
    with (tmp_path / "ok.pkl").open("wb") as fh:
        pickle.dump(obj, fh)
    loaded = safe_load_pickle(tmp_path / "ok.pkl")
    assert loaded["b"] == [1, "x", (2.5,)] and np.array_equal(loaded["a"], obj["a"])


def test_missing_map_is_clear(embedded_root, tmp_path):
    from adapters.argoverse1 import Argoverse1Adapter
    from bench.core.errors import MissingMapError
    from bench.core.schema import MapRef

    adapter = Argoverse1Adapter(embedded_root / "argoverse1", "val")
    with pytest.raises(MissingMapError, match="map file for PIT is missing"):
        adapter.load_map(MapRef("argoverse1", str(tmp_path), "PIT"))


def test_unknown_method_and_dataset(capsys):
    for argv in (
        ["eval", "--dataset", "nuscenes", "--method", "nope"],
        ["eval", "--dataset", "nope", "--method", "cv"],
    ):
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert "invalid choice" in err and err.count("\n") == 1 and err.startswith("trajset-bench: error:")
    from bench.core.errors import UnknownNameError
    from bench.core.registry import get_method

    with pytest.raises(UnknownNameError, match="known: cv, physics_oracle"):
        get_method("nope")


def test_core_imports_without_torch_or_devkits():
    code = (
        "import sys, bench.core.schema, bench.core.metrics, bench.core.geometry, bench.core.protocols, bench.core.registry, bench.core.kinematics, "
        "bench.evaluation.harness, bench.paper.tables, bench.cli.main, bench.inputs.raster, bench.inputs.mapcanvas, bench.inputs.trajsets, bench.inputs.feature_cache, "
        "bench.core.drivable; bad = [m for m in ('torch', 'nuscenes', 'av2') if m in sys.modules]; "
        "assert not bad, bad"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


@pytest.mark.parametrize(("flag", "expected"), [((), "cached"), (("--inputs", "streamed"), "streamed")])
def test_train_inputs_option_reaches_the_config(flag, expected, tmp_path, monkeypatch):
    import bench.training

    seen = {}

    def record(config, out, **kwargs):
        seen["inputs"] = config.inputs
        return {"epochs": 0, "final_loss": 0.0, "samples_per_s": 0.0, "weights_origin": "seeded random init"}

    monkeypatch.setattr(bench.training, "train_run", record)
    assert main(["train", "--config", "covernet_cpu", "--out", str(tmp_path / "run"), *flag]) == 0
    assert seen["inputs"] == expected


def test_train_inputs_option_refuses_unknown_modes(capsys):
    with pytest.raises(SystemExit):
        build_parser().parse_args(["train", "--config", "covernet_cpu", "--inputs", "raw"])
    assert "invalid choice: 'raw'" in capsys.readouterr().err
