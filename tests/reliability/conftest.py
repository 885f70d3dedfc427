"""The reliability catalogue's shared checks (issue 8).

Every catalogue case runs one CLI command in-process on a broken input and asserts the
guarantees of docs/reliability.md:

- exit status 2 and exactly one stderr line, `trajset-bench: error: ...`, naming the file
  (or the option) at fault;
- no traceback (an uncaught exception fails the test by itself);
- nothing partial left behind, and the user's files and earlier results untouched
  (`Snapshot` hashes a folder before the command and compares after);
- no NaN or infinity in anything printed.
"""

from __future__ import annotations

import hashlib
import re
import shutil
from dataclasses import dataclass
from pathlib import Path

import pytest

from bench.cli.main import main

NON_FINITE = re.compile(r"(?<![A-Za-z_])(nan|NaN|inf|Infinity|-inf)(?![A-Za-z_])")


@dataclass(frozen=True)
class Result:
    code: int
    out: str
    err: str


def run_cli(argv: list[str], capsys: pytest.CaptureFixture[str]) -> Result:
    """Run `trajset-bench argv` in this process; stdout and stderr captured."""
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return Result(code, out, err)


def assert_no_non_finite(text: str) -> None:
    """No bare NaN / inf token in `text` (an error message may quote one only inside words
    such as 'non-finite', or as `= NaN` when naming the bad input)."""
    for line in text.splitlines():
        if line.startswith("trajset-bench: error:"):
            continue  # the error line names the bad value on purpose
        assert not NON_FINITE.search(line), f"non-finite value in output: {line!r}"


def assert_user_error(result: Result, *needles: str) -> str:
    """Exit 2, one stderr line starting `trajset-bench: error:`, containing every needle."""
    assert result.code == 2, f"exit {result.code}, stdout {result.out!r}, stderr {result.err!r}"
    lines = result.err.strip("\n").split("\n")
    assert len(lines) == 1 and lines[0].startswith("trajset-bench: error:"), result.err
    assert "Traceback" not in result.err
    for needle in needles:
        assert str(needle) in lines[0], f"{needle!r} not in {lines[0]!r}"
    assert_no_non_finite(result.out)
    return lines[0]


def assert_success(result: Result) -> None:
    """Exit 0 and finite output."""
    assert result.code == 0, f"exit {result.code}: {result.err}"
    assert_no_non_finite(result.out)


class Snapshot:
    """Every file and folder under `root`, with sizes and content hashes, to compare later."""

    def __init__(self, root: Path) -> None:
        self.root = Path(root)
        self.before = self.take()

    def take(self) -> dict[str, str]:
        if not self.root.exists():
            return {}
        out: dict[str, str] = {".": "dir"}
        for p in sorted(self.root.rglob("*")):
            rel = str(p.relative_to(self.root))
            out[rel] = "dir" if p.is_dir() else hashlib.sha1(p.read_bytes()).hexdigest()
        return out

    def assert_unchanged(self) -> None:
        after = self.take()
        added = sorted(set(after) - set(self.before))
        removed = sorted(set(self.before) - set(after))
        changed = sorted(k for k in set(after) & set(self.before) if after[k] != self.before[k])
        assert not (added or removed or changed), (
            f"{self.root}: added {added[:5]}, removed {removed[:5]}, changed {changed[:5]}"
        )


def copy_tree(src: Path, dst: Path) -> Path:
    """A private copy of a dataset folder to corrupt."""
    shutil.copytree(src, dst)
    return dst


def copy_nuscenes_tables(src: Path, root: Path) -> Path:
    """The nuScenes dataroot `src` at `root`: tables, split file and mask PNGs copied, the
    map expansions (13 MB, read only for DAC and rasters) linked until a case copies them."""
    shutil.copytree(src / "v1.0-mini", root / "v1.0-mini")
    (root / "maps").mkdir()
    for item in (src / "maps").iterdir():
        if item.name == "expansion":
            (root / "maps" / "expansion").symlink_to(item, target_is_directory=True)
        elif item.is_dir():
            shutil.copytree(item, root / "maps" / item.name)
        else:
            shutil.copy2(item, root / "maps" / item.name)
    return root


@pytest.fixture
def cli(capsys: pytest.CaptureFixture[str]):
    """`cli(argv)` -> Result."""
    return lambda argv: run_cli(list(argv), capsys)
