"""Run a method over a dataset split, or read a submission, and score it through the one
scorer (`bench.scoring.Scorer`): `evaluate_method` for a registered method (a baseline, or a
trained run as the method `run`), `evaluate_submission` for a submission file: the nuScenes
challenge JSON (`load_submission`, here), or for an Argoverse 2 split the AV2 challenge
parquet (`bench.av2_submission`). Both check what they score first: the method's output
(`check_method_output`), the submission entry by entry, the ground truth (`ground_truth`)."""

from __future__ import annotations

import json
import sys
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from pathlib import Path
from typing import Any, cast

import numpy as np

from bench.core.errors import (
    BenchError,
    DataFormatError,
    MethodError,
    MissingDataError,
    NonFiniteError,
    SubmissionError,
)
from bench.core.method import Method, PredictionBatch
from bench.core.metrics import DEFAULT_KS
from bench.core.registry import get_method
from bench.core.schema import Sample
from bench.core.typing import NDArrayAny, NDArrayBool, NDArrayFloat
from bench.core.validate import MAX_ABS_COORD_M, describe_value, first_bad_index
from bench.scoring import DacInputs, DacMode, EvalResult, Scorer, check_method_output, point_name

BATCH_SIZE = 256


def batched(samples: Iterator[Sample], size: int) -> Iterator[list[Sample]]:
    """Consecutive lists of at most `size` samples."""
    batch: list[Sample] = []
    for s in samples:
        batch.append(s)
        if len(batch) == size:
            yield batch
            batch = []
    if batch:
        yield batch


def progress_bar(batches: Iterable[Sequence[Sample]], total: int | None, desc: str, enabled: bool) -> Iterator[Any]:
    """`batches` (lists of samples), counted in samples by a tqdm progress bar on stderr when
    `enabled` (`total`: the samples expected, None when unknown)."""
    from tqdm import tqdm

    with tqdm(total=total, desc=desc, unit="sample", disable=not enabled, file=sys.stderr, leave=False) as bar:
        for batch in batches:
            yield batch
            bar.update(len(batch))


class SplitRasters:
    """What `Scorer` needs of the split's adapter for DAC (`name`, `dataroot` and
    `drivable_raster`), with the drivable rasters of the last `keep` maps held here: the
    scorer asks for one raster per sample, and an adapter's own lookup (a path parse and a
    cached map load) cost 30 us each, 1.2 s of a 40,000-sample eval. Bounded, as the
    adapters' own caches, because a split of Argoverse 2 scenarios has a map per sample."""

    def __init__(self, adapter: Any, keep: int = 4) -> None:
        """Serve `adapter`'s rasters, holding the last `keep` of them."""
        self.adapter = adapter
        self.name = adapter.name
        self.dataroot = adapter.dataroot
        self.keep = keep
        self._rasters: dict[Any, Any] = {}

    def drivable_raster(self, ref: Any) -> Any:
        """`adapter.drivable_raster(ref)`, from the last few maps asked for when it is one of them."""
        raster = self._rasters.get(ref)
        if raster is None:
            if len(self._rasters) >= self.keep:
                self._rasters.pop(next(iter(self._rasters)))
            raster = self._rasters[ref] = self.adapter.drivable_raster(ref)
        return raster


def _read_notes(adapter: Any) -> dict[str, Any]:
    """What the adapter noted while reading: neighbour frames it treated as missing because
    their coordinates were bad (docs/reliability.md)."""
    return {"bad_neighbour_frames": int(getattr(adapter, "bad_neighbour_frames", 0))}


