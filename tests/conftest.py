"""Shared fixtures: the embedded dataset (generated once per session) and ../shared/data."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parent.parent
SHARED_DATA = Path(os.environ.get("TRAJSET_SHARED_DATA", REPO.parent / "shared" / "data"))

if os.environ.get("PYTEST_XDIST_WORKER"):
    # One process per CPU already (tox -e py: pytest -n auto): torch's own threads on top of
    # that only contend. Set before any test module imports torch; subprocesses inherit it.
    os.environ.setdefault("OMP_NUM_THREADS", "1")


@pytest.fixture(scope="session")
def embedded_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The embedded dataset, generated into the session's temp folder and used as the
    default dataroot (via TRAJSET_BENCH_CACHE) by everything the tests call."""
    from adapters.synthetic import generate as gen

    cache = tmp_path_factory.mktemp("trajset-cache")
    os.environ["TRAJSET_BENCH_CACHE"] = str(cache)
    return gen.ensure_embedded()


@pytest.fixture
def shared_data() -> Path:
    """../shared/data, or skip with the reason."""
    if not SHARED_DATA.is_dir():
        pytest.skip(f"real data not available at {SHARED_DATA}")
    return SHARED_DATA


@pytest.fixture(autouse=True)
def _restore_numpy_rng():
    """Tests must not leak global randomness into each other."""
    state = np.random.get_state()
    yield
    np.random.set_state(state)


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """`slow` tests (minutes of training) run under `tox -e tables` / nightly (TRAJSET_SLOW=1)
    or when selected with `-m slow`; the default suite skips them and says why."""
    if os.environ.get("TRAJSET_SLOW") == "1" or "slow" in (config.getoption("-m") or ""):
        return
    skip = pytest.mark.skip(reason="slow: run with `tox -e tables` or TRAJSET_SLOW=1")
    for item in items:
        if "slow" in item.keywords:
            item.add_marker(skip)
