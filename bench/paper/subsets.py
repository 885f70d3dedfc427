"""The tiny real subsets: fetch them from their public sources and verify them by sha256.

`results/nightly/subsets.sha256.json` (shipped with the package) lists every file of each subset,
laid out as in `../shared/data` (its README), with its size, its sha256 and its public source:
a git repository at a pinned commit (the file's URL is the source's `base_url` + the file's
`remote` path: raw.githubusercontent.com/<owner>/<repo>/<commit>/<path>), an archive whose
members are matched by sha256, or `unknown` (a file no public copy of was found: fetch says so and
never guesses a URL).

`trajset-bench data subsets fetch DIR` downloads what is missing into DIR, each file to a
temporary sibling renamed into place only once its sha256 matches, so an interrupted fetch leaves
no partial file and a second run resumes (files that already verify are skipped). A file in DIR
that differs from the manifest is the user's: it is reported, never overwritten.
`trajset-bench data subsets verify DIR` checks a folder: exit 0 when every file matches, exit 1
with one line naming the first file that differs or is missing.

Standard library only (urllib, tarfile, hashlib), so the nightly workflow runs it as
`python -m bench.paper.subsets fetch DIR` before anything else is installed.
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import io
import json
import sys
import tarfile
import urllib.error
import urllib.parse
import urllib.request
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path, PurePosixPath
from typing import Final, Literal, TextIO

from bench.core.atomic import atomic_path
from bench.core.errors import BenchError, DataFormatError, MissingDataError

# The manifest lives in the `results` package beside the nightly goldens (package data), found
# from this file so that a bare checkout (the workflow's fetch step) needs nothing installed.
MANIFEST: Final = (
    Path(__file__).resolve().parents[2] / "results" / "nightly" / "subsets.sha256.json"
)  # bench/paper/ -> the checkout
MANIFEST_FORMAT: Final = 1
EXIT_MISMATCH: Final = 1  # verify: a file differs or is missing; fetch: some file could not be placed
CHUNK_BYTES: Final = 1 << 20
TIMEOUT_S: Final = 60.0  # per network read; a stalled server fails the file instead of hanging the nightly
ARCHIVE_MAX_BYTES: Final = 256 << 20  # refuse to buffer a larger archive (the Argoverse sample is ~0.4 MB)
SourceKind = Literal["git", "archive", "unknown"]


@dataclass(frozen=True)
class Source:
    """Where files come from.

    Attributes:
        name: the manifest's key for it.
        kind: `git` (raw files at a pinned commit), `archive` (one tar.gz) or `unknown`.
        url: `git`: the base URL the files' `remote` paths are joined to; `archive`: the
            archive's URL; `unknown`: None.
        note: provenance in words (repository, commit date, licence, what is not pinned).
    """

    name: str
    kind: SourceKind
    url: str | None
    note: str


@dataclass(frozen=True)
class SubsetFile:
    """One file of a subset.

    Attributes:
        path: POSIX path relative to the data folder (`av2/sensor_logs/<log>/city_SE3_egovehicle.feather`).
        size_bytes: its size.
        sha256: its sha256, lower-case hex.
        source: the `Source.name` it comes from.
        remote: its path in the source (git: below the base URL; archive: the member name expected).
    """

    path: str
    size_bytes: int
    sha256: str
    source: str
    remote: str | None


@dataclass(frozen=True)
class Manifest:
    """The parsed manifest: sources by name, and each subset's files in a fixed order."""

    path: Path
    sources: Mapping[str, Source]
    subsets: Mapping[str, tuple[SubsetFile, ...]]

    def files(self, subsets: Sequence[str] | None = None) -> list[SubsetFile]:
        """The files of `subsets` (all when None), in manifest order; an unknown name is an error."""
        names = list(self.subsets) if subsets is None else list(subsets)
        unknown = [n for n in names if n not in self.subsets]
        if unknown:
            raise MissingDataError(
                f"unknown subset {unknown[0]!r}; the manifest's subsets: {', '.join(self.subsets)}", path=self.path
            )
        return [f for n in names for f in self.subsets[n]]

    def with_urls(self, urls: Mapping[str, str]) -> Manifest:
        """A copy whose sources `urls` names get those URLs (a local mirror, the tests' server)."""
        unknown = sorted(set(urls) - set(self.sources))
        if unknown:
            raise MissingDataError(f"no source {unknown[0]!r} in the manifest", path=self.path)
        sources = {n: dataclasses.replace(s, url=urls.get(n, s.url)) for n, s in self.sources.items()}
        return dataclasses.replace(self, sources=sources)


