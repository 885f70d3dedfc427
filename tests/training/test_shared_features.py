"""One feature cache per input (issue 21, section 2): runs with different trajectory sets
share the rendered arrays and read what a direct build writes; two processes that need the
same cache build it once; a build killed mid-way is never read and the next read rebuilds."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[2]

# A process that needs the first 8 val samples' tiny-raster cache at `folder` (argv: dataroot,
# folder, go file, mode). `build`: waits for the go file, then ensures the cache, its build
# holding the lock for a second so the other process waits; prints whether it built, the
# rasters' digest and the count. `hang`: builds, and stops for good halfway (writing the go
# file then), to be killed.
SCRIPT = """
import itertools, sys, time
from pathlib import Path
from bench.core.digest import file_digest
from bench.datasets import open_dataset
from bench.inputs.feature_cache import FeatureCache, build_feature_cache
from bench.inputs.raster import Rasterizer, get_raster_config
from bench.inputs.shared_features import ensure_shared_cache

root, folder, go, mode = sys.argv[1:5]
adapter = open_dataset("argoverse1", root, "val")

def samples():
    for i, s in enumerate(itertools.islice(adapter.samples(), 8)):
        if mode == "hang" and i == 4:
            Path(go).write_text("halfway")
            time.sleep(600)
        yield s

def build(out):
    time.sleep(1.0 if mode == "build" else 0.0)
    build_feature_cache(
        samples(), out, rasterizer=Rasterizer(get_raster_config("tiny"), adapter.load_map),
        future_steps=adapter.protocol.future_steps,
    )

while mode == "build" and not Path(go).exists():
    time.sleep(0.01)
built = ensure_shared_cache(Path(folder), build)
print(built, file_digest(Path(folder) / "rasters.u8"), len(FeatureCache(folder)))
"""


def _process(root: Path, folder: Path, go: Path, mode: str) -> subprocess.Popen[str]:
    env = {**os.environ, "PYTHONPATH": str(REPO), "OMP_NUM_THREADS": "1"}
    args = [sys.executable, "-c", SCRIPT, str(root), str(folder), str(go), mode]
    return subprocess.Popen(args, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _temporaries(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.parent.iterdir() if p.name.startswith(f".{folder.name}.tmp-"))


@pytest.fixture
def val(embedded_root, tmp_path, monkeypatch):
    """The embedded Argoverse 1.1 val split, with this test's own shared-cache root."""
    from bench.datasets import open_dataset

    monkeypatch.setenv("TRAJSET_BENCH_CACHE", str(tmp_path / "cache"))
    return open_dataset("argoverse1", embedded_root / "argoverse1", "val")


def test_runs_with_different_sets_share_the_arrays_and_read_a_direct_builds_bytes(val, tmp_path):
    from bench.inputs.feature_cache import FeatureCache, build_feature_cache
    from bench.inputs.raster import Rasterizer, get_raster_config
    from bench.inputs.shared_features import features_root
    from bench.inputs.trajsets import build_trajectory_set
    from bench.training.prepare import cache_features, shared_features_folder
    from methods.config import make_config

    configs = [
        make_config("covernet", name=f"eps{e}", raster="tiny", hidden=64, epochs=1, set_epsilon_m=e) for e in (3.0, 2.0)
    ]
    sets = [
        build_trajectory_set(val.samples(), val.protocol, dataset=val.name, **c.set_build_options()) for c in configs
    ]
    assert sets[0].size != sets[1].size
    views = [tmp_path / f"run{i}" / "features" / "val" for i in range(2)]
    for config, ts, view in zip(configs, sets, views, strict=True):
        cache_features(config, view, val, ts)

    shared = sorted(p for p in features_root().iterdir() if not p.name.endswith(".lock"))
    assert [p.name for p in shared] == [shared_features_folder(configs[0], val).name]  # one cache, two runs
    for view in views:
        assert (view / "rasters.u8").is_symlink() and (view / "rasters.u8").resolve().parent == shared[0].resolve()
        assert not (view / "onroad.u8").is_symlink()
    # what a run reads is what a direct build with its set writes, byte for byte
    for ts, view in zip(sets[:1], views[:1], strict=True):
        direct = tmp_path / "direct"
        build_feature_cache(
            val.samples(),
            direct,
            rasterizer=Rasterizer(get_raster_config("tiny"), val.load_map),
            drivable=val.drivable_raster,
            trajectory_set=ts,
            future_steps=val.protocol.future_steps,
        )
        a, b = FeatureCache(view), FeatureCache(direct)
        for name in ("rasters", "states", "futures", "future_valid", "poses", "onroad"):
            assert np.array_equal(getattr(a, name), getattr(b, name)), name
        assert a.keys == b.keys and a.map_refs == b.map_refs and a.meta["set"] == b.meta["set"]
    second = FeatureCache(views[1])
    assert second.onroad is not None and second.onroad.shape == (len(second), sets[1].size)
    assert second.meta["set"] == sets[1].metadata()


def test_the_key_follows_the_inputs_not_the_set(val):
    from bench.training.prepare import shared_features_folder
    from methods.config import make_config

    base = make_config("covernet", name="k", raster="tiny", hidden=64, epochs=1, set_epsilon_m=3.0)
    same = [base, replace(base, set_epsilon_m=1.0), make_config("mtp", name="m", raster="tiny")]
    assert len({shared_features_folder(c, val) for c in same}) == 1
    other = [shared_features_folder(base, val, "_maponly"), shared_features_folder(replace(base, raster="cpu"), val)]
    assert len({shared_features_folder(base, val), *other}) == 3


def test_two_processes_build_one_cache_once(val, embedded_root, tmp_path):
    folder = tmp_path / "cache" / "features" / "one"
    go = tmp_path / "go"
    procs = [_process(embedded_root / "argoverse1", folder, go, "build") for _ in range(2)]
    time.sleep(0.5)
    go.write_text("go")
    results = [p.communicate(timeout=300) for p in procs]
    assert [p.returncode for p in procs] == [0, 0], [err for _, err in results]
    lines = sorted(out.split() for out, _ in results)
    assert [line[0] for line in lines] == ["False", "True"]  # one build; the other waited and read it
    assert lines[0][1:] == lines[1][1:] and lines[0][2] == "8"  # the same bytes
    assert sorted(p.name for p in folder.parent.iterdir()) == ["one", "one.lock"]


def test_a_killed_build_is_never_read_and_the_next_read_rebuilds(val, embedded_root, tmp_path):
    from bench.inputs.shared_features import intact

    folder = tmp_path / "cache" / "features" / "one"
    go = tmp_path / "halfway"
    hung = _process(embedded_root / "argoverse1", folder, go, "hang")
    deadline = time.monotonic() + 120
    while not go.exists():
        assert hung.poll() is None and time.monotonic() < deadline, hung.communicate()
        time.sleep(0.05)
    assert not folder.exists() and len(_temporaries(folder)) == 1  # half a cache, under a temporary name
    hung.send_signal(signal.SIGKILL)
    hung.communicate()
    assert not intact(folder, note=False)  # nothing a reader takes as complete
    again = _process(embedded_root / "argoverse1", folder, tmp_path, "build")  # go: tmp_path exists
    out, err = again.communicate(timeout=300)
    assert again.returncode == 0, err
    built, _, count = out.split()
    assert built == "True" and count == "8" and _temporaries(folder) == []  # rebuilt; the dead temporary swept