def ground_truth(adapter: Any, batch: Sequence[Sample]) -> tuple[NDArrayFloat, NDArrayBool]:
    """(B, T, 2) global-frame future positions and (B, T) their validity, checked: every
    sample needs an observed future frame, and observed frames must be finite and within
    `MAX_ABS_COORD_M` (the adapters check this where they read; this names the sample when
    one did not)."""
    gt = np.stack([s.future_xy for s in batch]).astype(np.float64)
    valid = np.stack([s.future_valid for s in batch]).astype(bool)
    unobserved = ~valid.any(1)
    if unobserved.any():
        key = batch[int(np.argmax(unobserved))].key
        raise DataFormatError(
            f"sample {key} has no observed future frame, so it cannot be scored", dataset=adapter.name
        )
    bad = first_bad_index(gt, limit=MAX_ABS_COORD_M, mask=valid)
    if bad is not None:
        b, t, c = bad
        raise NonFiniteError(
            f"sample {batch[b].key}, future step {t}: {'xy'[c]} = {describe_value(float(gt[bad]))} in "
            "the ground truth; refusing to score it",
            dataset=adapter.name,
        )
    return gt, valid


def score_submitted_batch(
    scorer: Scorer,
    adapter: Any,
    batch: Sequence[Sample],
    trajectories: NDArrayFloat,
    probabilities: NDArrayFloat,
    mode_valid: NDArrayBool,
    keys: Sequence[str],
) -> None:
    """Add one batch of a submission to `scorer`: its (B, K, T, 2) global-frame trajectories,
    (B, K) probabilities and which modes exist (fewer modes are padded), against the batch's
    checked ground truth; `keys` name the samples in errors (the per-sample values are keyed
    by `Sample.key`, as every other result's)."""
    gt, gt_valid = ground_truth(adapter, batch)
    scorer.add(
        trajectories,
        probabilities,
        gt,
        gt_valid=gt_valid,
        mode_valid=mode_valid,
        dac_inputs=DacInputs(trajectories, [s.map_ref for s in batch], keys, gt),
        keys=[s.key for s in batch],
    )


def make_method(adapter: Any, method_name: str, *, seed: int = 0, options: dict[str, Any] | None = None) -> Method:
    """The registered method `method_name` for `adapter`'s protocol; a method that draws
    rasters (`needs_maps`, a trained run) gets the adapter's map loader."""
    cls = get_method(method_name)
    kwargs = dict(options or {})
    if getattr(cls, "needs_maps", False):
        kwargs.setdefault("map_loader", adapter.load_map)
    try:
        return cast(Method, cls(adapter.protocol, seed=seed, **kwargs))
    except BenchError:
        raise  # already one line naming the file (a run folder that is not a run)
    except Exception as exc:  # noqa: BLE001 - a method's own failure is named, its traceback kept for --debug
        raise MethodError(
            f"method {method_name!r} raised {_exception_line(exc)} when constructed for the "
            f"{adapter.protocol.name} protocol",
            dataset=adapter.name,
        ) from exc


# The longest exception message quoted in a one-line error (a method may raise with a page of text).
MAX_QUOTED_CHARS = 300


def _exception_line(exc: BaseException) -> str:
    """`TypeName: message`, on one line and at most `MAX_QUOTED_CHARS` of the message."""
    text = " ".join(str(exc).split())
    if len(text) > MAX_QUOTED_CHARS:
        text = text[: MAX_QUOTED_CHARS - 3] + "..."
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def predict_named(
    method: Method, method_name: str, batch: Sequence[Sample], first_index: int, adapter: Any
) -> PredictionBatch:
    """`method.predict(batch)`; an exception the method raises becomes one `MethodError`
    naming the method and the sample: its index in the split's order and its key. The
    batch (whose first sample has index `first_index`) is predicted again sample by sample
    to find the first one that raises alone; when none does, the error names the batch."""
    try:
        out = method.predict(batch)
    except BenchError:
        raise
    except Exception as exc:  # noqa: BLE001 - a method's own failure is named, its traceback kept for --debug
        where = f"a batch of {len(batch)} samples (indices {first_index} to {first_index + len(batch) - 1})"
        cause: BaseException = exc
        for b, sample in enumerate(batch):
            try:
                method.predict([sample])
            except Exception as alone:  # noqa: BLE001 - the same search, sample by sample
                where, cause = f"sample {first_index + b} (key {sample.key})", alone
                break
        raise MethodError(
            f"method {method_name!r} raised {_exception_line(cause)} while predicting {where} of "
            f"{adapter.name}/{adapter.split}",
            dataset=adapter.name,
        ) from cause
    if not isinstance(out, PredictionBatch):
        raise MethodError(
            f"method {method_name!r} returned {type(out).__name__} for samples {first_index} to "
            f"{first_index + len(batch) - 1} of {adapter.name}/{adapter.split}, not a PredictionBatch",
            dataset=adapter.name,
        )
    return out


