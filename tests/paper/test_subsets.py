"""The tiny real subsets' manifest, fetch and verify (`bench/paper/subsets.py`, `trajset-bench data subsets`).

The fetch tests serve copies of ../shared/data files from a local HTTP server on 127.0.0.1 laid
out as the public sources are (the git repositories' paths, the Argoverse 1.1 sample as a tar.gz)
and point the manifest's sources at it.
"""

from __future__ import annotations

import functools
import http.server
import io
import json
import shutil
import subprocess
import sys
import tarfile
import threading
from collections.abc import Iterator
from pathlib import Path

import pytest

from bench.cli.main import main as cli_main
from bench.core.errors import DataFormatError
from bench.paper.subsets import MANIFEST, Manifest, fetch, load_manifest, run_fetch, verify

SERVED = ("av2/sensor_logs", "argoverse1/forecasting_sample")


class _QuietHandler(http.server.SimpleHTTPRequestHandler):
    def log_message(self, format: str, *args: object) -> None:  # noqa: A002 - the base class's name
        """Keep the test output clean."""


@pytest.fixture
def server(tmp_path: Path) -> Iterator[tuple[str, Path]]:
    """(base URL, served folder): an HTTP server on 127.0.0.1, an ephemeral port, in a thread."""
    root = tmp_path / "served"
    root.mkdir()
    httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), functools.partial(_QuietHandler, directory=str(root)))
    thread = threading.Thread(target=httpd.serve_forever, daemon=True)
    thread.start()
    try:
        yield f"http://127.0.0.1:{httpd.server_address[1]}", root
    finally:
        httpd.shutdown()
        httpd.server_close()
        thread.join()


def _mirror(manifest: Manifest, shared: Path, served: Path, base: str, subsets: tuple[str, ...]) -> Manifest:
    """Lay out `subsets`' files under `served` as their sources hold them; the manifest pointed there."""
    urls = {}
    for f in manifest.files(subsets):
        source = manifest.sources[f.source]
        if source.kind == "git":
            dest = served / f.source / str(f.remote)
            dest.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(shared / f.path, dest)
            urls[f.source] = f"{base}/{f.source}/"
        else:
            urls[f.source] = f"{base}/{f.source}.tar.gz"
    for name in urls:
        if manifest.sources[name].kind == "archive":
            with tarfile.open(served / f"{name}.tar.gz", "w:gz") as tar:
                # A member the manifest does not list: members are matched by sha256, the rest ignored.
                extra = b"not one of the subset's files"
                info = tarfile.TarInfo("forecasting_sample/EXTRA.txt")
                info.size = len(extra)
                tar.addfile(info, io.BytesIO(extra))
                for f in manifest.files(subsets):
                    if f.source == name:
                        tar.add(shared / f.path, arcname=str(f.remote))
    return manifest.with_urls(urls)


def _files_under(root: Path) -> set[str]:
    return {p.relative_to(root).as_posix() for p in root.rglob("*") if p.is_file()}


@pytest.mark.realdata
def test_the_manifest_lists_every_shared_file_and_they_verify(shared_data: Path, capsys):
    manifest = load_manifest()
    assert {f.path for f in manifest.files()} == _files_under(shared_data) - {"README.md"}
    assert set(manifest.subsets) == {
        "argoverse1/forecasting_sample",
        "av2/sensor_logs",
        "av2/motion_forecasting",
        "scenarionet/nuscenes-mini",
        "scenarionet/waymo",
        "nuscenes/prediction_scenes.json",
        "nuscenes/drivable_area",
    }
    assert cli_main(["data", "subsets", "verify", str(shared_data)]) == 0
    assert "all 28 files" in capsys.readouterr().out


def test_every_git_source_is_a_pinned_raw_github_commit():
    manifest = load_manifest()
    for source in manifest.sources.values():
        if source.kind == "git":
            owner_repo_commit = str(source.url).removeprefix("https://raw.githubusercontent.com/").rstrip("/")
            commit = owner_repo_commit.split("/")[-1]
            assert len(owner_repo_commit.split("/")) == 3 and len(commit) == 40, source
    assert MANIFEST.name == "subsets.sha256.json"


@pytest.mark.realdata
def test_fetch_from_a_local_server_verifies_and_resumes(shared_data: Path, server, tmp_path: Path, capsys):
    base, served = server
    manifest = _mirror(load_manifest(), shared_data, served, base, SERVED)
    out = tmp_path / "data"
    report = fetch(out, manifest, SERVED, progress=io.StringIO())
    assert report.problems == () and len(report.downloaded) == len(manifest.files(SERVED)) == 14
    assert verify(out, manifest, SERVED) == []
    assert not [p for p in out.rglob("*") if p.name.startswith(".")]  # no temporary file left behind
    for f in manifest.files(SERVED):
        assert (out / f.path).read_bytes() == (shared_data / f.path).read_bytes()
    # A second run downloads nothing: every file is already verified.
    (served / "av2-api").rename(served / "gone")
    again = fetch(out, manifest, SERVED)
    assert again.downloaded == () and again.problems == () and len(again.present) == 14


