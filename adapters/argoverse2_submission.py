"""Argoverse 2 motion-forecasting challenge submissions: parquet files, read and written with
av2's own `ChallengeSubmission` (av2.datasets.motion_forecasting.eval.submission).

The format (av2 0.3.6, the same columns for the single-agent and the multi-world challenge):
one row per predicted mode of one track, with the columns `scenario_id` (string), `track_id`
(string), `probability` (number) and `predicted_trajectory_x` / `predicted_trajectory_y`
(lists of 60 numbers: the 6 s future at 10 Hz, city frame, metres). A submission is one such
file, or a folder of them (each scenario in one file only).

Each file is checked twice before anything is scored:

1. here, on the raw table (pyarrow), so a defect is named with its row, scenario and track:
   not a parquet file, unreadable, a missing column or one of the wrong type, no rows, a null,
   a trajectory that is not 60 points long, a coordinate that is NaN, infinite or beyond
   `MAX_ABS_COORD_M`, a probability outside [0, 1], more than `AV2_CHALLENGE_MODES` modes of
   one track, tracks of one scenario with different numbers of modes or different world
   probabilities (av2 keeps one track's probabilities for the whole scenario);
2. then by av2's own reader and validation (`ChallengeSubmission.from_parquet`), whose
   refusal is reported as such: probabilities of a scenario that do not sum to 1 within
   `numpy.isclose`'s default tolerance (1e-8 + 1e-5), a shape other than (K, 60, 2).

av2's reader sorts each scenario's rows by descending probability (pandas' default sort, not
a stable one), so modes of equal probability arrive in the order it returns them.

A file the suite writes (`write_av2_submission`, `eval --write-submission`) carries the key
`SUITE_METADATA_KEY` in its parquet key-value metadata, so that the suite replaces its own
submission and never a user's file (`is_suite_submission`). The file's own metadata rather than
a marker file beside it: it travels with the file when it is copied or renamed, there is no
second file to fall out of step, and readers ignore keys they do not know (av2's reader,
through pandas, reads only the columns and pandas' own `pandas` key, which is kept).
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

import numpy as np

from bench.core.atomic import atomic_path
from bench.core.errors import MissingDataError, SubmissionError
from bench.core.typing import NDArrayFloat
from bench.core.validate import MAX_ABS_COORD_M, describe_value

DATASET: Final = "argoverse2"
AV2_CHALLENGE_MODES: Final = 6  # the leaderboard's K: at most 6 modes per track
AV2_FUTURE_STEPS: Final = 60  # av2's AV2_SCENARIO_PRED_TIMESTEPS: 6 s at 10 Hz
PARQUET_MAGIC: Final = b"PAR1"
COLUMNS: Final = ("scenario_id", "track_id", "probability", "predicted_trajectory_x", "predicted_trajectory_y")
SUITE_METADATA_KEY: Final = b"trajset-bench"
SUITE_METADATA: Final = {"kind": "av2_submission", "format": 1}


@dataclass(frozen=True)
class TrackForecast:
    """One track's submitted modes, as av2's reader returns them (most probable first).

    Attributes:
        trajectories: (K, 60, 2) city-frame positions, metres, K = 1 to 6.
        probabilities: (K,) the scenario's mode probabilities (summing to 1).
    """

    trajectories: NDArrayFloat
    probabilities: NDArrayFloat


Av2Submission = dict[str, dict[str, TrackForecast]]
"""scenario id -> track id -> its forecast."""


def _error(problem: str, path: Path) -> SubmissionError:
    return SubmissionError(problem, dataset=DATASET, path=path)


def _check_magic(path: Path) -> None:
    """A parquet file starts and ends with `PAR1`; anything else is refused before pyarrow sees it."""
    try:
        size = path.stat().st_size
        with path.open("rb") as fh:
            head = fh.read(4)
            fh.seek(max(size - 4, 0))
            tail = fh.read(4)
    except OSError as exc:
        raise _error(f"cannot read the submission ({exc.strerror or exc})", path) from None
    if size == 0:
        raise _error("the file is empty; expected an AV2 challenge parquet", path)
    if size < 12 or head != PARQUET_MAGIC or tail != PARQUET_MAGIC:
        raise _error("not a parquet file (no PAR1 magic); expected an AV2 challenge parquet", path)


def _read_table(path: Path) -> Any:
    """The file's pyarrow table, or a one-line error for a file pyarrow cannot read."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    try:
        return pq.read_table(path)
    except (OSError, ValueError, pa.ArrowException) as exc:
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise _error(f"unreadable parquet ({first})", path) from None


def _row_name(table: Any, row: int) -> str:
    sid, tid = table.column("scenario_id")[row].as_py(), table.column("track_id")[row].as_py()
    return f"row {row} (scenario {sid}, track {tid})"


