"""Where the suite may write, checked before any work starts.

The rules, one place for every command:

- A folder the suite creates (a feature cache, a run, the embedded dataset, a table folder)
  carries a marker file, `.trajset-bench.json`, naming its kind and format version. The suite
  replaces or writes into an existing folder only when it carries the marker of the same
  kind, or is empty. Anything else is refused with one line and nothing is touched.
- A folder the suite writes whole (a dataset from `data generate`) also records the files it
  wrote, in its marker (`files`: relative path -> size in bytes; `record_files`). Such a
  folder is replaced only while it holds those files and no other: a file a user added
  beside them, or one whose size changed, is refused by name, since replacing the folder
  would delete it. A folder written before the suite kept the record is replaced as before.
- No output may equal, lie inside or contain a dataroot: a user's dataset is never written to.
- Output locations are checked before the work (the parent is a folder, the path is not of
  the wrong type), so a long computation never ends in a failed write.
- A command's default output goes into one output folder, `$TRAJSET_BENCH_OUT`, else
  `./trajset-out` (gitignored), one subfolder per command (`default_output`). The stored
  results (`results/`: the goldens) are never a default and never an `--out`
  (`check_outside_stored`); only an explicit `--update-goldens` rewrites them.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Final, Literal

from bench.core.errors import OutputError

MARKER_NAME: Final = ".trajset-bench.json"
OUTPUT_ENV: Final = "TRAJSET_BENCH_OUT"
DEFAULT_OUTPUT_ROOT: Final = Path("trajset-out")  # relative: under the folder the command runs in; in .gitignore
MARKER_FORMAT: Final = 1
FolderKind = Literal["embedded_dataset", "feature_cache", "run", "tables", "sample_cache"]


def write_marker(folder: Path, kind: FolderKind, *, files: Mapping[str, int] | None = None) -> None:
    """Mark `folder` as created by the suite, as a folder of `kind`; `files` records what the
    suite wrote there (`record_files`). Without `files`, a record already in a marker of the
    same kind is kept: `atomic_dir` marks the folder again after its writer recorded it."""
    path = Path(folder) / MARKER_NAME
    if files is None and read_marker(folder) == kind:
        try:
            files = _marker_files(path)
        except ValueError:
            files = None  # a damaged record vouches for nothing: the folder is marked without one
    if files is None:
        path.write_text(json.dumps({"kind": kind, "format": MARKER_FORMAT}) + "\n")
        return
    record = {"kind": kind, "format": MARKER_FORMAT, "files": dict(sorted(files.items()))}
    path.write_text(json.dumps(record, separators=(",", ":")) + "\n", encoding="utf-8")


def _marker_files(path: Path) -> dict[str, int] | None:
    """The `files` record of the marker at `path`: None when it has none; `ValueError` when
    it is not a mapping of relative path to size."""
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except OSError:
        return None
    files = data.get("files") if isinstance(data, dict) else None
    if files is None:
        return None
    if not isinstance(files, dict) or not all(
        isinstance(k, str) and isinstance(v, int) and not isinstance(v, bool) for k, v in files.items()
    ):
        raise ValueError("its files record is not a mapping of path to size")
    return {str(k): int(v) for k, v in files.items()}


def read_marker(folder: Path) -> str | None:
    """The kind recorded by the suite's marker in `folder`, or None when it has none (or an
    unreadable one, which is treated as no marker)."""
    path = Path(folder) / MARKER_NAME
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    kind = data.get("kind") if isinstance(data, dict) else None
    return kind if isinstance(kind, str) else None


def _listing(folder: Path) -> dict[str, int]:
    """Every file under `folder` (links not followed), as `/`-joined relative path -> size in
    bytes; the suite's own marker is left out."""
    out: dict[str, int] = {}
    stack = [(Path(folder), "")]
    while stack:
        here, prefix = stack.pop()
        with os.scandir(here) as entries:
            for entry in entries:
                rel = prefix + entry.name
                if entry.is_dir(follow_symlinks=False):
                    stack.append((Path(entry.path), rel + "/"))
                else:
                    out[rel] = entry.stat(follow_symlinks=False).st_size
    out.pop(MARKER_NAME, None)
    return out


