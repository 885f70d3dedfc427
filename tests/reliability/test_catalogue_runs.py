"""Catalogue (issue 8): files the suite writes itself and the training configs.

`train` with bad configs and bad --out locations, `train --resume` on damaged checkpoints,
`eval --run` on folders that are not runs or hold corrupt files, `sets info` and
`features build --set` on damaged set files. Every case runs the CLI in-process and
asserts the catalogue guarantees (tests/reliability/conftest.py): exit 2 with one line
naming the file (or option) at fault, no traceback, no NaN / inf printed, and a Snapshot
proving the run folder or the user's folder is untouched and nothing partial is left.

One small finished run (CoverNet, tiny rasters, one epoch on embedded Argoverse 1) is
trained once per module; each case corrupts a copy of only the files it needs, and links
the (read-only) feature caches it does not corrupt.
"""

from __future__ import annotations

import io
import json
import pickle
import shutil
from collections.abc import Callable
from contextlib import redirect_stderr, redirect_stdout
from pathlib import Path
from typing import Any, Literal, get_args, get_origin

import numpy as np
import pytest
import torch

from bench.cli.main import main
from bench.core.outputs import MARKER_NAME, write_marker
from tests.reliability.conftest import Snapshot, assert_success, assert_user_error, copy_tree

TINY: dict[str, Any] = {"name": "catalogue", "method": "covernet", "raster": "tiny", "hidden": 64, "epochs": 1}
RUN_FILES = ("config.json", "run.json", "set.npz", "final.pt", "checkpoint.pt", "log.jsonl", MARKER_NAME)


@pytest.fixture(autouse=True)
def _torch_determinism_restored():
    """`train` switches torch to deterministic algorithms in this process; put it back."""
    before = torch.are_deterministic_algorithms_enabled()
    yield
    torch.use_deterministic_algorithms(before)


