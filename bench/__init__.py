"""trajset-bench: a reproducibility suite for motion prediction with trajectory sets.

The public Python API (`bench.api`, documented in the docs' API reference)::

    import bench

    data = bench.open_dataset("argoverse1")                       # the embedded Argoverse 1.1 split
    result = bench.evaluate("cv", data, ks=(1, 5))  # constant velocity, a registered baseline
    print(result.metrics["minADE_5"])

The names are resolved on first use, so `import bench` stays light (no torch, no devkits)
until a function that needs them is called. Everything outside `bench.api` is internal.
The packages are layered, top to bottom: `bench.cli`; `bench.leaderboards`; `bench.paper`;
`bench.evaluation`; `bench.training`; `bench.datasets` with `adapters`; `methods` and
`baselines`; `bench.inputs`; `bench.core` (import-linter holds it so: `tox -e lint`).
"""

from __future__ import annotations

from importlib import import_module
from typing import TYPE_CHECKING, Any

from bench.version import __version__

__all__ = [
    "Adapter",
    "CheckResult",
    "Comparison",
    "EvalResult",
    "__version__",
    "build_table",
    "check_method",
    "check_run",
    "compare",
    "evaluate",
    "leaderboard",
    "open_dataset",
    "register",
]

if TYPE_CHECKING:
    from bench.api import (
        Adapter,
        CheckResult,
        Comparison,
        EvalResult,
        build_table,
        check_method,
        check_run,
        compare,
        evaluate,
        leaderboard,
        open_dataset,
        register,
    )


def __getattr__(name: str) -> Any:
    """A name of the public API (`bench.api`), imported on first use."""
    if name in __all__:
        return getattr(import_module("bench.api"), name)
    raise AttributeError(f"module 'bench' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(__all__)