def _str(obj: Mapping[str, object], key: str, where: str, path: Path) -> str:
    value = obj.get(key)
    if not isinstance(value, str):
        raise DataFormatError(f"{where}: {key!r} must be a string, got {value!r}", path=path)
    return value


def _dict(obj: Mapping[str, object], key: str, where: str, path: Path) -> dict[str, object]:
    value = obj.get(key)
    if not isinstance(value, dict):
        raise DataFormatError(f"{where}: {key!r} must be an object, got {value!r}", path=path)
    return value


def _safe_relative(rel: str, where: str, path: Path) -> str:
    """`rel` when it is a plain relative POSIX path (no `..`, not absolute), else an error:
    a manifest must never make fetch write outside its folder."""
    p = PurePosixPath(rel)
    if p.is_absolute() or ".." in p.parts or not p.parts or "\\" in rel:
        raise DataFormatError(f"{where}: path {rel!r} is not a plain relative path", path=path)
    return p.as_posix()


def load_manifest(path: Path = MANIFEST) -> Manifest:
    """Read and check the manifest (format, sources, files); raises `DataFormatError` naming the entry."""
    try:
        raw = json.loads(Path(path).read_text(encoding="utf-8"))
    except FileNotFoundError as exc:
        raise MissingDataError("the subsets manifest does not exist", path=path) from exc
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise DataFormatError(f"the subsets manifest is not readable JSON: {exc}", path=path) from exc
    if not isinstance(raw, dict) or raw.get("format") != MANIFEST_FORMAT:
        raise DataFormatError(f"not a subsets manifest of format {MANIFEST_FORMAT}", path=path)
    sources: dict[str, Source] = {}
    for name, entry in _dict(raw, "sources", "manifest", path).items():
        where = f"source {name!r}"
        if not isinstance(entry, dict):
            raise DataFormatError(f"{where} must be an object", path=path)
        kind = entry.get("kind")
        note = _str(entry, "note", where, path)
        if kind == "git":
            url: str | None = _str(entry, "base_url", where, path)
        elif kind == "archive":
            url = _str(entry, "url", where, path)
        elif kind == "unknown":
            url = None
        else:
            raise DataFormatError(f"{where}: kind must be git, archive or unknown, got {kind!r}", path=path)
        sources[name] = Source(name, kind, url, note)
    subsets: dict[str, tuple[SubsetFile, ...]] = {}
    for name, entries in _dict(raw, "subsets", "manifest", path).items():
        if not isinstance(entries, list) or not entries:
            raise DataFormatError(f"subset {name!r} must be a non-empty list of files", path=path)
        files = []
        for entry in entries:
            where = f"subset {name!r}"
            if not isinstance(entry, dict):
                raise DataFormatError(f"{where}: each file must be an object", path=path)
            rel = _safe_relative(_str(entry, "path", where, path), where, path)
            sha = _str(entry, "sha256", f"{where} {rel}", path)
            if len(sha) != 64 or any(c not in "0123456789abcdef" for c in sha):
                raise DataFormatError(f"{where} {rel}: sha256 {sha!r} is not 64 lower-case hex digits", path=path)
            source = _str(entry, "source", f"{where} {rel}", path)
            if source not in sources:
                raise DataFormatError(f"{where} {rel}: unknown source {source!r}", path=path)
            remote = entry.get("remote")
            if sources[source].kind == "git":
                remote = _safe_relative(_str(entry, "remote", f"{where} {rel}", path), where, path)
            size = entry.get("bytes")
            if not isinstance(size, int) or isinstance(size, bool) or size < 0:
                raise DataFormatError(f"{where} {rel}: 'bytes' must be a size in bytes, got {size!r}", path=path)
            files.append(SubsetFile(rel, size, sha, source, None if remote is None else str(remote)))
        subsets[name] = tuple(files)
    return Manifest(Path(path), sources, subsets)


def _sha256_file(path: Path) -> str:
    digest = hashlib.sha256()
    with path.open("rb") as fh:
        while chunk := fh.read(CHUNK_BYTES):
            digest.update(chunk)
    return digest.hexdigest()


def file_problem(root: Path, f: SubsetFile) -> str | None:
    """Why `root/f.path` is not the manifest's file (`missing`, `is not a file`, `differs ...`), or None."""
    p = root / f.path
    if not p.exists():
        return "missing"
    if not p.is_file():
        return "is not a file"
    size = p.stat().st_size
    if size != f.size_bytes:
        return f"differs from the manifest ({size} bytes, expected {f.size_bytes})"
    sha = _sha256_file(p)
    if sha != f.sha256:
        return f"differs from the manifest (sha256 {sha[:12]}..., expected {f.sha256[:12]}...)"
    return None


