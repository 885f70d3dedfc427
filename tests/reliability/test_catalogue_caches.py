"""Caches that cannot lie, and no leftovers (issue 19, sections 1 and 2).

- A parsed-sample cache or a run's feature cache that was changed after it was written
  (a shifted column, NaN written into the futures), or whose metadata lacks a key, has one of
  the wrong type or is not UTF-8, is never read: the command says so on one line, reads the
  split again (or rebuilds the features), and prints the numbers of the intact data. A run
  whose shared feature cache was removed (`cache gc`) rebuilds it; a run from before shared
  caches reads its own copy.
- A writer killed with SIGKILL leaves temporaries that the next writer removes; a live
  writer's are kept. Killed at several points of a cache write, a rerun gives the same
  numbers and leaves no temporary.
- Concurrent first reads of one split (2 and 4 processes, with and without `--workers`)
  give the same numbers and one complete cache; two `table` processes on one run store
  give the same CSV.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from bench.core import sample_cache
from bench.core.atomic import HOST, sweep_dead_temporaries, write_text_atomic
from tests.reliability.conftest import assert_no_non_finite, assert_success

REPO = Path(__file__).resolve().parents[2]
NOTE = "trajset-bench: note:"


@pytest.fixture
def fresh_cache(tmp_path, embedded_root, monkeypatch):
    """This test's own `$TRAJSET_BENCH_CACHE` (so its own sample cache); the embedded data
    is read where the session made it (`--dataroot`). Returns the sample-cache root."""
    monkeypatch.setenv("TRAJSET_BENCH_CACHE", str(tmp_path / "cache"))
    return tmp_path / "cache" / "samples"


@pytest.fixture
def eval_cv(embedded_root):
    """`eval` of constant velocity on the embedded Argoverse 1.1 val split, as JSON."""
    return ["eval", "--dataset", "argoverse1", "--dataroot", embedded_root / "argoverse1", "--method", "cv", "--json"]


def _numbers(out: str) -> dict:
    """An `eval --json` result without its wall time."""
    result = json.loads(out)
    result.pop("wall_s", None)
    return result


def _only_cache(root: Path) -> Path:
    entries = sorted(root.iterdir())
    assert [p.name.startswith("argoverse1-val-") for p in entries] == [True], [p.name for p in entries]
    return entries[0]


def _shift_futures(folder: Path) -> None:
    """The future column moved by one sample, as a bad copy or a torn sync leaves it."""
    column = folder / "future_xy"
    data = column.read_bytes()
    row = len(data) // json.loads((folder / "meta.json").read_text())["count"]
    column.write_bytes(data[row:] + data[:row])


def _nan_futures(folder: Path) -> None:
    column = folder / "future_xy"
    values = np.fromfile(column, dtype=np.float64)
    values[5] = np.nan
    values.tofile(column)


def _meta_edit(change):
    def edit(folder: Path) -> None:
        path = folder / "meta.json"
        meta = json.loads(path.read_text())
        change(meta)
        path.write_text(json.dumps(meta))

    return edit


def _non_utf8_meta(folder: Path) -> None:
    path = folder / "meta.json"
    path.write_bytes(path.read_bytes().replace(b'"argoverse1"', b'"argoverse\xff"', 1))


DAMAGES = {
    "shifted-futures": (_shift_futures, "future_xy does not match"),
    "nan-in-futures": (_nan_futures, "future_xy does not match"),
    "missing-count": (_meta_edit(lambda m: m.pop("count")), "lacks key count"),
    "text-count": (_meta_edit(lambda m: m.update(count="100")), "count is a JSON string, expected a count"),
    "garbage-maps": (_meta_edit(lambda m: m.update(maps=[[1, None]])), "maps is not a list of [kind, path, name]"),
    "non-utf8-meta": (_non_utf8_meta, "unreadable meta.json"),
    "no-digests": (_meta_edit(lambda m: m.pop("digests")), "lacks key digests"),
}


@pytest.mark.parametrize("damage", sorted(DAMAGES))
def test_a_damaged_sample_cache_is_read_again(damage, fresh_cache, cli, eval_cv):
    reference = cli(eval_cv)
    assert_success(reference)
    folder = _only_cache(fresh_cache)
    change, needle = DAMAGES[damage]
    change(folder)
    again = cli(eval_cv)
    assert_success(again)
    assert _numbers(again.out) == _numbers(reference.out)  # minADE_1 1.509, not the damaged cache's
    notes = again.err.strip().splitlines()
    assert len(notes) == 1 and notes[0].startswith(NOTE) and needle in notes[0] and str(folder) in notes[0]
    assert "ground truth" not in again.err  # the cache is blamed, not the data
    assert _only_cache(fresh_cache) == folder  # replaced by an intact cache, nothing left beside it
    third = cli(eval_cv)
    assert_success(third)
    assert third.err == "" and _numbers(third.out) == _numbers(reference.out)


def test_the_random_access_reader_gets_a_verified_cache(fresh_cache, embedded_root, capsys):
    """`sample_cache_folder` (what `train --inputs streamed` reads) checks the digests once
    and rebuilds a damaged cache; the reader then gives the intact samples."""
    from bench.datasets import open_dataset

    root = embedded_root / "argoverse1"
    folder = open_dataset("argoverse1", root, "val").sample_cache_folder()
    want = sample_cache.SampleCacheReader(folder)[3].future_xy.copy()
    _shift_futures(folder)
    capsys.readouterr()
    assert open_dataset("argoverse1", root, "val").sample_cache_folder() == folder
    err = capsys.readouterr().err
    assert err.startswith(NOTE) and "future_xy does not match" in err
    assert np.array_equal(sample_cache.SampleCacheReader(folder, verify_digests=True)[3].future_xy, want)


def test_a_changed_feature_cache_is_rebuilt_before_a_run_is_scored(embedded_root, tmp_path, cli):
    from bench.training import train_run
    from methods.config import make_config

    config = make_config("covernet", name="digest", raster="tiny", hidden=64, epochs=1, set_epsilon_m=3.0)
    run = tmp_path / "run"
    train_run(config, run, progress=False)
    reference = cli(["eval", "--run", run, "--json"])
    assert_success(reference)
    rasters = run / "features" / "val" / "rasters.u8"
    data = bytearray(rasters.read_bytes())
    data[len(data) // 2] ^= 0xFF  # one flipped bit pattern in one raster
    rasters.write_bytes(bytes(data))
    again = cli(["eval", "--run", run, "--json"])
    assert_success(again)
    assert _numbers(again.out) == _numbers(reference.out)
    notes = again.err.strip().splitlines()
    assert len(notes) == 1 and notes[0].startswith(NOTE) and "rasters.u8 does not match" in notes[0]
    assert cli(["eval", "--run", run, "--json"]).err == ""  # rebuilt: intact now


def test_a_run_whose_shared_features_were_removed_rebuilds_them_and_an_old_run_reads_its_own(
    embedded_root, tmp_path, cli
):
    import shutil

    from bench.training import train_run
    from methods.config import make_config

    config = make_config("mtp", name="shared", raster="tiny", hidden=64, epochs=1, mtp_modes=3)
    run = tmp_path / "run"
    train_run(config, run, progress=False)
    reference = cli(["eval", "--run", run, "--json"])
    assert_success(reference)
    view = run / "features" / "val"
    shared = (view / "rasters.u8").resolve().parent
    assert shared != view.resolve()
    shutil.rmtree(shared)  # as `cache gc` leaves it
    again = cli(["eval", "--run", run, "--json"])
    assert_success(again)
    assert _numbers(again.out) == _numbers(reference.out) and shared.is_dir()
    notes = again.err.strip().splitlines()
    assert len(notes) == 1 and notes[0].startswith(NOTE) and "rasters.u8 has missing bytes" in notes[0]
    # a run from before shared caches holds its own copy: it is read as it is, nothing rebuilt
    own = tmp_path / "own"
    shutil.copytree(view, own)  # the links' contents copied
    shutil.rmtree(view)
    own.rename(view)
    assert not (view / "rasters.u8").is_symlink()
    old = cli(["eval", "--run", run, "--json"])
    assert_success(old)
    assert _numbers(old.out) == _numbers(reference.out) and old.err == ""
    assert not (view / "rasters.u8").is_symlink()


def _dead_pid() -> int:
    child = subprocess.Popen([sys.executable, "-c", "pass"])
    child.wait()
    return child.pid


def test_the_next_writer_removes_a_dead_writers_temporaries_only(tmp_path):
    target = tmp_path / "table.csv"
    dead, live = _dead_pid(), subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        dead_file = tmp_path / f".table.csv.tmp-{HOST}-{dead}-abc.tmp"
        dead_dir = tmp_path / f".table.csv.tmp-{HOST}-{dead}-xyz"
        live_file = tmp_path / f".table.csv.tmp-{HOST}-{live.pid}-def.tmp"
        other_host = tmp_path / f".table.csv.tmp-otherhost-{dead}-ghi.tmp"
        users = tmp_path / ".table.csv.backup"
        for p in (dead_file, live_file, other_host, users):
            p.write_text("x")
        dead_dir.mkdir()
        (dead_dir / "part").write_text("x")
        write_text_atomic(target, "a,b\n")
        assert target.read_text() == "a,b\n"
        assert not dead_file.exists() and not dead_dir.exists()
        assert live_file.exists() and other_host.exists() and users.exists()
        assert sweep_dead_temporaries(target) == []
    finally:
        live.kill()
        live.wait()


def _bench(args, env) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "bench", *map(str, args)],
        cwd=REPO,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _env(samples: Path) -> dict[str, str]:
    """The environment of a process whose sample-cache root is `samples`."""
    return {**os.environ, "TRAJSET_BENCH_CACHE": str(samples.parent)}


def _temporaries(root: Path) -> list[str]:
    return sorted(p.name for p in root.iterdir() if p.name.startswith(".")) if root.is_dir() else []


def _wait_for(condition, timeout_s: float = 60.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            pytest.fail("the condition never held")
        time.sleep(0.005)


def _files_in_temporary(root: Path, at_least: int) -> bool:
    return any(len(list((root / name).iterdir())) >= at_least for name in _temporaries(root))


@pytest.mark.parametrize("kill_when", ["temporary-made", "columns-written"])
def test_a_sigkill_during_a_cache_write_leaves_nothing_after_a_rerun(kill_when, fresh_cache, cli, eval_cv):
    reference = cli(eval_cv)
    assert_success(reference)
    cache = fresh_cache.parent.parent / "killed" / "samples"
    env = _env(cache)
    writer = _bench(eval_cv, env)
    try:
        at_least = 1 if kill_when == "temporary-made" else 8
        _wait_for(lambda: cache.is_dir() and _files_in_temporary(cache, at_least))
    finally:
        writer.send_signal(signal.SIGKILL)
        writer.communicate()
    assert _temporaries(cache), "the kill came after the write: no leftover to test"
    rerun = _bench(eval_cv, env)
    out, err = rerun.communicate()
    assert rerun.returncode == 0, err
    assert _numbers(out) == _numbers(reference.out)
    assert _temporaries(cache) == [] and len(list(cache.iterdir())) == 1


@pytest.mark.parametrize(("readers", "workers"), [(2, 1), (4, 2)])
def test_concurrent_first_reads_give_one_cache_and_the_same_numbers(readers, workers, fresh_cache, cli, eval_cv):
    reference = cli(eval_cv)
    assert_success(reference)
    cache = fresh_cache.parent.parent / f"concurrent-{readers}" / "samples"
    env = _env(cache)
    procs = [_bench([*eval_cv, "--workers", workers], env) for _ in range(readers)]
    results = [p.communicate() for p in procs]
    assert [p.returncode for p in procs] == [0] * readers, [err for _, err in results]
    assert all(_numbers(out) == _numbers(reference.out) for out, _ in results)
    assert _temporaries(cache) == []
    folder = _only_cache(cache)
    sample_cache.verify(folder, sample_cache.read_meta(folder, json.loads((folder / "meta.json").read_text())["key"]))


@pytest.mark.slow  # two trainings at once: 35 s on 2 cores; the nightly runs it (pytest -m slow)
def test_two_table_processes_on_one_store_give_the_same_csv(embedded_root, tmp_path):
    store, env = tmp_path / "store", {**os.environ, "OMP_NUM_THREADS": "1"}
    args = ["table", "main", "--methods", "mtp", "--datasets", "argoverse2", "--override", "epochs=1"]
    procs = [_bench([*args, "--runs", store, "--out", tmp_path / f"out{i}"], env) for i in range(2)]
    results = [p.communicate() for p in procs]
    assert [p.returncode for p in procs] == [0, 0], [err for _, err in results]
    first, second = ((tmp_path / f"out{i}" / "table_main.csv").read_text() for i in range(2))
    assert first == second
    assert_no_non_finite(first)
    assert len([p for p in store.iterdir() if not p.name.startswith(".")]) == 1 and _temporaries(store) == []


def test_a_full_disk_under_the_sample_cache_is_a_note_and_the_numbers_come(fresh_cache, cli, eval_cv, monkeypatch):
    """ENOSPC while the optional cache is written: one note naming the file, the numbers all
    the same, and no cache or temporary left."""
    import errno

    from bench.core import digest

    reference = cli(eval_cv)
    assert_success(reference)
    monkeypatch.setenv("TRAJSET_BENCH_CACHE", str(fresh_cache.parent.parent / "full"))
    real_write = digest.DigestingWriter.write
    written = [0]

    def full_disk(self, data):  # the file system, not a dependency: full after 64 KiB
        if written[0] + len(data) > 64 * 1024:
            raise OSError(errno.ENOSPC, "No space left on device")
        written[0] += len(data)
        return real_write(self, data)

    monkeypatch.setattr(digest.DigestingWriter, "write", full_disk)
    again = cli(eval_cv)
    assert_success(again)
    assert _numbers(again.out) == _numbers(reference.out)
    notes = again.err.strip().splitlines()
    assert len(notes) == 1 and notes[0].startswith(NOTE) and "No space left on device" in notes[0]
    assert "going on without the parsed-sample cache" in notes[0] and "samples" in notes[0]
    samples = fresh_cache.parent.parent / "full" / "samples"
    assert not samples.exists() or list(samples.iterdir()) == []


def test_a_write_error_without_a_file_name_names_the_file(tmp_path, monkeypatch):
    """A write to an open handle that fails (EFBIG, ENOSPC) carries no file name; the atomic
    writer adds the path it was writing, for the one-line error."""
    import errno

    from bench.core import atomic

    target = tmp_path / "out" / "table.csv"

    def too_large(path, text):
        with atomic.atomic_path(path) as tmp, tmp.open("w") as fh:
            fh.write(text)
            raise OSError(errno.EFBIG, "File too large")

    with pytest.raises(OSError, match="File too large") as info:
        too_large(target, "a,b\n")
    assert info.value.filename == str(target) and info.value.strerror == "File too large"
    assert not (tmp_path / "out").exists()  # the folder it made is gone, with the temporary
