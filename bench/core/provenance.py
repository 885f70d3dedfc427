"""Where a number came from: code version, package versions, date.

Every run records `provenance()`, and every CSV row carries the fields a reader needs to
trust it. The *code version* is a hash of the suite's own Python sources (bench, adapters,
baselines, methods), so it identifies the code in a checkout and in an installed wheel
alike; the git SHA, when the suite runs from a checkout, is recorded beside it.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import os
import platform
import subprocess
from functools import cache
from importlib import metadata
from pathlib import Path
from typing import Any, Final

PACKAGES: Final = (
    "trajset-bench",
    "numpy",
    "torch",
    "torchvision",
    "nuscenes-devkit",
    "av2",
    "shapely",
    "opencv-python-headless",
)
SOURCE_PACKAGES: Final = ("bench", "adapters", "baselines", "methods")
ROOT: Final = Path(__file__).resolve().parents[2]  # the checkout: bench/core/provenance.py


@cache
def code_version() -> str:
    """16 hex digits of SHA-256 over the suite's Python sources, in a fixed order."""
    digest = hashlib.sha256()
    for package in SOURCE_PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            digest.update(str(path.relative_to(ROOT)).encode())
            digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


@cache
def git_sha() -> str | None:
    """The checkout's commit (with `+dirty` when sources differ from it), or None when the
    suite is installed from a wheel or git is absent."""
    if not (ROOT / ".git").exists():
        return None
    try:
        sha = subprocess.run(
            ["git", "-C", str(ROOT), "rev-parse", "HEAD"], capture_output=True, text=True, check=True, timeout=10
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "-C", str(ROOT), "status", "--porcelain", "--", *SOURCE_PACKAGES],
            capture_output=True,
            text=True,
            check=True,
            timeout=10,
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return sha + ("+dirty" if dirty else "")


def package_versions() -> dict[str, str | None]:
    """Installed versions of the packages a result depends on (None when absent)."""
    out: dict[str, str | None] = {}
    for name in PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    return out


@cache
def cpu_family() -> str:
    """The CPU's vendor as the kernel reports it (`GenuineIntel`, `AuthenticAMD`, ...), or the
    machine type where /proc/cpuinfo is absent. torch's CPU kernels round differently on
    different vendors' CPUs (and under another `ATEN_CPU_CAPABILITY`), so a trained run
    records where it ran: its numbers repeat bit for bit only there."""
    try:
        text = Path("/proc/cpuinfo").read_text(errors="replace")
    except OSError:
        text = ""
    for line in text.splitlines():
        key, _, value = line.partition(":")
        if key.strip() == "vendor_id" and value.strip():
            return "".join(c for c in value.strip() if c.isalnum())
    return platform.machine() or "unknown"


def provenance() -> dict[str, Any]:
    """Code version, git SHA, package versions, the CPU family (and ATen's ISA override, if
    any) and the UTC date, JSON-ready."""
    return {
        "code_version": code_version(),
        "git_sha": git_sha(),
        "packages": package_versions(),
        "cpu_family": cpu_family(),
        "aten_cpu_capability": os.environ.get("ATEN_CPU_CAPABILITY"),
        "date": _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
    }
