"""A learned method added as a researcher adds one (examples/soft_cover.py, one module, and
one registry line) trains through the run store and fills a table row by the same path as
the built-in methods."""

from __future__ import annotations

import pytest


@pytest.fixture
def registered(monkeypatch):
    from bench.core import registry

    monkeypatch.setitem(registry.LEARNED, "soft_cover", "examples.soft_cover:SoftCoverHead")


def test_its_config_is_its_own_class_and_validated(registered):
    from bench.core.errors import DataFormatError
    from examples.soft_cover import SoftCoverConfig
    from methods.config import config_from_dict, make_config

    config = make_config("soft_cover", temperature_m=0.5)
    assert type(config) is SoftCoverConfig and config.needs_set and config.set_epsilon_m == 2.0
    with pytest.raises(DataFormatError, match="'temperature_m' must be > 0"):
        config_from_dict({"method": "soft_cover", "temperature_m": 0})
    with pytest.raises(DataFormatError, match=r"unknown config keys \['ce_weighting'\] for SoftCoverConfig"):
        config_from_dict({"method": "soft_cover", "ce_weighting": "none"})


def test_it_fills_a_table_row_through_the_store(registered, embedded_root, tmp_path, monkeypatch):
    from bench.paper import specs, tables

    monkeypatch.setattr(tables, "EMBEDDED_EPOCHS", 1)
    row = specs.Row("Soft CoverNet (eps = 3 m)", "soft_cover", (("set_epsilon_m", 3.0), ("raster", "tiny")), "eps=3")
    (record,) = tables.build_table(specs.MAIN, ("argoverse1",), {}, {}, rows=[row], store=tmp_path / "runs")
    assert record["method"] == "soft_cover" and record["samples"] == 100 and int(record["set_size"]) > 0
    assert 0 < record["minADE5"] <= record["minADE1"] < 20 and record["run_key"]
    (again,) = tables.build_table(specs.MAIN, ("argoverse1",), {}, {}, rows=[row], store=tmp_path / "runs")

    def plain(r):
        return {k: v for k, v in r.items() if k != tables.PER_SAMPLE}

    assert plain(again) == plain(record)  # the run is found in the store, not trained again