def evaluate_method(
    adapter: Any,
    method_name: str,
    *,
    flavour: str = "paper",
    seed: int = 0,
    ks: Sequence[int] = DEFAULT_KS,
    progress: bool = False,
    method_options: dict[str, Any] | None = None,
    dac: DacMode = "auto",
    workers: int = 1,
    on_batch: Callable[[Sequence[Sample], PredictionBatch], None] | None = None,
) -> EvalResult:
    """Predict every sample of `adapter`'s split with `method_name` (a baseline, or a trained
    run as the method `run`) and score it through `bench.scoring.Scorer`: the method's
    global-frame output is checked, then scored against the checked ground truth, with the
    method's diagnostics.

    `dac`: `auto` adds DAC_k when the split has maps, `on` requires them, `off` skips DAC.
    `workers`: reader processes (`DatasetAdapter.samples`); the result does not depend on it.
    `on_batch` receives every batch with its checked predictions (`eval --write-submission`
    collects them there).
    """
    start = time.perf_counter()
    method = make_method(adapter, method_name, seed=seed, options=method_options)
    scorer = Scorer(flavour=flavour, ks=ks, dac=dac, drivable=SplitRasters(adapter))
    first_index = 0
    for batch in progress_bar(
        batched(adapter.samples(workers), BATCH_SIZE), None, f"{adapter.name}/{method_name}", progress
    ):
        pred = predict_named(method, method_name, batch, first_index, adapter)
        first_index += len(batch)
        keys = [s.key for s in batch]
        check_method_output(
            method_name,
            keys,
            pred.trajectories,
            pred.probabilities,
            future_steps=adapter.protocol.future_steps,
            dataset=adapter.name,
        )
        gt, gt_valid = ground_truth(adapter, batch)
        scorer.add(
            pred.trajectories,
            pred.probabilities,
            gt,
            gt_valid=gt_valid,
            dac_inputs=DacInputs(pred.trajectories, [s.map_ref for s in batch], keys, gt),
            diagnostics=pred.diagnostics,
        )
        if on_batch is not None:
            on_batch(batch, pred)
    return scorer.result(
        dataset=adapter.name,
        split=adapter.split,
        method=method_name,
        details=provenance(adapter, seed, start),
    )


def provenance(adapter: Any, seed: int, start: float) -> dict[str, Any]:
    """A harness result's details: the protocol, the seed, the wall time (seconds) since
    `start`, and what the adapter noted while reading."""
    return {
        "protocol": adapter.protocol.name,
        "seed": seed,
        "wall_s": round(time.perf_counter() - start, 3),
        **_read_notes(adapter),
    }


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


def evaluate_submission(
    adapter: Any,
    path: Path,
    *,
    flavour: str | None = None,
    ks: Sequence[int] | None = None,
    progress: bool = False,
    dac: DacMode = "auto",
    workers: int = 1,
) -> EvalResult:
    """Score a submission against the ground truth of `adapter`'s split, read by `workers`
    processes: for an Argoverse 2 split an AV2 challenge parquet or a folder of them
    (`bench.av2_submission`; by default the `av2` flavour at k = 1, 6, the leaderboard's),
    otherwise a nuScenes-format JSON (by default the `paper` flavour at `DEFAULT_KS`)."""
    if adapter.name == "argoverse2":
        from bench.av2_submission import AV2_FLAVOUR, AV2_KS, evaluate_av2_submission

        return evaluate_av2_submission(
            adapter,
            path,
            flavour=flavour or AV2_FLAVOUR,
            ks=AV2_KS if ks is None else ks,
            progress=progress,
            dac=dac,
            workers=workers,
        )
    flavour = flavour or "paper"
    ks = DEFAULT_KS if ks is None else ks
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
