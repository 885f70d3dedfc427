"""nuScenes prediction-challenge JSON submissions: read and checked entry by entry
(`load_submission`), and scored against a split through the one `Scorer`
(`evaluate_nuscenes_submission`, which `bench.evaluation.submissions` dispatches to for a
dataset whose `submission_format` is `nuscenes-json`)."""

from __future__ import annotations

import json
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from bench.core.adapter import TokenAdapter
from bench.core.errors import MissingDataError, SubmissionError
from bench.core.metrics import DEFAULT_KS
from bench.core.scoring import DacMode, EvalResult, Scorer, point_name
from bench.core.typing import NDArrayAny, NDArrayFloat
from bench.core.validate import MAX_ABS_COORD_M, describe_value, first_bad_index
from bench.evaluation.harness import BATCH_SIZE, SplitRasters, batched, progress_bar, provenance, score_submitted_batch

MAX_SUBMISSION_MODES = 25  # nuscenes-devkit's limit per prediction


SUBMISSION_FIELDS = ("instance", "sample", "prediction", "probabilities")
PROBABILITY_SUM_TOLERANCE = 1e-3


def _json_kind(value: Any) -> str:
    """What a parsed JSON value is, in JSON's words: `a string '1.0'`, `a boolean true`, ..."""
    if isinstance(value, bool):
        return f"a boolean {'true' if value else 'false'}"
    if value is None:
        return "null"
    if isinstance(value, str):
        return f"a string {value[:24]!r}" + ("..." if len(value) > 24 else "")
    if isinstance(value, (int, float)):
        return f"a number {value:g}" if isinstance(value, float) or abs(value) < 10**15 else "a number"
    if isinstance(value, list):
        return f"a list of {len(value)}"
    return "an object" if isinstance(value, dict) else type(value).__name__


def _is_number(value: Any) -> bool:
    """A JSON number: int or float, not a boolean (which Python counts as an int)."""
    return type(value) is float or type(value) is int


def _as_float_array(values: list[Any], what: str, where: str) -> NDArrayFloat:
    """`values` (numbers only, already checked) as float64; an integer literal too large for a
    float is named rather than raising OverflowError."""
    try:
        return np.array(values, dtype=np.float64)
    except OverflowError:
        raise SubmissionError(f"{where}: {what} holds an integer too large for a float") from None


def _submission_prediction(value: Any, steps: int, where: str) -> NDArrayFloat:
    """(K, T, 2) from an entry's `prediction`, naming the first misplaced or non-number value."""
    shape = f"expected prediction [K][{steps}][2] (K = 1 to {MAX_SUBMISSION_MODES} modes of {steps} [x, y] steps)"
    if not isinstance(value, list) or not value:
        raise SubmissionError(f"{where}: {shape}, got {_json_kind(value)}")
    if len(value) > MAX_SUBMISSION_MODES:
        raise SubmissionError(f"{where}: {len(value)} modes; 1 to {MAX_SUBMISSION_MODES} allowed")
    for k, mode in enumerate(value):
        if not isinstance(mode, list) or len(mode) != steps:
            raise SubmissionError(f"{where}: {shape}; mode {k} is {_json_kind(mode)}")
        for t, step in enumerate(mode):
            if not isinstance(step, list) or len(step) != 2:
                raise SubmissionError(f"{where}: {shape}; mode {k} step {t} is {_json_kind(step)}, not [x, y]")
            for c, v in enumerate(step):
                if not _is_number(v):
                    raise SubmissionError(
                        f"{where}: prediction holds {_json_kind(v)} at mode {k} step {t} ({'xy'[c]}); "
                        "coordinates must be JSON numbers"
                    )
    traj = _as_float_array(value, "prediction", where)
    bad = first_bad_index(traj, limit=MAX_ABS_COORD_M)
    if bad is not None:
        raise SubmissionError(f"prediction {where} {point_name(bad)} = {describe_value(float(traj[bad]))}")
    return traj


def _submission_probabilities(value: Any, modes: int, where: str) -> NDArrayFloat:
    """(K,) from an entry's `probabilities`: numbers, finite, >= 0, summing to 1."""
    if not isinstance(value, list):
        raise SubmissionError(f"{where}: expected probabilities [K], one number per mode, got {_json_kind(value)}")
    if len(value) != modes:
        raise SubmissionError(
            f"{where}: {len(value)} probabilities for {modes} prediction modes; expected one per mode"
        )
    for k, v in enumerate(value):
        if not _is_number(v):
            raise SubmissionError(
                f"{where}: probabilities hold {_json_kind(v)} at mode {k}; probabilities must be JSON numbers"
            )
    probs = _as_float_array(value, "probabilities", where)
    bad = first_bad_index(probs)
    if bad is not None:
        raise SubmissionError(f"probability {describe_value(float(probs[bad]))} at {where}, mode {bad[0]}")
    if (probs < 0).any():
        k = int(np.argmax(probs < 0))
        raise SubmissionError(f"probability {probs[k]:g} at {where}, mode {k}; probabilities must be >= 0")
    total = float(probs.sum())
    if abs(total - 1.0) > PROBABILITY_SUM_TOLERANCE:
        raise SubmissionError(f"{where}: probabilities sum to {total:.6g}, not 1")
    return probs


