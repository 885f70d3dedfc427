"""Several files written as one unit: every file replaces its earlier version, or none does.

A table's CSV, its per-sample errors and its PNG (a figure's CSV and PNG) describe one
computation: a new CSV beside an older picture, or beside none, would show numbers no run
drew. `write_unit` writes every file to a temporary sibling first (`bench.core.atomic.
atomic_path`, so its temporary names and clean-up are the suite's), and renames them into
place only when all are written: a full disk or any other refusal while writing leaves every
earlier output as it was. A rename needs no space, but a folder can still refuse one (made
read-only under a running command), so the earlier versions are kept as hard links (copies
where the file system has none) until every rename succeeded, and put back otherwise.

The failure is one `OutputError` naming the file the file system refused, whichever writer
(numpy, matplotlib, a plain write) it came from.
"""

from __future__ import annotations

import contextlib
import os
import shutil
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from bench.core.atomic import atomic_path, remove_empty, temporary_prefix
from bench.core.errors import OutputError
from bench.core.outputs import MARKER_NAME, FolderKind, write_marker


@dataclass(frozen=True)
class UnitFile:
    """One file of a unit.

    Attributes:
        path: where the file goes.
        write: writes the file's whole content to the (temporary) path it is given.
        suffix: the temporary file's suffix, for writers that choose the format by it (`.png`).
    """

    path: Path
    write: Callable[[Path], object]
    suffix: str = ".tmp"


def text_file(path: Path, text: str) -> UnitFile:
    r"""A unit file holding `text` as UTF-8, line endings (`\n`) kept as given."""

    def write(tmp: Path) -> None:
        with tmp.open("w", encoding="utf-8", newline="") as fh:
            fh.write(text)

    return UnitFile(Path(path), write)


def bytes_file(path: Path, data: bytes, suffix: str = ".tmp") -> UnitFile:
    """A unit file holding `data`."""
    return UnitFile(Path(path), lambda tmp: tmp.write_bytes(data), suffix)


@dataclass
class _Progress:
    """How far a unit got, for naming the failed file and undoing the renames."""

    current: Path
    backups: dict[Path, Path] = field(default_factory=dict)  # target -> its earlier version, kept
    renamed: list[Path] = field(default_factory=list)
    markers: list[Path] = field(default_factory=list)


def write_unit(files: Sequence[UnitFile], *, mark: FolderKind | None = None) -> None:
    """Write `files` as one unit (module docstring). A folder this call creates for a file is
    marked as the suite's folder of kind `mark` (`bench.core.outputs`), when one is given.

    Raises:
        OutputError: the file system refused a file (a full disk, a read-only folder, ...):
            one line naming it; every earlier file is as it was, and no temporary file, no
            folder this call created and no half-written file is left.
    """
    files = [UnitFile(Path(f.path), f.write, f.suffix) for f in files]
    if not files:
        return
    created = _missing_folders([f.path.parent for f in files])
    to_mark = [(d, mark) for d in sorted({f.path.parent for f in files} & set(created))] if mark is not None else []
    progress = _Progress(current=files[0].path)
    try:
        _write_from(files, 0, progress, lambda: _prepare_renames(files, to_mark, progress))
    except BaseException as exc:
        _undo(progress)
        remove_empty(created)
        if isinstance(exc, OSError):
            raise OutputError(
                f"cannot write ({exc.strerror or exc}); the earlier outputs are left as they were",
                path=progress.current,
            ) from None
        raise
    for backup in progress.backups.values():
        with contextlib.suppress(OSError):
            backup.unlink()


def _missing_folders(folders: Sequence[Path]) -> list[Path]:
    """The folders (and their ancestors) that do not exist yet, deepest first, as
    `bench.core.atomic.make_parents` would create them."""
    missing: set[Path] = set()
    for folder in folders:
        p = folder
        while not p.exists() and p != p.parent:
            missing.add(p)
            p = p.parent
    return sorted(missing, key=lambda p: len(p.parts), reverse=True)


def _write_from(files: Sequence[UnitFile], i: int, progress: _Progress, before_renames: Callable[[], None]) -> None:
    """Write files[i:] to temporaries nested inside each other, so that they are renamed
    into place (as their `atomic_path` blocks end, the last file first) only after all are
    written, and all are deleted when any write fails."""
    if i == len(files):
        before_renames()
        return
    f = files[i]
    progress.current = f.path
    with atomic_path(f.path, suffix=f.suffix) as tmp:
        f.write(tmp)
        _write_from(files, i + 1, progress, before_renames)
        progress.current = f.path  # its rename, as this block ends
    progress.renamed.append(f.path)


def _prepare_renames(
    files: Sequence[UnitFile], to_mark: Sequence[tuple[Path, FolderKind]], progress: _Progress
) -> None:
    """With every file written: mark the new folders, and keep each earlier version of a
    file (a hard link costs no space) so a failed rename can be undone."""
    for folder, kind in to_mark:
        progress.current = folder / MARKER_NAME
        progress.markers.append(progress.current)  # before the write: a half-written one goes too
        write_marker(folder, kind)
    for f in files:
        if not f.path.is_file():
            continue
        # named as atomic.py names its temporaries, so the next writer sweeps it if we die here
        backup = f.path.with_name(temporary_prefix(f.path).replace(".tmp-", ".old-", 1) + "unit")
        with contextlib.suppress(FileNotFoundError):
            backup.unlink()  # a leftover of an earlier process with this pid
        progress.current = f.path
        try:
            os.link(f.path, backup)
        except OSError:  # a file system without hard links
            shutil.copy2(f.path, backup)
        progress.backups[f.path] = backup


def _undo(progress: _Progress) -> None:
    """Put back the earlier version of every file already renamed into place (or remove the
    new one where there was none), and remove the kept versions and the markers written."""
    for path in reversed(progress.renamed):
        backup = progress.backups.pop(path, None)
        with contextlib.suppress(OSError):
            if backup is not None:
                os.replace(backup, path)
            else:
                path.unlink()
    for backup in progress.backups.values():
        with contextlib.suppress(OSError):
            backup.unlink()
    for marker in progress.markers:
        with contextlib.suppress(OSError):
            marker.unlink()
