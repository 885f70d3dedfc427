"""Reading throughput of the Argoverse 2 (scenarios, sensor logs), nuScenes and ScenarioNet
readers, each beside what its format itself costs, measured in the same run.

Run with `pytest tests/perf/test_readers_perf.py --benchmark-enable`; each group's
samples/s is `extra_info["samples"]` per round / the round time, and the ratio to the
group's reference is the figure quoted in the README. Every reader is timed parsing the
files (never from the parsed-sample cache), in one process.

- `av2-scenario-reader`: the embedded Argoverse 2 train split (150 generated scenarios)
  and the real scenario in ../shared/data. References: pyarrow reading the reader's columns
  of each parquet file into numpy (the format's floor), and av2's own
  `load_argoverse_scenario_parquet` (the official loader; skipped when benchmarks are off).
- `av2-sensor-reader`: the two real sensor logs (461 samples of the Argoverse 1.1 window).
  Reference: av2's `read_feather` of each log's annotations and ego poses, the files alone.
- `nuscenes-reader`: the embedded nuScenes mini_train split (491 challenge instances) with
  the tables already loaded. Reference: the nuscenes-devkit `PredictHelper` calls the reader
  makes for each instance, alone (annotation, past and future records, the annotations of
  the sample, velocity, acceleration, heading change rate, map name).
- `nuscenes-tables`: loading the embedded v1.0-mini tables, `CheckedNuScenes` (every field
  and reference checked) beside the devkit's own `NuScenes` (skipped when benchmarks are off).
- `scenarionet-reader`: the five real nuScenes-mini ScenarioNet pickles (359 samples).
  Reference: the restricted unpickler's load of each pickle alone.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from adapters.argoverse2 import SCENARIO_COLUMNS, Argoverse2Adapter
from adapters.nuscenes import NuScenesAdapter
from adapters.scenarionet import ScenarioNetAdapter
from bench.core.safe_pickle import safe_load_pickle
from tests.perf.helpers import benchmarks_disabled


def _read_all(adapter: Any) -> int:
    return sum(1 for sid in adapter.scene_ids() for _ in adapter.iter_scene(sid))


def _run(benchmark: Any, fn: Callable[[], int], samples: int) -> int:
    benchmark.extra_info["samples"] = samples
    return int(benchmark(fn))


def _skip_heavy(request: pytest.FixtureRequest) -> None:
    if benchmarks_disabled(request.config):
        pytest.skip("a reference of seconds: runs only with --benchmark-enable")


# -- Argoverse 2 scenarios ----------------------------------------------------------------------
@pytest.fixture(scope="module", params=["embedded", pytest.param("real", marks=pytest.mark.realdata)])
def av2_scenarios(request, embedded_root) -> Argoverse2Adapter:
    if request.param == "embedded":
        return Argoverse2Adapter(embedded_root / "argoverse2", "train")
    # Looked up for the real param only, so the embedded one runs without the shared data.
    return Argoverse2Adapter(request.getfixturevalue("shared_sample")("av2", "motion_forecasting"))


def _scenario_files(adapter: Argoverse2Adapter) -> list[Path]:
    return [adapter.split_folder() / sid / f"scenario_{sid}.parquet" for sid in adapter.scene_ids()]


@pytest.mark.benchmark(group="av2-scenario-reader")
def test_av2_scenario_reader(benchmark, av2_scenarios):
    n = len(av2_scenarios.scene_ids())
    assert _run(benchmark, lambda: _read_all(av2_scenarios), n) == n


@pytest.mark.benchmark(group="av2-scenario-reader")
def test_av2_scenario_pyarrow_reference(benchmark, av2_scenarios):
    import pyarrow.parquet as pq

    files, columns = _scenario_files(av2_scenarios), list(SCENARIO_COLUMNS)

    def read() -> int:
        for path in files:
            table = pq.ParquetFile(path).read(columns=columns, use_threads=False)
            for name in columns:
                table.column(name).to_numpy()
        return len(files)

    assert _run(benchmark, read, len(files)) == len(files)


@pytest.mark.benchmark(group="av2-scenario-reader")
def test_av2_scenario_av2_loader_reference(benchmark, av2_scenarios, request):
    _skip_heavy(request)
    from av2.datasets.motion_forecasting.scenario_serialization import load_argoverse_scenario_parquet

    files = _scenario_files(av2_scenarios)

    def read() -> int:
        return sum(1 for path in files if load_argoverse_scenario_parquet(path).focal_track_id)

    assert _run(benchmark, read, len(files)) == len(files)


# -- Argoverse 2 sensor logs --------------------------------------------------------------------
@pytest.fixture(scope="module")
def av2_sensor(shared_sample: Callable[..., Path]) -> tuple[Argoverse2Adapter, int]:
    adapter = Argoverse2Adapter(shared_sample("av2", "sensor_logs"))
    return adapter, _read_all(adapter)


@pytest.mark.realdata
@pytest.mark.benchmark(group="av2-sensor-reader")
def test_av2_sensor_reader(benchmark, av2_sensor):
    adapter, n = av2_sensor
    assert _run(benchmark, lambda: _read_all(adapter), n) == n


@pytest.mark.realdata
@pytest.mark.benchmark(group="av2-sensor-reader")
def test_av2_sensor_feather_reference(benchmark, av2_sensor):
    from av2.utils.io import read_feather

    adapter, n = av2_sensor
    logs = [adapter.split_folder() / sid for sid in adapter.scene_ids()]

    def read() -> int:
        rows = 0
        for log in logs:
            rows += len(read_feather(log / "annotations_with_ego.feather"))
            rows += len(read_feather(log / "city_SE3_egovehicle.feather"))
        return n if rows else 0

    assert _run(benchmark, read, n) == n


# -- nuScenes -----------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def nuscenes(embedded_root) -> tuple[NuScenesAdapter, int]:
    adapter = NuScenesAdapter(embedded_root / "nuscenes", "mini_train")
    return adapter, _read_all(adapter)  # loads the tables once


@pytest.mark.benchmark(group="nuscenes-reader")
def test_nuscenes_reader(benchmark, nuscenes):
    adapter, n = nuscenes

    def read() -> int:
        adapter.__dict__.pop("_memo", None)  # no scene's conversions carried over from the last round
        return _read_all(adapter)

    assert _run(benchmark, read, n) == n


@pytest.mark.benchmark(group="nuscenes-reader")
def test_nuscenes_predict_helper_reference(benchmark, nuscenes):
    adapter, n = nuscenes
    helper, p = adapter.helper, adapter.protocol
    tokens = [token.split("_", 1) for token in adapter.tokens]

    def read() -> int:
        for instance, sample in tokens:
            helper.get_sample_annotation(instance, sample)
            helper.get_past_for_agent(instance, sample, p.history_s, in_agent_frame=False, just_xy=False)
            helper.get_future_for_agent(instance, sample, p.horizon_s, in_agent_frame=False, just_xy=False)
            helper.get_annotations_for_sample(sample)
            helper.get_velocity_for_agent(instance, sample)
            helper.get_acceleration_for_agent(instance, sample)
            helper.get_heading_change_rate_for_agent(instance, sample)
            helper.get_map_name_from_sample_token(sample)
        return len(tokens)

    assert _run(benchmark, read, n) == n


@pytest.mark.benchmark(group="nuscenes-tables")
def test_nuscenes_checked_tables(benchmark, embedded_root, request):
    _skip_heavy(request)
    from adapters.nuscenes_tables import CheckedNuScenes

    root = str(embedded_root / "nuscenes")
    tables = benchmark(lambda: CheckedNuScenes(version="v1.0-mini", dataroot=root, verbose=False))
    assert tables.sample_annotation


@pytest.mark.benchmark(group="nuscenes-tables")
def test_nuscenes_devkit_tables_reference(benchmark, embedded_root, request):
    _skip_heavy(request)
    from nuscenes import NuScenes

    root = str(embedded_root / "nuscenes")
    tables = benchmark(lambda: NuScenes(version="v1.0-mini", dataroot=root, verbose=False))
    assert tables.sample_annotation


# -- ScenarioNet --------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def scenarionet(shared_sample: Callable[..., Path]) -> tuple[ScenarioNetAdapter, int]:
    adapter = ScenarioNetAdapter(shared_sample("scenarionet", "nuscenes-mini"))
    return adapter, _read_all(adapter)


@pytest.mark.realdata
@pytest.mark.benchmark(group="scenarionet-reader")
def test_scenarionet_reader(benchmark, scenarionet):
    adapter, n = scenarionet
    assert _run(benchmark, lambda: _read_all(adapter), n) == n


@pytest.mark.realdata
@pytest.mark.benchmark(group="scenarionet-reader")
def test_scenarionet_unpickle_reference(benchmark, scenarionet):
    adapter, n = scenarionet
    files = sorted(adapter.dataroot.glob("sd_*.pkl"))

    def read() -> int:
        loaded = [safe_load_pickle(path, dataset="scenarionet") for path in files]
        return n if all(isinstance(d, dict) for d in loaded) else 0

    assert _run(benchmark, read, n) == n