def _submission_records(path: Path) -> list[Any]:
    """The parsed top-level JSON list of a submission file, or a `SubmissionError` that says
    what the file is instead (a folder, empty, not UTF-8, malformed, not a list)."""
    where: dict[str, Any] = {"dataset": "nuscenes", "path": path}
    if path.is_dir():
        raise SubmissionError("is a folder; expected the submission's JSON file", **where)
    if not path.is_file():
        raise MissingDataError("submission file does not exist", **where)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise SubmissionError(f"cannot read the submission ({exc.strerror or exc})", **where) from None
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise SubmissionError(
            f"not UTF-8 text (byte 0x{raw[exc.start]:02x} at offset {exc.start}); a submission is a JSON file", **where
        ) from None
    if not text.strip():
        raise SubmissionError("the file is empty; expected a JSON list of predictions", **where)
    try:
        records = json.loads(text)
    except json.JSONDecodeError as exc:
        raise SubmissionError(f"malformed JSON at line {exc.lineno} column {exc.colno}: {exc.msg}", **where) from None
    except (ValueError, RecursionError) as exc:  # an integer literal beyond int limits, absurd nesting
        raise SubmissionError(f"malformed JSON ({exc})", **where) from None
    if not isinstance(records, list):
        kind = "a JSON object" if isinstance(records, dict) else _json_kind(records)
        raise SubmissionError(f"expected a JSON list of predictions, got {kind}", **where)
    return records


def load_submission(path: Path, future_steps: int) -> dict[str, tuple[NDArrayAny, NDArrayAny]]:
    """Read a nuScenes-challenge submission: `{instance}_{sample}` -> ((K, T, 2), (K,)).

    Each entry is an object with string tokens `instance` and `sample`, `prediction`
    [K][future_steps][2] (global frame, metres, JSON numbers within `MAX_ABS_COORD_M`) and
    `probabilities` [K] (finite, >= 0, summing to 1 within 1e-3), 1 <= K <= 25; no key
    twice. The first violation is named with its entry, mode, step and value.
    """
    records = _submission_records(path)
    out: dict[str, tuple[NDArrayAny, NDArrayAny]] = {}
    first_entry: dict[str, int] = {}
    try:
        for i, rec in enumerate(records):
            where = f"entry {i}"
            if not isinstance(rec, dict):
                raise SubmissionError(
                    f"{where}: expected an object with {', '.join(SUBMISSION_FIELDS)}, got {_json_kind(rec)}"
                )
            missing = [f for f in SUBMISSION_FIELDS if f not in rec]
            if missing:
                raise SubmissionError(f"{where} lacks {', '.join(missing)}")
            for field_name in ("instance", "sample"):
                if not isinstance(rec[field_name], str) or not rec[field_name]:
                    raise SubmissionError(
                        f"{where}: {field_name} must be a token string, got {_json_kind(rec[field_name])}"
                    )
            key = f"{rec['instance']}_{rec['sample']}"
            traj = _submission_prediction(rec["prediction"], future_steps, where)
            probs = _submission_probabilities(rec["probabilities"], traj.shape[0], where)
            if key in out:
                raise SubmissionError(f"{where}: {key} appears twice (first at entry {first_entry[key]})")
            out[key], first_entry[key] = (traj, probs), i
    except SubmissionError as exc:  # the entry helpers know the entry, this function the file
        raise SubmissionError(exc.problem, dataset="nuscenes", path=path) from None
    return out


def evaluate_nuscenes_submission(
    adapter: TokenAdapter,
    path: Path,
    *,
    flavour: str = "paper",
    ks: Sequence[int] = DEFAULT_KS,
    progress: bool = False,
    dac: DacMode = "auto",
    workers: int = 1,
) -> EvalResult:
    """Score a nuScenes-challenge JSON (`load_submission`) against the ground truth of
    `adapter`'s split, read by `workers` processes, through `bench.core.scoring.Scorer`."""
    start = time.perf_counter()
    preds = load_submission(path, adapter.protocol.future_steps)
    wanted = set(adapter.tokens)
    unknown = sorted(set(preds) - wanted)
    if unknown:
        raise SubmissionError(
            f"{len(unknown)} predictions are not in split {adapter.split} (first: {unknown[0]})",
            dataset="nuscenes",
            path=path,
        )
    missing = sorted(wanted - set(preds))
    if missing:
        raise SubmissionError(
            f"{len(missing)} instances of split {adapter.split} have no prediction (first: {missing[0]})",
            dataset="nuscenes",
            path=path,
        )
    scorer = Scorer(flavour=flavour, ks=ks, dac=dac, drivable=SplitRasters(adapter))
    for batch in progress_bar(batched(adapter.samples(workers), BATCH_SIZE), None, "submission", progress):
        k_max = max(preds[s.key][0].shape[0] for s in batch)
        traj = np.zeros((len(batch), k_max, adapter.protocol.future_steps, 2))
        probs = np.zeros((len(batch), k_max))
        valid = np.zeros((len(batch), k_max), bool)
        for b, s in enumerate(batch):
            t, p = preds[s.key]
            traj[b, : len(p)], probs[b, : len(p)], valid[b, : len(p)] = t, p, True
        score_submitted_batch(scorer, adapter, batch, traj, probs, valid, [s.key for s in batch])
    return scorer.result(
        dataset=adapter.name,
        split=adapter.split,
        method=f"submission:{path.name}",
        details=provenance(adapter, 0, start),
    )
