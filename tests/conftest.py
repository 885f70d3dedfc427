"""Shared fixtures: the embedded dataset (generated once per session) and the real samples
(`shared_data`, `shared_sample`: ../shared/data or $TRAJSET_SHARED_DATA)."""

from __future__ import annotations

import os
from collections.abc import Callable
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


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """The tiny real samples (../shared/data/README.md): `../shared/data` beside the checkout,
    or the folder `TRAJSET_SHARED_DATA` names; the test skips, saying where it looked, when
    that folder is absent.

    The one way a test reaches real data, and a test that takes it (directly or through another
    fixture, `shared_sample` included) carries the `realdata` marker: collection fails otherwise
    (`pytest_collection_modifyitems`). To check that the real-data tests skip cleanly without
    the data, hide it: `TRAJSET_SHARED_DATA=/nonexistent pytest -m realdata`. Session-scoped, so
    module-scoped fixtures that copy or corrupt a sample may take it; a fixture parametrized over
    embedded and real data looks `shared_sample` up (`request.getfixturevalue`) for its real
    params only, which carry the marker (`pytest.param(..., marks=pytest.mark.realdata)`)."""
    if not SHARED_DATA.is_dir():
        pytest.skip(
            f"realdata: no real data at {SHARED_DATA} (../shared/data beside the checkout, or set TRAJSET_SHARED_DATA)"
        )
    return SHARED_DATA


@pytest.fixture(scope="session")
def shared_sample(shared_data: Path) -> Callable[..., Path]:
    """`shared_sample("av2", "sensor_logs")`: that file or folder under `shared_data`, or a skip
    naming it when the shared data lacks it (a partial copy)."""

    def find(*parts: str) -> Path:
        path = shared_data.joinpath(*parts)
        if not path.exists():
            pytest.skip(f"realdata: {path} is not in the shared data at {shared_data}")
        return path

    return find


@pytest.fixture(autouse=True)
def _restore_numpy_rng():
    """Tests must not leak global randomness into each other."""
    state = np.random.get_state()
    yield
    np.random.set_state(state)


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """`slow` tests (minutes of training) run under `tox -e tables` / nightly (TRAJSET_SLOW=1)
    or when selected with `-m slow`; the default suite skips them and says why. A test that
    takes `shared_data` (directly or through another fixture) without the `realdata` marker
    stops the session before anything runs, so `-m "not realdata"` deselects every test that
    reads the real samples."""
    unmarked = [
        item.nodeid
        for item in items
        if "shared_data" in getattr(item, "fixturenames", ()) and item.get_closest_marker("realdata") is None
    ]
    if unmarked:
        raise pytest.UsageError(
            "these tests take the `shared_data` fixture (tests/conftest.py) without @pytest.mark.realdata:\n"
            + "\n".join(f"  {n}" for n in unmarked)
        )
    if os.environ.get("TRAJSET_SLOW") == "1" or "slow" in (config.getoption("-m") or ""):
        return
    skip = pytest.mark.skip(reason="slow: run with `tox -e tables` or TRAJSET_SLOW=1")
    for item in items:
        if "slow" in item.keywords:
            item.add_marker(skip)