def _check_columns(table: Any, path: Path) -> None:
    """The five columns, of string, number and list-of-number types, and at least one row."""
    import pyarrow as pa

    missing = [c for c in COLUMNS if c not in table.column_names]
    if missing:
        raise _error(f"lacks column {', '.join(missing)}; an AV2 submission has {', '.join(COLUMNS)}", path)
    if table.num_rows == 0:
        raise _error("holds no predictions (no rows)", path)
    for name in ("scenario_id", "track_id"):
        t = table.schema.field(name).type
        if not (pa.types.is_string(t) or pa.types.is_large_string(t)):
            raise _error(f"column {name} holds {t}, not strings", path)
    t = table.schema.field("probability").type
    if not (pa.types.is_floating(t) or pa.types.is_integer(t)):
        raise _error(f"column probability holds {t}, not numbers", path)
    for name in COLUMNS[3:]:
        t = table.schema.field(name).type
        is_list = pa.types.is_list(t) or pa.types.is_large_list(t) or pa.types.is_fixed_size_list(t)
        if not is_list or not (pa.types.is_floating(t.value_type) or pa.types.is_integer(t.value_type)):
            raise _error(f"column {name} holds {t}, not lists of {AV2_FUTURE_STEPS} numbers", path)


def _check_rows(table: Any, path: Path) -> None:
    """Every row: no null, 60-point trajectories of good coordinates, a probability in [0, 1];
    at most 6 modes per track, the same number for every track of a scenario."""
    import pyarrow.compute as pc

    for name in COLUMNS:
        col = table.column(name)
        if col.null_count:
            row = int(np.flatnonzero(col.is_null().to_numpy(zero_copy_only=False))[0])
            raise _error(f"row {row}: {name} is null", path)
    xy = []
    for name in COLUMNS[3:]:
        col = table.column(name)
        lengths = pc.list_value_length(col).to_numpy(zero_copy_only=False)
        if (bad := np.flatnonzero(lengths != AV2_FUTURE_STEPS)).size:
            row = int(bad[0])
            raise _error(
                f"{_row_name(table, row)}: {name} has {lengths[row]} points; expected {AV2_FUTURE_STEPS}", path
            )
        values = pc.list_flatten(col)
        if values.null_count:
            flat = int(np.flatnonzero(values.is_null().to_numpy(zero_copy_only=False))[0])
            row, step = divmod(flat, AV2_FUTURE_STEPS)
            raise _error(f"{_row_name(table, row)}: {name} step {step} is null", path)
        xy.append(values.to_numpy(zero_copy_only=False).astype(np.float64).reshape(-1, AV2_FUTURE_STEPS))
    coords = np.stack(xy, axis=-1)  # (N, 60, 2)
    with np.errstate(invalid="ignore"):
        bad_mask = ~np.isfinite(coords) | (np.abs(coords) > MAX_ABS_COORD_M)
    if bad_mask.any():
        row, step, c = (int(i[0]) for i in np.nonzero(bad_mask))
        raise _error(
            f"{_row_name(table, row)}: step {step} {'xy'[c]} = {describe_value(float(coords[row, step, c]))}", path
        )
    probs = table.column("probability").to_numpy().astype(np.float64)
    with np.errstate(invalid="ignore"):
        bad_p = ~np.isfinite(probs) | (probs < 0) | (probs > 1)
    if bad_p.any():
        row = int(np.flatnonzero(bad_p)[0])
        value = describe_value(float(probs[row])) if not np.isfinite(probs[row]) else f"{probs[row]:g}"
        raise _error(f"{_row_name(table, row)}: probability {value}; probabilities must be in [0, 1]", path)
    frame = table.select(["scenario_id", "track_id"]).to_pandas().assign(probability=probs)
    counts = frame.groupby(["scenario_id", "track_id"], sort=True).size()
    if (counts > AV2_CHALLENGE_MODES).any():
        (sid, tid), n = next((key, n) for key, n in counts.items() if n > AV2_CHALLENGE_MODES)
        raise _error(
            f"scenario {sid}, track {tid} has {n} predicted modes; the AV2 challenge takes 1 to {AV2_CHALLENGE_MODES}",
            path,
        )
    per_scenario = counts.groupby(level=0).agg(["min", "max"])
    if (uneven := per_scenario[per_scenario["min"] != per_scenario["max"]]).size:
        sid = uneven.index[0]
        raise _error(
            f"scenario {sid}: its tracks have between {uneven.loc[sid, 'min']} and {uneven.loc[sid, 'max']} "
            "modes; every track of a scenario needs one mode per predicted world",
            path,
        )
    multi = per_scenario.index[counts.groupby(level=0).size() > 1]
    if len(multi):  # a multi-world file: av2 keeps one track's probabilities for the whole scenario
        shared = frame[frame["scenario_id"].isin(multi)].sort_values("probability", kind="stable")
        worlds = shared.groupby(["scenario_id", "track_id"])["probability"].agg(tuple)
        differ = worlds.groupby(level=0).nunique()
        if (differ > 1).any():
            sid = differ.index[differ > 1][0]
            raise _error(
                f"scenario {sid}: its tracks give different world probabilities; a multi-world submission "
                "repeats each world's probability on every track",
                path,
            )


