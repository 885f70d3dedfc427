"""The nuScenes tables, checked as nuscenes-devkit loads them.

`CheckedNuScenes` is the devkit's `NuScenes` with its table reader replaced by
`adapters.readers.read_json` and a check of every field the devkit and the adapter use, so
a table that is not UTF-8, not JSON, not a list of records, or has a record without a field
(or with one of the wrong JSON type) is one line naming the table file and the record.
Before the devkit builds its reverse indexes, every token a record refers to is looked up,
so a dangling reference names the file, the record and the token instead of ending in a
`KeyError` inside the devkit. Each table is parsed once.

Imported only when a nuScenes split is opened (it imports the devkit).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Final

from nuscenes import NuScenes

from adapters.readers import check_records, read_json
from bench.core.errors import DataFormatError, MissingDataError
from bench.core.jsonio import JsonType

# The fields of each table that nuscenes-devkit (NuScenes, PredictHelper) or the adapter read
# (`float`: any JSON number, integers included; see `bench.core.jsonio.JsonType`).
TABLE_FIELDS: Final[dict[str, dict[str, JsonType]]] = {
    "category": {"token": str, "name": str},
    "attribute": {"token": str},
    "visibility": {"token": str},
    "instance": {"token": str, "category_token": str},
    "sensor": {"token": str, "modality": str, "channel": str},
    "calibrated_sensor": {"token": str, "sensor_token": str},
    "ego_pose": {"token": str},
    "log": {"token": str, "location": str},
    "scene": {"token": str, "name": str, "log_token": str},
    "sample": {"token": str, "scene_token": str, "timestamp": float},
    "sample_data": {"token": str, "sample_token": str, "calibrated_sensor_token": str, "is_key_frame": bool},
    "sample_annotation": {
        "token": str,
        "sample_token": str,
        "instance_token": str,
        "translation": list,
        "rotation": list,
        "size": list,
        "prev": str,
        "next": str,
    },
    "map": {"token": str, "log_tokens": list, "filename": str},
}

# (table, field, referenced table, may be empty): the links the devkit follows.
REFERENCES: Final = (
    ("instance", "category_token", "category", False),
    ("calibrated_sensor", "sensor_token", "sensor", False),
    ("scene", "log_token", "log", False),
    ("sample", "scene_token", "scene", False),
    ("sample_data", "sample_token", "sample", False),
    ("sample_data", "calibrated_sensor_token", "calibrated_sensor", False),
    ("sample_annotation", "sample_token", "sample", False),
    ("sample_annotation", "instance_token", "instance", False),
    ("sample_annotation", "prev", "sample_annotation", True),
    ("sample_annotation", "next", "sample_annotation", True),
)


class CheckedNuScenes(NuScenes):  # type: ignore[misc]  # the devkit ships no type information
    """`NuScenes` whose tables are read strictly and checked before the devkit indexes them."""

    def __load_table__(self, table_name: str) -> Any:  # the devkit's own table reader, replaced
        path = Path(self.table_root) / f"{table_name}.json"
        records = read_json(path, dataset="nuscenes", what=f"{table_name} table")
        fields = TABLE_FIELDS.get(table_name, {"token": str})
        return check_records(records, fields, what=f"{table_name} table", dataset="nuscenes", path=path)

    def __make_reverse_index__(self, verbose: bool) -> None:
        self.check_references()
        super().__make_reverse_index__(verbose)

    def _where(self, table: str) -> Path:
        return Path(self.table_root) / f"{table}.json"

    def check_references(self) -> None:
        """Every token a record refers to names a record of the table it belongs to."""
        tokens = {t: {r["token"] for r in getattr(self, t)} for t in {ref[2] for ref in REFERENCES} | {"log"}}
        for table, _, target, _ in REFERENCES:
            # an empty table is the defect, not the intact records that refer into it
            if table != target and getattr(self, table) and not tokens[target]:
                raise DataFormatError(
                    f"holds no records (an empty list), but the {len(getattr(self, table))} records of {table}.json "
                    "refer to it",
                    dataset="nuscenes",
                    path=self._where(target),
                )
        for table, key, target, may_be_empty in REFERENCES:
            known = tokens[target]
            for i, rec in enumerate(getattr(self, table)):
                value = rec[key]
                if value not in known and not (may_be_empty and value == ""):
                    raise DataFormatError(
                        f"record {i} (token {rec['token']}): {key} {value[:40]!r} names no record of {target}.json",
                        dataset="nuscenes",
                        path=self._where(table),
                    )
        for i, rec in enumerate(self.sample):
            if not math.isfinite(rec["timestamp"]):
                raise DataFormatError(
                    f"record {i} (token {rec['token']}): timestamp is not finite",
                    dataset="nuscenes",
                    path=self._where("sample"),
                )
        self._check_maps(tokens["log"])

    def _check_maps(self, logs: set[str]) -> None:
        """The map table covers every log, and the mask files it names exist (the devkit opens them)."""
        path = self._where("map")
        if not self.map:
            raise DataFormatError("map table has no records", dataset="nuscenes", path=path)
        covered: set[str] = set()
        for i, rec in enumerate(self.map):
            bad = next((t for t in rec["log_tokens"] if not isinstance(t, str) or t not in logs), None)
            if bad is not None:
                raise DataFormatError(
                    f"record {i}: log_tokens entry {str(bad)[:40]!r} names no record of log.json",
                    dataset="nuscenes",
                    path=path,
                )
            covered.update(rec["log_tokens"])
            mask = Path(self.dataroot) / rec["filename"]
            if not mask.is_file():
                raise MissingDataError(
                    f"map mask named by {path.name} record {i} is missing", dataset="nuscenes", path=mask
                )
        orphan = next((i for i, rec in enumerate(self.log) if rec["token"] not in covered), None)
        if orphan is not None:
            raise DataFormatError(
                f"record {orphan} (token {self.log[orphan]['token']}) has no map in map.json",
                dataset="nuscenes",
                path=self._where("log"),
            )
