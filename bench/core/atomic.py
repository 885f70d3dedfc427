"""Atomic file writes: write to a temporary sibling, then rename into place, so an
interrupted run never leaves a half-written result.

Parent folders created for a write are removed again when the write fails, so a failed
command leaves nothing behind. Folders are replaced only under the rules of `bench.core.outputs`.

A writer killed outright (SIGKILL, a lost node) cannot clean up, so every temporary name
carries its writer's host and pid: `.<name>.tmp-<host>-<pid>-<random>`. The next writer of the
same `<name>` removes the temporaries of writers on its host whose process is gone
(`sweep_dead_temporaries`) and leaves a live writer's alone.
"""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import socket
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Final

from bench.core.outputs import FolderKind, check_replaceable_dir, write_marker

# The host part of a temporary name: the host name without anything that could clash with
# the name's separators.
HOST: Final = re.sub(r"[^A-Za-z0-9]", "", socket.gethostname())[:32] or "host"


def temporary_prefix(path: Path) -> str:
    """The name prefix of this process's temporaries for `path`: `.<name>.tmp-<host>-<pid>-`."""
    return f".{Path(path).name}.tmp-{HOST}-{os.getpid()}-"


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's process: alive
        return True
    return True


def sweep_dead_temporaries(path: Path) -> list[Path]:
    """Remove the temporaries (files or folders) that writers of `path` on this host left
    when they died (their pid is no longer running); returns what was removed. A live
    writer's temporaries, another host's, and anything not named by `temporary_prefix`
    are left alone."""
    path = Path(path)
    pattern = re.compile(rf"^\.{re.escape(path.name)}\.(?:tmp|old)-{HOST}-(\d+)-")
    removed: list[Path] = []
    try:
        entries = list(os.scandir(path.parent))
    except OSError:
        return removed
    for entry in entries:
        match = pattern.match(entry.name)
        if match is None or int(match.group(1)) == os.getpid() or _alive(int(match.group(1))):
            continue
        target = Path(entry.path)
        with contextlib.suppress(OSError):
            if entry.is_dir(follow_symlinks=False):
                shutil.rmtree(target)
            else:
                target.unlink()
            removed.append(target)
    return removed


def _name_the_file(exc: BaseException, path: Path) -> None:
    """An OSError raised by a write to an open handle (a full disk: ENOSPC, EFBIG) names no
    file; give it the path being written, so the one-line error says where."""
    if isinstance(exc, OSError) and exc.filename is None:
        exc.filename = str(path)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def make_parents(folder: Path) -> list[Path]:
    """Create `folder` and its missing ancestors; returns those created, deepest first."""
    missing = []
    p = Path(folder)
    while not p.exists() and p != p.parent:
        missing.append(p)
        p = p.parent
    folder.mkdir(parents=True, exist_ok=True)
    return missing


def remove_empty(folders: list[Path]) -> None:
    """Remove the folders `make_parents` created, deepest first, where they are still empty."""
    for p in folders:
        with contextlib.suppress(OSError):
            p.rmdir()


@contextlib.contextmanager
def atomic_path(path: Path, suffix: str = ".tmp") -> Iterator[Path]:
    """Yield a temporary path beside `path`; on success rename it to `path`, on error delete it.

    `suffix` lets writers that insist on an extension (numpy's `.npz`) keep it.
    """
    path = Path(path)
    created = make_parents(path.parent)
    sweep_dead_temporaries(path)
    try:
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=temporary_prefix(path), suffix=suffix)
    except BaseException:
        remove_empty(created)
        raise
    os.close(fd)
    try:
        yield Path(tmp)
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp creates 0600; give the result normal permissions
        os.replace(tmp, path)
    except BaseException as exc:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        remove_empty(created)
        _name_the_file(exc, path)
        raise


def write_text_atomic(path: Path, text: str) -> None:
    r"""Write `text` (with `\n` line endings kept as given) to `path` atomically."""
    with atomic_path(path) as tmp, tmp.open("w", newline="") as fh:
        fh.write(text)


def write_bytes_atomic(path: Path, data: bytes) -> None:
    """Write `data` to `path` atomically."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


@contextlib.contextmanager
def atomic_dir(path: Path, kind: FolderKind) -> Iterator[Path]:
    """Yield a temporary folder beside `path`; on success it is marked as `kind` and replaces
    `path`, on error it is deleted.

    An existing `path` is replaced only when it is empty or carries the marker of `kind`
    (`bench.core.outputs`); otherwise `OutputError` is raised before anything is written.
    """
    path = Path(path)
    check_replaceable_dir(path, kind)
    created = make_parents(path.parent)
    sweep_dead_temporaries(path)
    try:
        tmp = Path(tempfile.mkdtemp(dir=path.parent, prefix=temporary_prefix(path)))
    except BaseException:
        remove_empty(created)
        raise
    try:
        yield tmp
        write_marker(tmp, kind)
        os.chmod(tmp, 0o777 & ~_umask())
        if path.exists():
            check_replaceable_dir(path, kind)  # it may have changed while we worked
            old = path.with_name(temporary_prefix(path).replace(".tmp-", ".old-", 1) + "0")
            os.replace(path, old)
            os.replace(tmp, path)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, path)
    except BaseException as exc:
        shutil.rmtree(tmp, ignore_errors=True)
        remove_empty(created)
        _name_the_file(exc, path)
        raise