def _read_one(path: Path) -> Av2Submission:
    """One checked parquet file, read by av2's `ChallengeSubmission.from_parquet`."""
    from av2.datasets.motion_forecasting.eval.submission import ChallengeSubmission

    _check_magic(path)
    table = _read_table(path)
    _check_columns(table, path)
    _check_rows(table, path)
    try:
        loaded = ChallengeSubmission.from_parquet(path)
    except ValueError as exc:  # av2's own validation (__post_init__), or its stacking of rows
        raise _error(f"av2's validation refused it: {str(exc).splitlines()[0]}", path) from None
    out: Av2Submission = {}
    for sid, (probs, tracks) in loaded.predictions.items():
        p = np.asarray(probs, dtype=np.float64)
        out[str(sid)] = {str(tid): TrackForecast(np.asarray(traj, dtype=np.float64), p) for tid, traj in tracks.items()}
    return out


def submission_files(path: Path) -> list[Path]:
    """The parquet files of a submission: `path` itself, or every `*.parquet` in the folder."""
    path = Path(path)
    if path.is_dir():
        files = sorted(p for p in path.iterdir() if p.suffix == ".parquet" and p.is_file())
        if not files:
            raise _error("the folder holds no .parquet file; expected AV2 challenge parquet files", path)
        return files
    if not path.exists():
        raise MissingDataError("submission file does not exist", dataset=DATASET, path=path)
    if not path.is_file():
        raise _error("is not a regular file; expected an AV2 challenge parquet", path)
    return [path]


def read_av2_submission(path: Path) -> tuple[Av2Submission, dict[str, Path]]:
    """Every scenario's forecasts of the submission `path` (a parquet file or a folder of
    them), checked as the module docstring says, and the file each scenario came from.

    Raises:
        MissingDataError: the path does not exist.
        SubmissionError: a defect of the file (named with its row, scenario and track), av2's
            validation refusing it, or a scenario found in two files of a folder.
    """
    out: Av2Submission = {}
    source: dict[str, Path] = {}
    for file in submission_files(path):
        for sid, tracks in _read_one(file).items():
            if sid in out:
                raise _error(
                    f"scenario {sid} appears in {source[sid].name} too; each scenario belongs in one file", file
                )
            out[sid], source[sid] = tracks, file
    return out, source


def write_av2_submission(path: Path, forecasts: Mapping[str, tuple[str, NDArrayFloat, NDArrayFloat]]) -> None:
    """Write `scenario id -> (track id, (K, 60, 2) trajectories, (K,) probabilities)` as an AV2
    challenge parquet with av2's `ChallengeSubmission.to_parquet`, atomically (a temporary
    sibling renamed into place). av2 validates the submission before anything is written.

    Raises:
        SubmissionError: av2 refuses the forecasts (a wrong shape, probabilities not summing to 1).
    """
    from av2.datasets.motion_forecasting.eval.submission import ChallengeSubmission

    try:
        submission = ChallengeSubmission(
            predictions={
                sid: (np.asarray(probs, dtype=np.float64), {tid: np.asarray(traj, dtype=np.float64)})
                for sid, (tid, traj, probs) in forecasts.items()
            }
        )
    except ValueError as exc:
        raise _error(f"av2's validation refused the forecasts: {str(exc).splitlines()[0]}", path) from None
    with atomic_path(Path(path), suffix=".parquet") as tmp:
        submission.to_parquet(tmp)
        _stamp(tmp)


def _stamp(path: Path) -> None:
    """Add `SUITE_METADATA_KEY` to the key-value metadata of the parquet file av2 wrote at
    `path` (read whole, written again with the same schema, columns and `pandas` key)."""
    import pyarrow.parquet as pq

    table = pq.read_table(path)
    metadata = {**(table.schema.metadata or {}), SUITE_METADATA_KEY: json.dumps(SUITE_METADATA).encode()}
    pq.write_table(table.replace_schema_metadata(metadata), path)


def is_suite_submission(path: Path) -> bool:
    """Whether `path` is a parquet file the suite wrote (its key-value metadata carries
    `SUITE_METADATA_KEY`); only its footer is read. Anything unreadable is not."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    try:
        metadata = pq.read_schema(path).metadata or {}
        stamp = json.loads(metadata[SUITE_METADATA_KEY])
    except (OSError, ValueError, KeyError, pa.ArrowException):
        return False
    return bool(isinstance(stamp, dict) and stamp.get("kind") == SUITE_METADATA["kind"])
