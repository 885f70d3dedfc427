"""The nuScenes tables are listed once (`adapters.nuscenes.TABLES`): the table checks cover
exactly them, and the embedded writer writes exactly them."""

from __future__ import annotations

from pathlib import Path

from adapters.nuscenes import TABLES
from adapters.nuscenes_tables import TABLE_FIELDS


def test_the_table_checks_cover_the_tables():
    assert tuple(TABLE_FIELDS) == TABLES


def test_the_embedded_writer_writes_the_tables(embedded_root: Path):
    written = sorted(p.stem for p in (embedded_root / "nuscenes" / "v1.0-mini").glob("*.json"))
    assert written == sorted(TABLES)
