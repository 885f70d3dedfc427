"""Where the suite keeps what it makes for itself: `$TRAJSET_BENCH_CACHE`, else
`~/.cache/trajset-bench` (the embedded dataset, the sample and feature caches, the run store,
the recorded `gpu_check`)."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Final

CACHE_ENV: Final = "TRAJSET_BENCH_CACHE"


def suite_cache() -> Path:
    """`$TRAJSET_BENCH_CACHE`, else `~/.cache/trajset-bench`."""
    return Path(os.environ.get(CACHE_ENV, Path.home() / ".cache" / "trajset-bench"))


def gpu_check_record() -> Path:
    """Where `python -m bench.gpu_check` records its figures, and `table --dry-run` reads them."""
    return suite_cache() / "gpu_check.json"