def record_files(folder: Path, kind: FolderKind) -> None:
    """Mark `folder` as `kind` with a record of every file now under it (see the module
    docstring), so that replacing the folder later can tell the files the suite wrote from
    files a user added. Call it when the folder is complete, before it is renamed into place."""
    write_marker(folder, kind, files=_listing(folder))


def _recorded_files(path: Path, flag: str) -> dict[str, int] | None:
    """The record of the files the suite wrote into `path`, None when it keeps none."""
    try:
        return _marker_files(path / MARKER_NAME)
    except ValueError:  # the kind was readable, the record is not: the suite cannot vouch for the files
        raise OutputError(
            f"{flag}: the record of the files trajset-bench wrote there ({MARKER_NAME}) is damaged, so the suite "
            "cannot tell them from yours; move your files out, or remove the folder yourself",
            path=path,
        ) from None


def check_recorded_files(path: Path, *, flag: str = "--out") -> None:
    """Refuse (`OutputError` naming the first such file) a suite folder that holds a file the
    suite did not write, or one whose size changed since; a folder without a record passes."""
    path = Path(path)
    recorded = _recorded_files(path, flag)
    if recorded is None:
        return
    try:
        now = _listing(path)
    except OSError as exc:
        raise OutputError(f"cannot read the folder ({exc.strerror or exc})", path=path) from None
    added = sorted(set(now) - set(recorded))
    if added:
        raise OutputError(
            f"{flag} holds {len(added)} file(s) trajset-bench did not write there (first: {added[0]}); replacing "
            "the folder would delete them, so move them out or choose another location",
            path=path,
        )
    changed = sorted(k for k in now.keys() & recorded.keys() if now[k] != recorded[k])
    if changed:
        raise OutputError(
            f"{flag}: {changed[0]} changed since trajset-bench wrote it ({len(changed)} file(s) changed); "
            "replacing the folder would lose the change, so copy it elsewhere or choose another location",
            path=path,
        )


def describe_contents(folder: Path) -> str:
    """What a folder holds, for the note that says what is replaced: `N files in a/, b/, c.json`."""
    folder = Path(folder)
    try:
        count = len(_listing(folder))
        top = sorted(e.name + ("/" if e.is_dir() else "") for e in folder.iterdir() if e.name != MARKER_NAME)
    except OSError as exc:
        return f"a folder that cannot be listed ({exc.strerror or exc})"
    shown = ", ".join(top[:6]) + (f", ... ({len(top) - 6} more)" if len(top) > 6 else "")
    return f"{count} file{'s' if count != 1 else ''} in {shown}" if top else "nothing"


def output_root() -> Path:
    """The folder every command writes into by default: `$TRAJSET_BENCH_OUT`, else `./trajset-out`."""
    env = os.environ.get(OUTPUT_ENV)
    return Path(env) if env else DEFAULT_OUTPUT_ROOT


def default_output(command: str) -> Path:
    """The default output folder of `command` (`table`, `compare`, `train`, ...): `output_root() / command`."""
    return output_root() / command


def check_outside_stored(out: Path, stored: Path, flag: str = "--out") -> None:
    """Refuse (`OutputError` naming `flag`) an output `out` that equals or lies inside the
    stored results folder `stored` (the goldens, `results/`): they change only through
    `--update-goldens`, never as a command's output."""
    target, root = _resolved(out), _resolved(stored)
    if target == root or root in target.parents:
        raise OutputError(
            f"{flag} is or lies inside the stored results {stored} (the goldens), which change only with --update-goldens; "
            f"leave {flag} out (default {output_root()}/<command>) or choose another folder",
            path=out,
        )


def _resolved(path: Path | str) -> Path:
    return Path(path).expanduser().resolve(strict=False)