@pytest.fixture(scope="module")
def finished(embedded_root: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """One trained run (`config`: its config file, `run`: the run folder), built once."""
    root = tmp_path_factory.mktemp("catalogue-run")
    config = root / "tiny.json"
    config.write_text(json.dumps(TINY))
    run = root / "run"
    deterministic = torch.are_deterministic_algorithms_enabled()
    with redirect_stdout(io.StringIO()), redirect_stderr(io.StringIO()) as err:
        code = main(["train", "--config", str(config), "--out", str(run)])
    torch.use_deterministic_algorithms(deterministic)
    assert code == 0, err.getvalue()
    return {"config": config, "run": run}


@pytest.fixture(scope="module")
def av1_copy(embedded_root: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A private copy of the embedded Argoverse 1 data, to pass as --dataroot."""
    return copy_tree(embedded_root / "argoverse1", tmp_path_factory.mktemp("av1") / "argoverse1")


def copy_run(src: Path, dst: Path, copy_features: tuple[str, ...] = ()) -> Path:
    """The run's top-level files copied; the feature splits in `copy_features` copied, the
    others linked (they are only read)."""
    dst.mkdir(parents=True)
    for name in RUN_FILES:
        shutil.copy2(src / name, dst / name)
    (dst / "features").mkdir()
    for split in ("train", "val"):
        if split in copy_features:
            shutil.copytree(src / "features" / split, dst / "features" / split)
        else:
            (dst / "features" / split).symlink_to(src / "features" / split)
    return dst


# ---------------------------------------------------------------- corruptions


def truncate(path: Path, keep: float = 0.5) -> None:
    """Cut `path` to the fraction `keep` of its bytes (at least one byte removed)."""
    data = path.read_bytes()
    path.write_bytes(data[: min(len(data) - 1, int(len(data) * keep))])


def edit_json(path: Path, edit: Callable[[Any], Any]) -> None:
    path.write_text(json.dumps(edit(json.loads(path.read_text()))))


def without(*keys: str) -> Callable[[Any], Any]:
    return lambda obj: {k: v for k, v in obj.items() if k not in keys}


def with_values(**values: Any) -> Callable[[Any], Any]:
    return lambda obj: {**obj, **values}


def edit_checkpoint(path: Path, edit: Callable[[dict[str, Any]], Any]) -> None:
    torch.save(edit(torch.load(path, weights_only=True)), path)


def sliced_output(state: dict[str, Any]) -> dict[str, Any]:
    """Weights of another config: an output layer with 5 rows instead of |K|."""
    model = dict(state["model"])
    model["output.weight"], model["output.bias"] = model["output.weight"][:5], model["output.bias"][:5]
    return {**state, "model": model}


def nan_weights(state: dict[str, Any]) -> dict[str, Any]:
    model = dict(state["model"])
    model["hidden.weight"] = torch.full_like(model["hidden.weight"], float("nan"))
    return {**state, "model": model}


# ---------------------------------------------------------------- eval --run


EVAL_CASES = [
    pytest.param("config.json", lambda p: truncate(p), ("config.json", "truncated"), id="eval-config-truncated"),
    pytest.param(
        "config.json", lambda p: p.write_text("[1, 2]"), ("config.json", "not an object"), id="eval-config-not-object"
    ),
    pytest.param("config.json", lambda p: p.write_text(""), ("config.json", "empty"), id="eval-config-empty"),
    pytest.param(
        "config.json",
        lambda p: edit_json(p, without("epochs", "lr")),
        ("config.json", "lacks keys epochs, lr"),
        id="eval-config-missing-keys",
    ),
    pytest.param(
        "config.json",
        lambda p: edit_json(p, with_values(hidden="64")),
        ("config.json", "'hidden'", "integer"),
        id="eval-config-wrong-type",
    ),
    pytest.param(
        "config.json",
        lambda p: edit_json(p, with_values(method="resnet")),
        ("config.json", "'method'"),
        id="eval-config-unknown-method",
    ),
    pytest.param(
        "config.json", lambda p: p.write_bytes(b'{"name": "\xff"}'), ("config.json", "UTF-8"), id="eval-config-not-utf8"
    ),
    pytest.param("run.json", lambda p: truncate(p), ("run.json", "truncated"), id="eval-runjson-truncated"),
    pytest.param(
        "run.json",
        lambda p: edit_json(p, without("dataroot")),
        ("run.json", "lacks key dataroot"),
        id="eval-runjson-missing-key",
    ),
    pytest.param(
        "run.json",
        lambda p: edit_json(p, with_values(val_split=3)),
        ("run.json", "val_split"),
        id="eval-runjson-wrong-type",
    ),
    pytest.param(
        "run.json", lambda p: p.write_text('"argoverse1"'), ("run.json", "not an object"), id="eval-runjson-not-object"
    ),
    pytest.param("final.pt", lambda p: truncate(p), ("final.pt", "truncated"), id="eval-final-truncated"),
    pytest.param("final.pt", lambda p: truncate(p, 0.01), ("final.pt", "truncated"), id="eval-final-truncated-head"),
    pytest.param(
        "final.pt",
        lambda p: edit_checkpoint(p, sliced_output),
        ("final.pt", "do not fit", "output.weight"),
        id="eval-final-other-config",
    ),
    pytest.param(
        "final.pt",
        lambda p: edit_checkpoint(p, without("model")),
        ("final.pt", "lacks key model"),
        id="eval-final-missing-key",
    ),
    pytest.param(
        "final.pt",
        lambda p: edit_checkpoint(p, nan_weights),
        ("final.pt", "hidden.weight", "NaN"),
        id="eval-final-nan-weights",
    ),
    pytest.param(
        "final.pt",
        lambda p: torch.save([1, 2, 3], p),
        ("final.pt", "not a trajset-bench"),
        id="eval-final-not-checkpoint",
    ),
    pytest.param("set.npz", lambda p: truncate(p), ("set.npz", "truncated"), id="eval-set-truncated"),
    pytest.param(
        "log.jsonl",
        lambda p: p.write_text(p.read_text() + '{"epoch": 1, "lo'),
        ("log.jsonl", "training log line 2"),
        id="eval-log-truncated-line",
    ),
    pytest.param(
        "features/val/meta.json",
        lambda p: truncate(p),
        ("val/meta.json", "truncated"),
        id="eval-features-meta-truncated",
    ),
    pytest.param(
        "features/val/meta.json",
        lambda p: edit_json(p, without("count")),
        ("val/meta.json", "lacks key count"),
        id="eval-features-meta-missing-key",
    ),
    pytest.param(
        "features/val/meta.json",
        lambda p: edit_json(p, with_values(count="100")),
        ("val/meta.json", "count", "integer"),
        id="eval-features-meta-wrong-type",
    ),
    pytest.param(
        "features/val/meta.json",
        lambda p: p.unlink(),
        ("val/meta.json", "not a feature cache"),
        id="eval-features-meta-missing",
    ),
    pytest.param(
        "features/val/keys.json",
        lambda p: truncate(p),
        ("val/keys.json", "truncated"),
        id="eval-features-keys-truncated",
    ),
    pytest.param(
        "features/val/keys.json",
        lambda p: edit_json(p, lambda keys: keys[:-1]),
        ("val/keys.json", "entries, expected 100"),
        id="eval-features-keys-short",
    ),
    pytest.param(
        "features/val/keys.json",
        lambda p: edit_json(p, lambda keys: {"keys": keys}),
        ("val/keys.json", "not an array"),
        id="eval-features-keys-not-list",
    ),
    pytest.param(
        "features/val/map_refs.json",
        lambda p: edit_json(p, lambda refs: [{"kind": 1}] + refs[1:]),
        ("val/map_refs.json", "map reference 0"),
        id="eval-features-maprefs-bad-entry",
    ),
    pytest.param(
        "features/val/rasters.u8",
        lambda p: truncate(p),
        ("val/rasters.u8", "bytes"),
        id="eval-features-rasters-truncated",
    ),
]


@pytest.mark.parametrize(
    ("target", "corrupt", "needles"), [c for c in EVAL_CASES if not c.values[0].startswith("features/")]
)
def test_eval_run_corrupt_file(target, corrupt, needles, finished, tmp_path, cli):
    copy = copy_run(finished["run"], tmp_path / "run")
    corrupt(copy / target)
    snap = Snapshot(copy)
    assert_user_error(cli(["eval", "--run", copy]), *needles)
    snap.assert_unchanged()


@pytest.mark.parametrize(
    ("target", "corrupt", "needles"), [c for c in EVAL_CASES if c.values[0].startswith("features/")]
)
def test_eval_run_rebuilds_a_damaged_feature_cache(target, corrupt, needles, finished, tmp_path, cli):
    """A run's feature cache is the suite's own cache (issue 19): a damaged one is never read.
    `eval --run` says so on one line naming the file, rebuilds it from the run's data, and
    prints the numbers of the intact run."""
    intact = cli(["eval", "--run", finished["run"], "--json"])
    assert_success(intact)
    copy = copy_run(finished["run"], tmp_path / "run", copy_features=("val",))
    corrupt(copy / target)
    again = cli(["eval", "--run", copy, "--json"])
    assert_success(again)
    assert json.loads(again.out) == json.loads(intact.out)
    notes = again.err.strip().splitlines()
    assert len(notes) == 1 and notes[0].startswith("trajset-bench: note:") and "rebuilding" in notes[0]
    assert all(str(n) in notes[0] for n in needles[:1])
    assert cli(["eval", "--run", copy, "--json"]).err == ""  # rebuilt: intact now


def user_folder(tmp: Path) -> Path:
    (tmp / "mine").mkdir()
    (tmp / "mine" / "notes.txt").write_text("my notes\n")
    return tmp / "mine"


def foreign_run(tmp: Path) -> Path:
    """A folder with a config.json but no weights (a run that never finished)."""
    (tmp / "half").mkdir()
    (tmp / "half" / "config.json").write_text(json.dumps(TINY))
    return tmp / "half"


def a_file(tmp: Path) -> Path:
    (tmp / "run.txt").write_text("not a folder\n")
    return tmp / "run.txt"


@pytest.mark.parametrize(
    ("make", "needles"),
    [
        pytest.param(lambda tmp: tmp / "absent", ("absent", "not a finished run"), id="eval-run-absent"),
        pytest.param(lambda tmp: tmp, ("config.json", "not a finished run"), id="eval-run-empty-folder"),
        pytest.param(user_folder, ("mine", "config.json is missing"), id="eval-run-user-folder"),
        pytest.param(foreign_run, ("half", "run.json is missing"), id="eval-run-unfinished"),
        pytest.param(a_file, ("run.txt", "is a file"), id="eval-run-is-a-file"),
    ],
)
def test_eval_run_not_a_run(make, needles, tmp_path, cli):
    target = make(tmp_path)
    snap = Snapshot(tmp_path)
    assert_user_error(cli(["eval", "--run", target]), *needles)
    snap.assert_unchanged()


def test_pristine_copy_evaluates(finished, tmp_path, cli):
    """The control for the cases above: the same copy, uncorrupted, scores."""
    copy = copy_run(finished["run"], tmp_path / "run")
    result = cli(["eval", "--run", copy, "--json"])
    assert_success(result)
    assert json.loads(result.out)["samples"] == 100 and (copy / "metrics_val.json").is_file()


# ---------------------------------------------------------------- train --resume


RESUME_CASES = [
    pytest.param("checkpoint.pt", lambda p: truncate(p), ("checkpoint.pt", "truncated"), id="resume-ckpt-truncated"),
    pytest.param(
        "checkpoint.pt", lambda p: truncate(p, 0.9), ("checkpoint.pt", "truncated"), id="resume-ckpt-truncated-tail"
    ),
    pytest.param(
        "checkpoint.pt",
        lambda p: edit_checkpoint(p, without("optimizer")),
        ("checkpoint.pt", "lacks key optimizer"),
        id="resume-ckpt-missing-optimizer",
    ),
    pytest.param(
        "checkpoint.pt",
        lambda p: edit_checkpoint(p, without("epoch", "history")),
        ("checkpoint.pt", "lacks keys epoch, history"),
        id="resume-ckpt-missing-keys",
    ),
    pytest.param(
        "checkpoint.pt",
        lambda p: edit_checkpoint(p, with_values(epoch="0")),
        ("checkpoint.pt", "epoch", "integer"),
        id="resume-ckpt-epoch-string",
    ),
    pytest.param(
        "checkpoint.pt",
        lambda p: edit_checkpoint(p, with_values(history="[{")),
        ("checkpoint.pt", "history"),
        id="resume-ckpt-history-truncated",
    ),
    pytest.param(
        "checkpoint.pt",
        lambda p: edit_checkpoint(p, with_values(format=99)),
        ("checkpoint.pt", "format 99"),
        id="resume-ckpt-other-format",
    ),
    pytest.param(
        "checkpoint.pt",
        lambda p: torch.save({"a": 1}, p),
        ("checkpoint.pt", "not a trajset-bench"),
        id="resume-ckpt-foreign-dict",
    ),
    pytest.param(
        "checkpoint.pt",
        lambda p: edit_checkpoint(p, nan_weights),
        ("checkpoint.pt", "NaN"),
        id="resume-ckpt-nan-weights",
    ),
    pytest.param(
        "checkpoint.pt",
        lambda p: edit_checkpoint(p, sliced_output),
        ("checkpoint.pt", "do not fit", "output.bias"),
        id="resume-ckpt-other-config",
    ),
    pytest.param(
        "checkpoint.pt",
        lambda p: edit_checkpoint(p, with_values(optimizer={"state": {}, "param_groups": []})),
        ("checkpoint.pt", "optimizer state"),
        id="resume-ckpt-optimizer-mismatch",
    ),
    pytest.param("config.json", lambda p: truncate(p), ("config.json", "truncated"), id="resume-config-truncated"),
    pytest.param(
        "config.json",
        lambda p: edit_json(p, with_values(epochs=7)),
        ("config.json", "different config"),
        id="resume-config-differs",
    ),
    pytest.param("set.npz", lambda p: truncate(p), ("set.npz", "truncated"), id="resume-set-truncated"),
]


@pytest.mark.parametrize(("target", "corrupt", "needles"), RESUME_CASES)
def test_resume_damaged_run(target, corrupt, needles, finished, tmp_path, cli):
    copy = copy_run(finished["run"], tmp_path / "run")
    corrupt(copy / target)
    snap = Snapshot(copy)
    assert_user_error(cli(["train", "--config", finished["config"], "--out", copy, "--resume"]), *needles)
    snap.assert_unchanged()


def test_config_classes_match_the_heads():
    """Each learned method's config class says whether it has a set exactly as its head
    does, and is the class `make_config` builds for that method."""
    from bench.core.registry import LEARNED, get_learned
    from methods.config import config_class, make_config

    for method in LEARNED:
        head = get_learned(method)
        assert config_class(method).needs_set == head.needs_set, method
        assert type(make_config(method)) is head.config_class, method


def test_pristine_copy_resumes(finished, tmp_path, cli):
    """The control: the finished run, resumed, only rewrites final.pt with the same weights."""
    copy = copy_run(finished["run"], tmp_path / "run")
    assert_success(cli(["train", "--config", finished["config"], "--out", copy, "--resume"]))
    a = torch.load(copy / "final.pt", weights_only=True)["model"]
    b = torch.load(finished["run"] / "final.pt", weights_only=True)["model"]
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


# ---------------------------------------------------------------- train: configs


def literal_fields() -> list[tuple[str, tuple[str, ...]]]:
    """Every field typed as a Literal of CoverNet's config (the shared base, the set fields
    and CoverNet's own; read from the annotations, so a new choice field is covered without
    editing this list)."""
    from methods.config import _unwrap, config_class, field_hints

    out = []
    for name, hint in field_hints(config_class("covernet")).items():
        base = _unwrap(hint)[0]
        if get_origin(base) is Literal:
            out.append((name, get_args(base)))
    return out


LITERAL_CASES = [
    pytest.param({name: "no_such_" + name}, (f"'{name}'", "must be one of", names[0]), id=f"config-{name}-unknown-name")
    for name, names in literal_fields()
]

VALUE_CASES = [
    pytest.param({"lr": "1e-3"}, ("'lr'", "finite number", "'1e-3'"), id="config-lr-string"),
    pytest.param({"lr": 0}, ("'lr'", "> 0"), id="config-lr-zero"),
    pytest.param({"lr": -0.1}, ("'lr'", "> 0"), id="config-lr-negative"),
    pytest.param({"epochs": 2.5}, ("'epochs'", "integer"), id="config-epochs-float"),
    pytest.param({"epochs": 2.0}, ("'epochs'", "integer"), id="config-epochs-integral-float"),
    pytest.param({"epochs": True}, ("'epochs'", "integer"), id="config-epochs-bool"),
    pytest.param({"epochs": 0}, ("'epochs'", ">= 1"), id="config-epochs-zero"),
    pytest.param({"batch_size": "32"}, ("'batch_size'", "integer"), id="config-batch-string"),
    pytest.param({"batch_size": 0}, ("'batch_size'", ">= 1"), id="config-batch-zero"),
    pytest.param({"train_fraction": 0}, ("'train_fraction'", "(0, 1]"), id="config-fraction-zero"),
    pytest.param({"train_fraction": 1.5}, ("'train_fraction'", "(0, 1]"), id="config-fraction-above-one"),
    pytest.param({"set_epsilon_m": 0}, ("'set_epsilon_m'", "> 0"), id="config-epsilon-zero"),
    pytest.param({"set_epsilon_m": -2}, ("'set_epsilon_m'", "> 0"), id="config-epsilon-negative"),
    pytest.param({"set_size": 0}, ("'set_size'", ">= 1"), id="config-set-size-zero"),
    pytest.param({"hidden": 0}, ("'hidden'", ">= 1"), id="config-hidden-zero"),
    pytest.param({"workers": -1}, ("'workers'", ">= 0"), id="config-workers-negative"),
    pytest.param({"offroad_lambda": -1}, ("'offroad_lambda'", ">= 0"), id="config-lambda-negative"),
    pytest.param({"seed": -1}, ("'seed'", "in [0,"), id="config-seed-negative"),
    pytest.param({"momentum": 1.0}, ("'momentum'", "in [0, 1)"), id="config-momentum-one"),
    pytest.param({"avoid_normalize": 1}, ("'avoid_normalize'", "true or false"), id="config-bool-as-int"),
    pytest.param({"name": None}, ("'name'", "null is not allowed"), id="config-name-null"),
    pytest.param({"backbone_weights": "w.pt"}, ("'backbone_weights'", "small_cnn"), id="config-weights-small-cnn"),
    pytest.param(
        {"set_size": 16}, ("'set_size'", "cannot be combined with set_epsilon_m"), id="config-set-epsilon-and-size"
    ),
    pytest.param({"set_epsilon_m": None}, ("'set_epsilon_m'", "null and so is set_size"), id="config-set-neither"),
    pytest.param({"set_method": "kmeans"}, ("'set_size'", "k-means"), id="config-kmeans-without-size"),
    pytest.param(
        {"set_method": "kmeans", "set_size": 8}, ("'set_epsilon_m'", "k-means"), id="config-kmeans-with-epsilon"
    ),
    pytest.param(
        {"set_epsilon_m": None, "set_size": 64, "set_max_samples": 10},
        ("'set_size'", "set_max_samples"),
        id="config-set-size-above-max-samples",
    ),
    pytest.param({"epoch": 3}, ("unknown config keys ['epoch']",), id="config-unknown-key"),
    pytest.param(
        {"mtp_modes": 3}, ("unknown config keys ['mtp_modes'] for CoverNetConfig",), id="config-other-methods-key"
    ),
    pytest.param(
        {"method": "mtp", "set_epsilon_m": None},
        ("unknown config keys ['set_epsilon_m'] for MTPConfig",),
        id="config-set-field-for-mtp",
    ),
    pytest.param(
        {"method": "mtp", "offroad_lambda": 1.0}, ("'offroad_lambda'", "must be 0 for mtp"), id="config-offroad-for-mtp"
    ),
]

RAW_CASES = [
    pytest.param("[1, 2]", ("not an object",), id="config-not-object"),
    pytest.param('"covernet_cpu"', ("not an object",), id="config-string"),
    pytest.param('{"name": "x", "epo', ("truncated",), id="config-truncated"),
    pytest.param("", ("empty",), id="config-empty"),
    pytest.param('{"lr": NaN}', ("NaN",), id="config-nan-token"),
    pytest.param('{"lr": 1e999}', ("infinity",), id="config-overflow"),
]


def write_config(tmp: Path, content: dict[str, Any] | str) -> Path:
    path = tmp / "bad.json"
    path.write_text(content if isinstance(content, str) else json.dumps({**TINY, **content}))
    return path


@pytest.mark.parametrize(("content", "needles"), LITERAL_CASES + VALUE_CASES + RAW_CASES)
def test_train_bad_config(content, needles, tmp_path, cli):
    config = write_config(tmp_path, content)
    snap = Snapshot(tmp_path)
    assert_user_error(cli(["train", "--config", config, "--out", tmp_path / "out"]), "bad.json", *needles)
    snap.assert_unchanged()  # no run folder was created


@pytest.mark.parametrize(
    ("content", "needles"),
    [
        pytest.param(
            {"batch_size": 500},
            ("argoverse1", "200 training samples", "batch_size 500"),
            id="train-fewer-samples-than-batch",
        ),
        pytest.param(
            {"train_fraction": 0.1},
            ("20 with train_fraction 0.1", "batch_size 32"),
            id="train-fraction-fewer-than-batch",
        ),
        pytest.param(
            {"set_epsilon_m": None, "set_size": 100_000},
            ("200 fully observed futures", "set_size 100000"),
            id="train-more-anchors-than-futures",
        ),
    ],
)
def test_train_refused_before_caching(content, needles, embedded_root, tmp_path, cli):
    config = write_config(tmp_path, content)
    snap = Snapshot(tmp_path)
    assert_user_error(cli(["train", "--config", config, "--out", tmp_path / "out"]), *needles)
    snap.assert_unchanged()


@pytest.mark.parametrize(
    ("option", "make", "needles"),
    [
        pytest.param(
            "--backbone-weights", lambda tmp: tmp / "absent.pt", ("absent.pt", "does not exist"), id="weights-absent"
        ),
        pytest.param(
            "--backbone-weights",
            lambda tmp: _saved(tmp / "list.pt", [1, 2]),
            ("list.pt", "not a state dict"),
            id="weights-not-state-dict",
        ),
        pytest.param(
            "--backbone-weights",
            lambda tmp: _saved(tmp / "small.pt", {"conv.weight": torch.zeros(2)}),
            ("small.pt", "do not fit resnet18", "missing"),
            id="weights-other-backbone",
        ),
        pytest.param(
            "--backbone-weights", lambda tmp: _truncated_weights(tmp), ("cut.pt", "truncated"), id="weights-truncated"
        ),
    ],
)
def test_train_bad_backbone_weights(option, make, needles, embedded_root, tmp_path, cli):
    config = write_config(tmp_path, {"backbone": "resnet18"})
    weights = make(tmp_path)
    snap = Snapshot(tmp_path)
    assert_user_error(cli(["train", "--config", config, "--out", tmp_path / "out", option, weights]), *needles)
    snap.assert_unchanged()


@pytest.mark.parametrize("how", ["option", "config"])
def test_train_imagenet_weights_offline(how, embedded_root, tmp_path, cli, monkeypatch):
    """`imagenet` with an empty torch hub cache and no network: one line naming the file
    torchvision expects and the two alternatives, before anything is cached, and the
    empty cache folders torch.hub would make are not left behind."""
    import socket

    def refuse(*args: Any, **kwargs: Any) -> Any:
        raise OSError("network disabled by the test")

    monkeypatch.setattr(socket, "create_connection", refuse)  # never a download, online or not
    monkeypatch.setattr(socket, "getaddrinfo", refuse)
    monkeypatch.setenv("TORCH_HOME", str(tmp_path / "torch"))
    extra = {"backbone_weights": "imagenet"} if how == "config" else {}
    config = write_config(tmp_path, {"backbone": "resnet18", **extra})
    option = ["--backbone-weights", "imagenet"] if how == "option" else []
    snap = Snapshot(tmp_path)
    assert_user_error(
        cli(["train", "--config", config, "--out", tmp_path / "out", *option]),
        str(tmp_path / "torch" / "hub" / "checkpoints" / "resnet18-f37072fd.pth"),
        "ResNet18_Weights.IMAGENET1K_V1",
        "--backbone-weights FILE",
        "--backbone-weights none",
    )
    snap.assert_unchanged()


def _saved(path: Path, obj: Any) -> Path:
    torch.save(obj, path)
    return path


def _truncated_weights(tmp: Path) -> Path:
    path = _saved(tmp / "cut.pt", {"fc.weight": torch.zeros(10, 10)})
    truncate(path)
    return path


# ---------------------------------------------------------------- train: --out


def marked_cache(tmp: Path) -> Path:
    (tmp / "cache").mkdir()
    write_marker(tmp / "cache", "feature_cache")
    (tmp / "cache" / "meta.json").write_text("{}")
    return tmp / "cache"


@pytest.mark.parametrize(
    ("make_out", "guarded", "needles"),
    [
        pytest.param(lambda av1, tmp: av1, "av1", ("overlaps the dataroot",), id="out-is-dataroot"),
        pytest.param(
            lambda av1, tmp: av1 / "train" / "runs", "av1", ("overlaps the dataroot",), id="out-inside-dataroot"
        ),
        pytest.param(lambda av1, tmp: av1.parent, "av1", ("overlaps the dataroot",), id="out-contains-dataroot"),
        pytest.param(lambda av1, tmp: user_folder(tmp), "tmp", ("mine", "did not create"), id="out-user-folder"),
        pytest.param(lambda av1, tmp: a_file(tmp), "tmp", ("run.txt", "not a folder"), id="out-is-a-file"),
        pytest.param(
            lambda av1, tmp: marked_cache(tmp), "tmp", ("cache", "feature cache folder"), id="out-is-a-feature-cache"
        ),
    ],
)
def test_train_out_refused(make_out, guarded, needles, av1_copy, tmp_path, cli):
    out = make_out(av1_copy, tmp_path)
    config = write_config(tmp_path, {})
    snap = Snapshot(av1_copy.parent if guarded == "av1" else tmp_path)
    result = cli(["train", "--config", config, "--dataset", "argoverse1", "--dataroot", av1_copy, "--out", out])
    assert_user_error(result, *needles)
    snap.assert_unchanged()


@pytest.mark.parametrize(
    "inside",
    [
        pytest.param(lambda root: root, id="out-is-embedded-root"),
        pytest.param(lambda root: root / "argoverse1" / "runs" / "x", id="out-inside-embedded-root"),
    ],
)
def test_train_out_in_default_dataroot_refused(inside, embedded_root, tmp_path, cli):
    config = write_config(tmp_path, {})
    snap = Snapshot(embedded_root)
    assert_user_error(cli(["train", "--config", config, "--out", inside(embedded_root)]), "overlaps the dataroot")
    snap.assert_unchanged()


@pytest.mark.parametrize(
    ("out_rel", "existing"),
    [
        pytest.param("run", False, id="missing-dataroot-no-out-left"),
        pytest.param("new/parents/run", False, id="missing-dataroot-no-parents-left"),
        pytest.param("empty", True, id="missing-dataroot-empty-out-stays-empty"),
    ],
)
def test_train_missing_dataroot_leaves_nothing(out_rel, existing, tmp_path, cli):
    out = tmp_path / out_rel
    if existing:
        out.mkdir()
    config = write_config(tmp_path, {})
    snap = Snapshot(tmp_path)
    result = cli(
        ["train", "--config", config, "--dataset", "argoverse1", "--dataroot", tmp_path / "no_data", "--out", out]
    )
    assert_user_error(result, "no_data", "does not exist")
    snap.assert_unchanged()


@pytest.fixture(scope="module")
def av1_without_maps(av1_copy: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Argoverse 1 data whose map files are gone: the run's checks pass, and rendering the
    first raster fails, after the run folder was claimed and the set written into it."""
    root = tmp_path_factory.mktemp("av1-no-maps") / "argoverse1"
    shutil.copytree(av1_copy, root, ignore=shutil.ignore_patterns("map_files"))
    return root


@pytest.mark.parametrize(
    "existing",
    [
        pytest.param(False, id="fails-after-claim-folder-removed"),
        pytest.param(True, id="fails-after-claim-empty-folder-restored"),
    ],
)
def test_train_failure_after_claim_removes_what_it_created(existing, av1_without_maps, tmp_path, cli):
    """What this call created goes again; a folder the user made, empty, stays empty."""
    out = tmp_path / "out"
    if existing:
        out.mkdir()
    config = write_config(tmp_path, {})
    snap = Snapshot(tmp_path)
    result = cli(["train", "--config", config, "--dataset", "argoverse1", "--dataroot", av1_without_maps, "--out", out])
    assert_user_error(result, "has no map")
    snap.assert_unchanged()


# ---------------------------------------------------------------- set files


def set_parts(src: Path) -> tuple[np.ndarray, dict[str, Any]]:
    with np.load(src) as z:
        return np.array(z["trajectories"]), json.loads(bytes(z["metadata"]).decode())


def save_set(path: Path, trajectories: Any, metadata: Any) -> None:
    raw = metadata if isinstance(metadata, bytes) else json.dumps(metadata).encode()
    np.savez(path, trajectories=trajectories, metadata=np.frombuffer(raw, np.uint8))


def member_value(value: float) -> Callable[[np.ndarray, dict], tuple[np.ndarray, dict]]:
    def edit(t: np.ndarray, m: dict) -> tuple[np.ndarray, dict]:
        t = t.copy()
        t[3, 7, 1] = value
        return t, m

    return edit


NPZ_EDITS = [
    pytest.param(lambda t, m: (t, without("hz")(m)), ("set metadata lacks key hz",), id="set-meta-missing-hz"),
    pytest.param(
        lambda t, m: (t, without("method", "seed")(m)), ("lacks keys method, seed",), id="set-meta-missing-keys"
    ),
    pytest.param(
        lambda t, m: (t, with_values(future_steps="30")(m)), ("future_steps", "integer"), id="set-meta-steps-string"
    ),
    pytest.param(lambda t, m: (t, with_values(extra=[1])(m)), ("extra", "object"), id="set-meta-extra-list"),
    pytest.param(lambda t, m: (t, with_values(hz=0)(m)), ("hz",), id="set-meta-hz-zero"),
    pytest.param(lambda t, m: (t, with_values(size=5)(m)), ("records 5 trajectories",), id="set-meta-size-mismatch"),
    pytest.param(lambda t, m: (t, without("format_version")(m)), ("format version None",), id="set-meta-no-version"),
    pytest.param(lambda t, m: (t, [m]), ("not an object",), id="set-meta-not-object"),
    pytest.param(lambda t, m: (t, b'{"hz": \xff}'), ("UTF-8",), id="set-meta-not-utf8"),
    pytest.param(lambda t, m: (t, json.dumps(m).encode()[:40]), ("truncated",), id="set-meta-truncated"),
    pytest.param(
        lambda t, m: (t, json.dumps(with_values(epsilon_m=float("nan"))(m)).encode()),
        ("NaN",),
        id="set-meta-nan-epsilon",
    ),
    pytest.param(member_value(float("nan")), ("set member 3", "row 7", "y = NaN"), id="set-member-nan"),
    pytest.param(member_value(float("inf")), ("set member 3", "y = inf"), id="set-member-inf"),
    pytest.param(member_value(5e7), ("set member 3", "beyond"), id="set-member-absurd"),
    pytest.param(lambda t, m: (t.astype(str), m), ("expected numbers",), id="set-members-strings"),
    pytest.param(lambda t, m: (t[:, :10], m), ("shape",), id="set-members-wrong-shape"),
]


@pytest.mark.parametrize(("edit", "needles"), NPZ_EDITS)
def test_sets_info_bad_npz(edit, needles, finished, tmp_path, cli):
    trajectories, metadata = edit(*set_parts(finished["run"] / "set.npz"))
    path = tmp_path / "bad.npz"
    save_set(path, trajectories, metadata)
    snap = Snapshot(tmp_path)
    assert_user_error(cli(["sets", "info", path]), "bad.npz", *needles)
    snap.assert_unchanged()


def _npy_named_npz(path: Path) -> None:
    np.save(path.with_suffix(".npy"), np.zeros(3))
    path.with_suffix(".npy").rename(path)


def _pickled(path: Path, obj: Any) -> None:
    with path.open("wb") as fh:
        pickle.dump(obj, fh)


class Exploit:
    def __reduce__(self):
        import os

        return (os.system, ("touch /tmp/trajset-bench-catalogue-pwned",))


GOOD_DEVKIT = [[[float(i + j), float(i - j)] for j in range(12)] for i in range(8)]

FILE_CASES = [
    pytest.param(
        "bad.npz", lambda p, src: p.write_bytes(src.read_bytes()[:200]), ("truncated",), id="set-npz-truncated-head"
    ),
    pytest.param(
        "bad.npz", lambda p, src: p.write_bytes(src.read_bytes()[:-30]), ("truncated",), id="set-npz-truncated-tail"
    ),
    pytest.param("bad.npz", lambda p, src: p.write_bytes(b""), ("truncated",), id="set-npz-empty"),
    pytest.param(
        "bad.npz",
        lambda p, src: np.savez(p, a=np.zeros(3)),
        ("lacks trajectories, metadata",),
        id="set-npz-foreign-archive",
    ),
    pytest.param("bad.npz", lambda p, src: _npy_named_npz(p), ("single numpy array",), id="set-npz-is-npy"),
    pytest.param("bad.npz", lambda p, src: p.mkdir(), ("not a regular file",), id="set-npz-is-folder"),
    pytest.param(
        "bad.pkl", lambda p, src: _pickled(p, [Exploit()]), ("refused without running it",), id="set-pkl-malicious"
    ),
    pytest.param("bad.pkl", lambda p, src: _pickled(p, {"a": GOOD_DEVKIT}), ("holds a dict",), id="set-pkl-dict"),
    pytest.param("bad.pkl", lambda p, src: _pickled(p, []), ("empty",), id="set-pkl-empty-list"),
    pytest.param(
        "bad.pkl",
        lambda p, src: _pickled(p, [[[str(v) for v in pt] for pt in m] for m in GOOD_DEVKIT]),
        ("values, expected 12 x 2 numeric",),
        id="set-pkl-strings",
    ),
    pytest.param(
        "bad.pkl", lambda p, src: _pickled(p, [GOOD_DEVKIT[0], GOOD_DEVKIT[1][:5]]), ("ragged",), id="set-pkl-ragged"
    ),
    pytest.param(
        "bad.pkl", lambda p, src: _pickled(p, [[[float("nan"), 0.0]] * 12]), ("set member 0", "NaN"), id="set-pkl-nan"
    ),
    pytest.param("bad.pkl", lambda p, src: _pickled(p, [[[1e300, 0.0]] * 12] * 2), ("beyond",), id="set-pkl-absurd"),
    pytest.param("bad.pkl", lambda p, src: _pickled(p, "epsilon 2"), ("holds a str",), id="set-pkl-string"),
    pytest.param(
        "bad.pkl",
        lambda p, src: (_pickled(p, GOOD_DEVKIT), truncate(p)),
        ("not a valid pickle",),
        id="set-pkl-truncated",
    ),
]


@pytest.mark.parametrize(("name", "make", "needles"), FILE_CASES)
def test_sets_info_bad_file(name, make, needles, finished, tmp_path, cli):
    path = tmp_path / name
    make(path, finished["run"] / "set.npz")
    snap = Snapshot(tmp_path)
    assert_user_error(cli(["sets", "info", path]), name, *needles)
    snap.assert_unchanged()
    assert not Path("/tmp/trajset-bench-catalogue-pwned").exists()


@pytest.mark.parametrize(
    ("edit", "needles"),
    [
        pytest.param(lambda p, src: p.write_bytes(src.read_bytes()[:300]), ("truncated",), id="features-set-truncated"),
        pytest.param(
            lambda p, src: save_set(p, *member_value(float("nan"))(*set_parts(src))),
            ("set member 3", "NaN"),
            id="features-set-nan-member",
        ),
        pytest.param(
            lambda p, src: save_set(p, set_parts(src)[0], without("protocol")(set_parts(src)[1])),
            ("lacks key protocol",),
            id="features-set-missing-key",
        ),
    ],
)
def test_features_build_bad_set(edit, needles, finished, tmp_path, cli):
    path = tmp_path / "bad.npz"
    edit(path, finished["run"] / "set.npz")
    snap = Snapshot(tmp_path)
    result = cli(
        [
            "features",
            "build",
            "--dataset",
            "argoverse1",
            "--split",
            "val",
            "--preset",
            "tiny",
            "--set",
            path,
            "--out",
            tmp_path / "cache",
        ]
    )
    assert_user_error(result, "bad.npz", *needles)
    snap.assert_unchanged()
