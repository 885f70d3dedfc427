"""Fuzz: every on-disk format the suite reads, truncated at several offsets (issue 8, "Fuzz test").

A file cut short (a full disk, a killed copy, an interrupted download) must never end in a
traceback or in a number. For each format a small private copy of a real file is truncated
to 0 bytes, 1 byte, 10 %, 50 % and 90 % of its size and to its size minus one byte, and the
command that reads it is run:

- CSV (an embedded Argoverse 1.1 sequence), nuScenes JSON tables (`sample_annotation.json`,
  `instance.json`), an Argoverse 2 scenario parquet, Argoverse 2 sensor feathers and a
  ScenarioNet pickle: `data summary` and `eval --method cv`;
- a trajectory-set `.npz` (`sets build` once per module): `sets info`;
- a run's checkpoints (one epoch trained once per module): `eval --run` with a truncated
  `final.pt`, `train --resume` with a truncated `checkpoint.pt`.

Each case asserts: exit 2 with one line naming the truncated file, or (text formats only: a
CSV or JSON cut at a record boundary can still be valid) exit 0 with finite output; never a
traceback, NaN or inf; and the copy's folder otherwise untouched (nothing written, nothing
removed). A truncated binary file (parquet, feather, pickle, zip) cannot be valid, so for
those only exit 2 passes: a reader that skipped the file would silently score fewer samples.
"""

from __future__ import annotations

import contextlib
import io
import json
import shutil
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

from tests.reliability.conftest import (
    Snapshot,
    assert_success,
    assert_user_error,
    copy_nuscenes_tables,
)

OFFSETS = ("0", "1", "10%", "50%", "90%", "size-1")


def cut_at(size: int, offset: str) -> int:
    """The byte count an offset name keeps of a `size`-byte file."""
    if offset == "size-1":
        return size - 1
    if offset.endswith("%"):
        return size * int(offset[:-1]) // 100
    return int(offset)


def truncate(path: Path, offset: str) -> int:
    """Cut `path` to `cut_at(size, offset)` bytes in place; returns the new size."""
    data = path.read_bytes()
    keep = cut_at(len(data), offset)
    assert 0 <= keep < len(data)
    path.write_bytes(data[:keep])
    return keep


@dataclass(frozen=True)
class Format:
    """One on-disk format: the module fixture that builds a pristine folder holding it, the
    file in that folder to truncate, the commands that read it (name -> argv from the folder
    copy), whether it is text, and what to do to the copy before truncating."""

    template: str
    victim: Callable[[Path], Path]
    commands: dict[str, Callable[[Path], list[object]]]
    text: bool
    prepare: Callable[[Path], None] | None = None


def _first(pattern: str) -> Callable[[Path], Path]:
    def pick(root: Path) -> Path:
        found = sorted(root.glob(pattern))
        assert found, f"no {pattern} under {root}"
        return found[0]

    return pick


def _dataset_commands(dataset: str, split: str | None) -> dict[str, Callable[[Path], list[object]]]:
    opts = ["--split", split] if split else []
    return {
        "summary": lambda root: ["data", "summary", "--dataset", dataset, "--dataroot", root, *opts, "--json"],
        "eval": lambda root: [
            "eval",
            "--dataset",
            dataset,
            "--dataroot",
            root,
            *opts,
            "--method",
            "cv",
            "--dac",
            "off",
            "--json",
        ],
    }


FORMATS: dict[str, Format] = {
    "av1-csv": Format("av1_root", _first("val/data/*.csv"), _dataset_commands("argoverse1", "val"), text=True),
    "nuscenes-sample_annotation": Format(
        "nuscenes_root",
        lambda r: r / "v1.0-mini" / "sample_annotation.json",
        _dataset_commands("nuscenes", "mini_val"),
        text=True,
    ),
    "nuscenes-instance": Format(
        "nuscenes_root",
        lambda r: r / "v1.0-mini" / "instance.json",
        _dataset_commands("nuscenes", "mini_val"),
        text=True,
    ),
    "av2-parquet": Format(
        "av2_root", _first("val/*/scenario_*.parquet"), _dataset_commands("argoverse2", "val"), text=False
    ),
    "av2-feather-annotations": Format(
        "av2_sensor_root", _first("*/annotations_with_ego.feather"), _dataset_commands("argoverse2", None), text=False
    ),
    "av2-feather-poses": Format(
        "av2_sensor_root", _first("*/city_SE3_egovehicle.feather"), _dataset_commands("argoverse2", None), text=False
    ),
    "scenarionet-pickle": Format(
        "scenarionet_root", _first("*scene-0757.pkl"), _dataset_commands("scenarionet", None), text=False
    ),
    "set-npz": Format(
        "set_root", lambda r: r / "set.npz", {"info": lambda r: ["sets", "info", r / "set.npz", "--json"]}, text=False
    ),
    "run-final-pt": Format(
        "run_root", lambda r: r / "final.pt", {"eval-run": lambda r: ["eval", "--run", r, "--json"]}, text=False
    ),
    "run-checkpoint-pt": Format(
        "run_root",
        lambda r: r / "checkpoint.pt",
        {
            "train-resume": lambda r: [
                "train",
                "--config",
                r.parent / "config" / "fuzz.json",
                "--out",
                r,
                "--resume",
                "--json",
            ]
        },
        text=False,
        prepare=lambda r: (r / "final.pt").unlink(),
    ),  # killed before the end
}

# The module fixtures that copy the shared data (`shared_sample`): their cases are `realdata`.
REAL_TEMPLATES = frozenset({"av2_sensor_root", "scenarionet_root"})