def verify(root: Path, manifest: Manifest, subsets: Sequence[str] | None = None) -> list[str]:
    """Check every file of `subsets` (all when None) under `root`; returns one line per file
    that is missing or differs (`<path>: <problem>`), in manifest order, empty when all match."""
    return [f"{root / f.path}: {p}" for f in manifest.files(subsets) if (p := file_problem(root, f)) is not None]


class _FetchFailed(Exception):
    """One file could not be fetched; the message names it and why (one line)."""


def _open_url(url: str) -> io.BufferedIOBase:
    """Open `url` (http or https only: a manifest must not read local files through file://)."""
    scheme = urllib.parse.urlsplit(url).scheme
    if scheme not in ("http", "https"):
        raise _FetchFailed(f"URL {url!r} is not http(s)")
    try:
        return urllib.request.urlopen(url, timeout=TIMEOUT_S)  # type: ignore[no-any-return]
    except (urllib.error.URLError, OSError, ValueError) as exc:
        reason = getattr(exc, "reason", exc)
        raise _FetchFailed(f"cannot download {url}: {reason}".replace("\n", " ")) from exc


def _place(target: Path, f: SubsetFile, chunks: io.BufferedIOBase | io.BytesIO, url: str) -> None:
    """Stream `chunks` into `target` atomically; the rename happens only when size and sha256 match."""
    digest = hashlib.sha256()
    size = 0
    with atomic_path(target, suffix=".part") as tmp:
        with tmp.open("wb") as out:
            try:
                while chunk := chunks.read(CHUNK_BYTES):
                    size += len(chunk)
                    if size > f.size_bytes:
                        raise _FetchFailed(f"{url} is larger than the manifest's {f.size_bytes} bytes")
                    digest.update(chunk)
                    out.write(chunk)
            except OSError as exc:  # a dropped connection mid-file
                raise _FetchFailed(f"download of {url} broke off: {exc}".replace("\n", " ")) from exc
        if size != f.size_bytes or digest.hexdigest() != f.sha256:
            raise _FetchFailed(
                f"{url} does not match the manifest ({size} bytes, sha256 {digest.hexdigest()[:12]}...; "
                f"expected {f.size_bytes} bytes, {f.sha256[:12]}...)"
            )


def _archive_members(url: str) -> dict[str, bytes]:
    """Download the tar archive at `url` and return its regular members' bytes by sha256."""
    with _open_url(url) as resp:
        data = resp.read(ARCHIVE_MAX_BYTES + 1)
    if len(data) > ARCHIVE_MAX_BYTES:
        raise _FetchFailed(f"archive {url} is larger than {ARCHIVE_MAX_BYTES} bytes")
    members: dict[str, bytes] = {}
    try:
        with tarfile.open(fileobj=io.BytesIO(data), mode="r:*") as tar:
            for info in tar:
                # Only regular files are read, by content, never extracted by name: a member's path
                # plays no part in where it lands, so a hostile archive cannot write outside DIR.
                if info.isfile() and (fh := tar.extractfile(info)) is not None:
                    content = fh.read()
                    members[hashlib.sha256(content).hexdigest()] = content
    except (tarfile.TarError, EOFError, OSError) as exc:
        raise _FetchFailed(f"archive {url} is not a readable tar archive: {exc}") from exc
    return members


@dataclass(frozen=True)
class FetchReport:
    """What `fetch` did: files downloaded, files already in place, and one line per failure."""

    downloaded: tuple[str, ...]
    present: tuple[str, ...]
    problems: tuple[str, ...]