def overlapping_dataroot(out: Path | str, dataroots: Iterable[Path | str | None]) -> Path | None:
    """The first dataroot that `out` equals, lies inside or contains, or None."""
    target = _resolved(out)
    for root in dataroots:
        if root is None:
            continue
        r = _resolved(root)
        if target == r or r in target.parents or target in r.parents:
            return Path(root)
    return None


def check_not_dataroot(out: Path, dataroots: Iterable[Path | str | None], flag: str) -> None:
    """Refuse (`OutputError` naming `flag`) an output `out` that equals, lies inside or contains a dataroot."""
    root = overlapping_dataroot(out, dataroots)
    if root is not None:
        raise OutputError(
            f"{flag} overlaps the dataroot {root} (it equals, lies inside or contains it); "
            "the suite never writes into a dataset; choose another location",
            path=out,
        )


def _nearest_existing(path: Path) -> Path:
    p = _resolved(path)
    while not p.exists() and p != p.parent:
        p = p.parent
    return p


def _check_parent(path: Path) -> None:
    """The nearest existing ancestor of `path` must be a writable folder."""
    anchor = _nearest_existing(path.parent)
    if not anchor.is_dir():
        raise OutputError(f"cannot write here: {anchor} is a file, not a folder", path=path)
    if not os.access(anchor, os.W_OK | os.X_OK):
        raise OutputError(f"cannot write here: the folder {anchor} is not writable", path=path)


def check_output_file(path: Path, *, dataroots: Iterable[Path | str | None] = (), flag: str = "--out") -> None:
    """Refuse an output file that is a folder, whose parent is a file or not writable, or
    that lies inside a dataroot; an existing file the user named is replaced."""
    path = Path(path)
    check_not_dataroot(path, dataroots, flag)
    if path.is_dir():
        raise OutputError(f"{flag} is a folder; give a file name", path=path)
    if path.exists() and not path.is_file():
        raise OutputError(f"{flag} exists and is not a regular file", path=path)
    _check_parent(path)


def check_output_dir(
    path: Path, kind: FolderKind, *, dataroots: Iterable[Path | str | None] = (), flag: str = "--out"
) -> None:
    """Refuse an output folder that overlaps a dataroot, is a file, or exists with content the
    suite did not write as a folder of `kind` (see the module docstring)."""
    path = Path(path)
    check_not_dataroot(path, dataroots, flag)
    check_replaceable_dir(path, kind, flag=flag)
    _check_parent(path)


def check_replaceable_dir(path: Path, kind: FolderKind, *, flag: str = "--out") -> None:
    """Refuse unless `path` is absent, an empty folder, or a folder marked as `kind` that holds
    only the files the suite recorded writing there (`check_recorded_files`)."""
    path = Path(path)
    if not path.exists():
        return
    if not path.is_dir():
        raise OutputError(f"{flag} exists and is not a folder", path=path)
    found = read_marker(path)
    if found == kind:
        check_recorded_files(path, flag=flag)
        return
    try:
        empty = not any(path.iterdir())
    except OSError as exc:
        raise OutputError(f"cannot read the folder ({exc.strerror})", path=path) from None
    if empty:
        return
    what = f"a trajset-bench {found.replace('_', ' ')} folder" if found else "a folder trajset-bench did not create"
    raise OutputError(
        f"{flag} is {what}, not a {kind.replace('_', ' ')} folder; the suite replaces only its own "
        "folders, so choose a new or empty location",
        path=path,
    )


def claim_dir(path: Path, kind: FolderKind) -> bool:
    """Make `path` a marked folder of `kind` to write into in place (a run); returns whether
    this call created it, so a caller that fails before writing can remove it again."""
    path = Path(path)
    check_replaceable_dir(path, kind)
    created = not path.exists()
    path.mkdir(parents=True, exist_ok=True)
    if read_marker(path) != kind:
        write_marker(path, kind)
    return created