@pytest.mark.realdata
def test_fetch_never_overwrites_a_different_file(shared_data: Path, server, tmp_path: Path, capsys):
    base, served = server
    manifest = _mirror(load_manifest(), shared_data, served, base, SERVED)
    out = tmp_path / "data"
    mine = out / manifest.files(["av2/sensor_logs"])[0].path
    mine.parent.mkdir(parents=True)
    mine.write_bytes(b"the user's own file")
    assert run_fetch(out, manifest, ["av2/sensor_logs"]) == 1
    err = capsys.readouterr().err
    assert f"{mine}: differs from the manifest" in err and "not overwritten" in err
    assert mine.read_bytes() == b"the user's own file"
    assert verify(out, manifest, ["av2/sensor_logs"]) == [
        f"{mine}: differs from the manifest (19 bytes, expected {manifest.files(['av2/sensor_logs'])[0].size_bytes})"
    ]


@pytest.mark.realdata
def test_a_served_file_that_differs_is_not_placed(shared_data: Path, server, tmp_path: Path):
    base, served = server
    manifest = _mirror(load_manifest(), shared_data, served, base, ("av2/sensor_logs",))
    first = manifest.files(["av2/sensor_logs"])[0]
    remote = served / "av2-api" / str(first.remote)
    data = bytearray(remote.read_bytes())
    data[100] ^= 0xFF
    remote.write_bytes(bytes(data))
    out = tmp_path / "data"
    report = fetch(out, manifest, ["av2/sensor_logs"])
    assert len(report.problems) == 1 and str(out / first.path) in report.problems[0]
    assert "does not match the manifest" in report.problems[0]
    assert not (out / first.path).exists()
    assert not [p for p in out.rglob(".*")]
    assert len(report.downloaded) == len(manifest.files(["av2/sensor_logs"])) - 1


def test_an_unreachable_or_unknown_source_is_named(tmp_path: Path):
    raw = json.loads(MANIFEST.read_text())
    raw["sources"]["av2-api"] = {"kind": "unknown", "note": "no public copy found"}
    raw["sources"]["scenarionet"]["base_url"] = "http://127.0.0.1:9/"  # the discard port: nothing listens
    path = tmp_path / "manifest.json"
    path.write_text(json.dumps(raw))
    manifest = load_manifest(path)
    out = tmp_path / "data"
    report = fetch(out, manifest, ["av2/motion_forecasting", "scenarionet/nuscenes-mini"])
    assert len(report.problems) == 2 + 5 and report.downloaded == ()
    assert "no public source is known (no public copy found)" in report.problems[0]
    assert "cannot download http://127.0.0.1:9/scenarionet/tests/test_dataset/" in report.problems[2]
    assert not out.exists() or not _files_under(out)


def test_a_manifest_cannot_write_outside_its_folder(tmp_path: Path):
    raw = json.loads(MANIFEST.read_text())
    raw["subsets"]["av2/sensor_logs"][0]["path"] = "../escape.feather"
    path = tmp_path / "manifest.json"
    path.write_text(json.dumps(raw))
    with pytest.raises(DataFormatError, match="not a plain relative path"):
        load_manifest(path)


@pytest.fixture
def shared_copy(shared_data: Path, tmp_path: Path) -> Path:
    copy = tmp_path / "copy"
    shutil.copytree(shared_data, copy)
    return copy


@pytest.mark.realdata
def test_verify_fails_on_one_changed_byte_naming_the_file(shared_copy: Path, capsys):
    changed = shared_copy / "scenarionet" / "nuscenes-mini" / "sd_nuscenes_v1.0-mini_scene-0553.pkl"
    data = bytearray(changed.read_bytes())
    data[len(data) // 2] ^= 0x01
    changed.write_bytes(bytes(data))
    assert cli_main(["data", "subsets", "verify", str(shared_copy)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"subsets: {changed}: differs from the manifest (sha256 ")


@pytest.mark.realdata
def test_verify_fails_on_a_missing_file_naming_it(shared_copy: Path, capsys):
    missing = shared_copy / "nuscenes" / "drivable_area" / "boston_drivable_area.json"
    missing.unlink()
    assert cli_main(["data", "subsets", "verify", str(shared_copy)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"subsets: {missing}: missing"]


@pytest.mark.realdata
def test_the_workflow_step_needs_only_the_standard_library(shared_data: Path):
    # `python -S`: no site-packages (no numpy), as on the runner before anything is installed
    repo = Path(__file__).resolve().parents[2]
    done = subprocess.run(
        [sys.executable, "-S", "-m", "bench.paper.subsets", "verify", str(shared_data), "--only", "av2/sensor_logs"],
        cwd=repo,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr
    assert "all 8 files" in done.stdout
