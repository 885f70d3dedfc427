"""Shared fixtures: the embedded dataset (generated once per session) and ../shared/data."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parent.parent
SHARED_DATA = Path(os.environ.get("TRAJSET_SHARED_DATA", REPO.parent / "shared" / "data"))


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
