"""Content digests of cache files: recorded when a cache is written, checked when it is read.

A cache that fails the check is treated as absent by its reader (read again or rebuilt, with
a one-line notice), so no number is ever computed from a damaged copy: a shifted column, a
flipped bit, a truncated sync. The digest is BLAKE2b with a 16-byte output (hashlib, in the
standard library): at about 1 GB/s on one core it is not the bottleneck of a cache read
(docs/reliability.md gives the measured warm-read rates), and it is a cryptographic hash, so
unlike a CRC no ordinary damage pattern can leave it unchanged.
"""

from __future__ import annotations

import hashlib
from collections.abc import Mapping
from pathlib import Path
from typing import IO, Any, Final

ALGORITHM: Final = "blake2b-128"
_CHUNK: Final = 1 << 22  # 4 MiB reads: large enough that the per-call overhead vanishes


def _hasher() -> Any:
    return hashlib.blake2b(digest_size=16)


def file_digest(path: Path) -> str:
    """The hex digest (`ALGORITHM`) of the bytes of the file at `path`."""
    h = _hasher()
    with Path(path).open("rb") as fh:
        while chunk := fh.read(_CHUNK):
            h.update(chunk)
    return str(h.hexdigest())


def bytes_digest(data: bytes) -> str:
    """The hex digest (`ALGORITHM`) of `data`."""
    h = _hasher()
    h.update(data)
    return str(h.hexdigest())


class DigestingWriter:
    """A binary file opened for writing that hashes what is written to it, so a writer that
    streams a column gets its digest without reading the file back."""

    def __init__(self, path: Path) -> None:
        self._fh: IO[bytes] = Path(path).open("wb")  # noqa: SIM115 - closed by close(), like a file
        self._hash = _hasher()

    def write(self, data: bytes) -> int:
        """Write `data` and add it to the digest; returns the byte count."""
        self._hash.update(data)
        return self._fh.write(data)

    def close(self) -> None:
        """Close the file."""
        self._fh.close()

    def hexdigest(self) -> str:
        """The digest of everything written so far."""
        return str(self._hash.hexdigest())


def digest_problem(folder: Path, expected: Mapping[str, str]) -> str | None:
    """None when every file of `expected` (name relative to `folder` -> hex digest) exists
    and has that digest; else a short description of the first one that does not."""
    for name, want in sorted(expected.items()):
        path = Path(folder) / name
        if not path.is_file():
            return f"{name} is missing"
        if file_digest(path) != want:
            return f"{name} does not match its recorded {ALGORITHM} digest (the file changed after it was written)"
    return None