def fetch(
    root: Path,
    manifest: Manifest,
    subsets: Sequence[str] | None = None,
    progress: TextIO | None = None,
) -> FetchReport:
    """Download every file of `subsets` (all when None) that `root` lacks, verified by sha256.

    A file already in place and matching is skipped (so a second run resumes); one that differs
    is left as it is and reported. Each file is written to a temporary sibling and renamed only
    once it verifies. `progress`, when given, gets one line per file.
    """
    files = manifest.files(subsets)
    downloaded: list[str] = []
    present: list[str] = []
    problems: list[str] = []
    archives: dict[str, dict[str, bytes]] = {}
    for i, f in enumerate(files, 1):
        target = root / f.path
        problem = file_problem(root, f)
        if problem is None:
            present.append(f.path)
            if progress is not None:
                print(f"[{i}/{len(files)}] {f.path}: already verified", file=progress, flush=True)
            continue
        if problem != "missing":
            problems.append(f"{target}: {problem}; not overwritten (move it away and fetch again)")
            continue
        source = manifest.sources[f.source]
        try:
            if source.kind == "unknown" or source.url is None:
                raise _FetchFailed(f"no public source is known ({source.note}); copy it there by hand")
            if source.kind == "git":
                url = source.url.rstrip("/") + "/" + urllib.parse.quote(str(f.remote))
                if progress is not None:
                    print(f"[{i}/{len(files)}] {f.path}: {url} ({f.size_bytes} bytes)", file=progress, flush=True)
                with _open_url(url) as resp:
                    _place(target, f, resp, url)
            else:
                if source.url not in archives:
                    if progress is not None:
                        print(f"[{i}/{len(files)}] downloading archive {source.url}", file=progress, flush=True)
                    archives[source.url] = _archive_members(source.url)
                content = archives[source.url].get(f.sha256)
                if content is None:
                    raise _FetchFailed(f"archive {source.url} has no member with the manifest's sha256 ({f.remote})")
                if progress is not None:
                    print(f"[{i}/{len(files)}] {f.path}: from {source.url}", file=progress, flush=True)
                _place(target, f, io.BytesIO(content), f"{source.url} member {f.remote}")
        except _FetchFailed as exc:
            problems.append(f"{target}: {exc}")
            continue
        downloaded.append(f.path)
    return FetchReport(tuple(downloaded), tuple(present), tuple(problems))


def run_verify(root: Path, manifest: Manifest, subsets: Sequence[str] | None = None, out: TextIO | None = None) -> int:
    """`data subsets verify`: 0 when every file matches (one summary line), else 1 with one line
    naming the first file that differs or is missing."""
    if root.exists() and not root.is_dir():
        raise MissingDataError("the data folder is not a folder", path=root)
    problems = verify(root, manifest, subsets)
    if problems:
        more = f" (and {len(problems) - 1} more)" if len(problems) > 1 else ""
        print(f"subsets: {problems[0]}{more}", file=sys.stderr)
        return EXIT_MISMATCH
    n = len(manifest.files(subsets))
    print(f"subsets: all {n} files under {root} match {manifest.path.name}", file=out or sys.stdout)
    return 0


def run_fetch(root: Path, manifest: Manifest, subsets: Sequence[str] | None = None, out: TextIO | None = None) -> int:
    """`data subsets fetch`: 0 when every file is in place and verified, else 1 (one line per failure)."""
    if root.exists() and not root.is_dir():
        raise MissingDataError("the data folder is not a folder", path=root)
    report = fetch(root, manifest, subsets, progress=sys.stderr if sys.stderr.isatty() else None)
    for p in report.problems:
        print(f"subsets: {p}", file=sys.stderr)
    print(
        f"subsets: {len(report.downloaded)} downloaded, {len(report.present)} already verified, "
        f"{len(report.problems)} failed, under {root}",
        file=out or sys.stdout,
    )
    return EXIT_MISMATCH if report.problems else 0


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The options of `fetch` and `verify` (the CLI's `data subsets` and `python -m bench.paper.subsets`)."""
    p.add_argument("dir", type=Path, metavar="DIR", help="the data folder (laid out as ../shared/data)")
    p.add_argument("--only", nargs="+", default=None, metavar="SUBSET", help="these subsets (default: all)")
    p.add_argument("--manifest", type=Path, default=MANIFEST, help="the sha256 manifest (default: the shipped one)")


def run(command: str, args: argparse.Namespace) -> int:
    """Run `fetch` or `verify` with parsed `add_arguments` options."""
    manifest = load_manifest(args.manifest)
    if command == "fetch":
        return run_fetch(args.dir, manifest, args.only)
    return run_verify(args.dir, manifest, args.only)


def main(argv: Sequence[str] | None = None) -> int:
    """`python -m bench.paper.subsets fetch|verify DIR`: the same as `trajset-bench data subsets`."""
    parser = argparse.ArgumentParser(prog="python -m bench.paper.subsets", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    for name in ("fetch", "verify"):
        add_arguments(sub.add_parser(name))
    args = parser.parse_args(argv)
    try:
        return run(args.command, args)
    except BenchError as exc:
        print(f"subsets: error: {exc.one_line()}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