def _cases(real: bool) -> list[Any]:
    return [
        pytest.param(name, command, offset, id=f"{name}-{command}-{offset}")
        for name, fmt in FORMATS.items()
        if (fmt.template in REAL_TEMPLATES) == real
        for command in fmt.commands
        for offset in OFFSETS
    ]


CASES, REAL_CASES = _cases(real=False), _cases(real=True)


# --- pristine folders, built once per module ---------------------------------------------------


@pytest.fixture(scope="module")
def av1_root(embedded_root: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Three embedded Argoverse 1.1 val sequences, no maps (maps are optional for AV1)."""
    root = tmp_path_factory.mktemp("av1")
    (root / "val" / "data").mkdir(parents=True)
    for csv in sorted((embedded_root / "argoverse1" / "val" / "data").glob("*.csv"))[:3]:
        shutil.copy2(csv, root / "val" / "data" / csv.name)
    return root


@pytest.fixture(scope="module")
def nuscenes_root(embedded_root: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The embedded nuScenes tables and split file; the (large, unread with --dac off) map
    expansion is a link to the embedded one."""
    return copy_nuscenes_tables(embedded_root / "nuscenes", tmp_path_factory.mktemp("nuscenes"))


@pytest.fixture(scope="module")
def av2_root(embedded_root: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Two embedded Argoverse 2 val scenarios with their maps."""
    root = tmp_path_factory.mktemp("av2")
    for scenario in sorted((embedded_root / "argoverse2" / "val").iterdir())[:2]:
        shutil.copytree(scenario, root / "val" / scenario.name)
    return root


@pytest.fixture(scope="module")
def av2_sensor_root(tmp_path_factory: pytest.TempPathFactory, shared_sample: Callable[..., Path]) -> Path:
    """One real Argoverse 2 sensor log (../shared/data/av2/sensor_logs)."""
    logs = sorted(p for p in shared_sample("av2", "sensor_logs").iterdir() if p.is_dir())
    root = tmp_path_factory.mktemp("av2-sensor")
    shutil.copytree(logs[0], root / logs[0].name)
    for p in root.rglob("*"):  # the shared files are read-only; the copies must be writable to truncate
        p.chmod(0o755 if p.is_dir() else 0o644)
    return root


@pytest.fixture(scope="module")
def scenarionet_root(tmp_path_factory: pytest.TempPathFactory, shared_sample: Callable[..., Path]) -> Path:
    """Two real ScenarioNet nuScenes-mini scenes (../shared/data/scenarionet), the smallest."""
    src = shared_sample("scenarionet", "nuscenes-mini")
    root = tmp_path_factory.mktemp("scenarionet")
    for name in ("sd_nuscenes_v1.0-mini_scene-0757.pkl", "sd_nuscenes_v1.0-mini_scene-0553.pkl"):
        shutil.copyfile(src / name, root / name)
    return root


def _run_cli(argv: list[object]) -> None:
    """Build a module fixture with the CLI; its chatter must not reach the first case's capture."""
    from bench.cli.main import main

    out = io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(out):
        code = main([str(a) for a in argv])
    assert code == 0, (argv, out.getvalue())


@pytest.fixture(scope="module")
def set_root(embedded_root: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("set")
    _run_cli(["sets", "build", "--dataset", "argoverse1", "--epsilon", "2", "--out", root / "set.npz"])
    return root


@pytest.fixture(scope="module")
def run_root(embedded_root: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A finished one-epoch CoverNet run on the embedded Argoverse 1.1 (tiny raster); its
    config file sits in `../config/fuzz.json`, so that copies of the run find it there too."""
    base = tmp_path_factory.mktemp("run")
    config = base / "config" / "fuzz.json"
    config.parent.mkdir()
    config.write_text(json.dumps({"name": "fuzz", "method": "covernet", "raster": "tiny", "hidden": 64, "epochs": 1}))
    run = base / "pristine"
    _run_cli(["train", "--config", config, "--out", run, "--json"])
    assert (run / "final.pt").is_file() and (run / "checkpoint.pt").is_file()
    return run


# --- the cases -----------------------------------------------------------------------------------


def _assert_truncated_file_fails_cleanly(name: str, command: str, offset: str, template: Path, cli, tmp_path: Path):
    fmt = FORMATS[name]
    # The copy sits beside the template's siblings (the run's config), in this test's folder.
    root = tmp_path / template.name
    shutil.copytree(template, root, symlinks=True)
    if fmt.template == "run_root":
        shutil.copytree(template.parent / "config", tmp_path / "config")
    if fmt.prepare is not None:
        fmt.prepare(root)
    victim = fmt.victim(root)
    truncate(victim, offset)
    snap = Snapshot(root)
    result = cli(fmt.commands[command](root))
    if result.code == 0 and fmt.text:
        assert_success(result)
        json.loads(result.out, parse_constant=lambda token: pytest.fail(f"non-finite {token} in {result.out!r}"))
    else:
        assert_user_error(result, victim.name)
    snap.assert_unchanged()


@pytest.mark.parametrize(("name", "command", "offset"), CASES)
def test_truncated_file(
    name: str, command: str, offset: str, request: pytest.FixtureRequest, cli, tmp_path: Path
) -> None:
    template: Path = request.getfixturevalue(FORMATS[name].template)
    _assert_truncated_file_fails_cleanly(name, command, offset, template, cli, tmp_path)


@pytest.mark.realdata
@pytest.mark.usefixtures("shared_data")  # the template fixture is looked up by name, so not seen in the signature
@pytest.mark.parametrize(("name", "command", "offset"), REAL_CASES)
def test_truncated_real_file(
    name: str, command: str, offset: str, request: pytest.FixtureRequest, cli, tmp_path: Path
) -> None:
    template: Path = request.getfixturevalue(FORMATS[name].template)
    _assert_truncated_file_fails_cleanly(name, command, offset, template, cli, tmp_path)
