"""Run a method over a dataset split and score it with the one metric implementation."""

from __future__ import annotations

import json
import sys
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from bench.drivable import OffroadRule, offroad_modes
from bench.errors import MissingDataError, MissingMapError, SubmissionError
from bench.metrics import DEFAULT_KS, per_sample_dac, per_sample_displacement
from bench.registry import get_dataset, get_method
from bench.schema import MapRef, Sample
from bench.typing import NDArrayAny

EMBEDDED_DATASETS = ("nuscenes", "argoverse1", "argoverse2")
BATCH_SIZE = 256
DAC_KS = (1, 5, 6, 10)  # 6: Argoverse's official K; the rest match the displacement metrics
DacMode = Literal["auto", "on", "off"]


def offroad_rule(flavour: str) -> OffroadRule:
    """The off-road test a metric flavour uses: the devkit's spline resampling for
    `nuscenes_devkit`, the submitted points otherwise."""
    return "nuscenes_spline" if flavour == "nuscenes_devkit" else "points"


def offroad_matrix(
    adapter: Any,
    map_refs: Sequence[MapRef | None],
    keys: Sequence[str],
    trajectories: NDArrayAny,
    *,
    flavour: str,
) -> NDArrayAny:
    """(B, K) whether each of the (B, K, T, 2) global-frame trajectories leaves the drivable
    area of its sample's map (`keys` name the samples in the error for a missing map)."""
    offroad = np.zeros(trajectories.shape[:2], dtype=bool)
    rule = offroad_rule(flavour)
    for b, (ref, key) in enumerate(zip(map_refs, keys, strict=True)):
        if ref is None:
            raise MissingMapError(f"sample {key} has no map, so DAC cannot be computed", dataset=adapter.name,
                                  path=adapter.dataroot)
        offroad[b] = offroad_modes(trajectories[b], adapter.drivable_raster(ref), rule)
    return offroad


def batch_dac(
    adapter: Any,
    batch: Sequence[Sample],
    trajectories: NDArrayAny,
    probabilities: NDArrayAny,
    *,
    flavour: str,
    mode_valid: NDArrayAny | None = None,
) -> dict[str, NDArrayAny]:
    """(B,) `DAC_k` per sample for k in `DAC_KS`; every sample needs a map."""
    offroad = offroad_matrix(adapter, [s.map_ref for s in batch], [s.key for s in batch], trajectories, flavour=flavour)
    return {f"DAC_{k}": per_sample_dac(offroad, probabilities, k, mode_valid) for k in DAC_KS}


def _dac_enabled(mode: DacMode, first: Sample) -> bool:
    return mode == "on" or (mode == "auto" and first.map_ref is not None)


def open_dataset(
    name: str,
    dataroot: str | Path | None = None,
    split: str | None = None,
    *,
    version: str | None = None,
    prediction_scenes: str | Path | None = None,
) -> Any:
    """An adapter for `name`; with no dataroot, the embedded dataset (generated on first use)."""
    cls = get_dataset(name)
    if dataroot is None:
        if name not in EMBEDDED_DATASETS:
            raise MissingDataError(f"the embedded dataset has no {name} part; pass --dataroot", dataset=name)
        from adapters.synthetic.generate import ensure_embedded

        dataroot = ensure_embedded() / name
    kwargs: dict[str, Any] = {}
    if version is not None:
        if name != "nuscenes":
            raise MissingDataError("--version applies to nuscenes only", dataset=name)
        kwargs["version"] = version
    if prediction_scenes is not None:
        if name != "scenarionet":
            raise MissingDataError("--prediction-scenes applies to scenarionet only", dataset=name)
        kwargs["prediction_scenes"] = prediction_scenes
    return cls(dataroot, split, **kwargs)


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


def _progress(iterable: Any, total: int | None, desc: str, enabled: bool) -> Any:
    from tqdm import tqdm

    return tqdm(iterable, total=total, desc=desc, unit="batch", disable=not enabled, file=sys.stderr, leave=False)


@dataclass
class EvalResult:
    """Mean metrics over a split, and what produced them."""

    metrics: dict[str, float]
    dataset: str
    split: str
    protocol: str
    method: str
    flavour: str
    seed: int
    wall_s: float
    extra: dict[str, Any] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready mapping: metrics at the top level, plus provenance."""
        out: dict[str, Any] = dict(self.metrics)
        out["samples"] = int(self.metrics["samples"])
        out.update(dataset=self.dataset, split=self.split, protocol=self.protocol, method=self.method,
                   flavour=self.flavour, seed=self.seed, wall_s=round(self.wall_s, 3), **self.extra)
        return out


def _means(chunks: list[dict[str, NDArrayAny]], n: int) -> dict[str, float]:
    if n == 0:
        raise MissingDataError("no samples to evaluate in this split")
    out = {k: float(np.concatenate([c[k] for c in chunks]).mean()) for k in chunks[0]}
    out["samples"] = float(n)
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
) -> EvalResult:
    """Predict every sample of `adapter`'s split with `method_name` and score it.

    `dac`: `auto` adds DAC_k when the split has maps, `on` requires them, `off` skips DAC.
    """
    start = time.perf_counter()
    method = get_method(method_name)(adapter.protocol, seed=seed, **(method_options or {}))
    chunks, n = [], 0
    with_dac: bool | None = None
    for batch in _progress(batched(iter(adapter), BATCH_SIZE), None, f"{adapter.name}/{method_name}", progress):
        pred = method.predict(batch)
        gt = np.stack([s.future_xy for s in batch])
        gt_valid = np.stack([s.future_valid for s in batch])
        chunk = per_sample_displacement(pred.trajectories, pred.probabilities, gt, ks=ks, flavour=flavour, gt_valid=gt_valid)
        with_dac = _dac_enabled(dac, batch[0]) if with_dac is None else with_dac
        if with_dac:
            chunk.update(batch_dac(adapter, batch, pred.trajectories, pred.probabilities, flavour=flavour))
        chunks.append(chunk)
        n += len(batch)
    return EvalResult(_means(chunks, n), adapter.name, adapter.split, adapter.protocol.name, method_name, flavour, seed,
                      time.perf_counter() - start)


MAX_SUBMISSION_MODES = 25  # nuscenes-devkit's limit per prediction


def load_submission(path: Path, future_steps: int) -> dict[str, tuple[NDArrayAny, NDArrayAny]]:
    """Read a nuScenes-challenge submission: `{instance}_{sample}` -> ((K, T, 2), (K,))."""
    where: dict[str, Any] = {"dataset": "nuscenes", "path": path}
    if not path.is_file():
        raise MissingDataError("submission file does not exist", **where)
    try:
        records = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise SubmissionError(f"malformed JSON ({exc})", **where) from None
    if not isinstance(records, list):
        raise SubmissionError("expected a JSON list of predictions", **where)
    out: dict[str, tuple[NDArrayAny, NDArrayAny]] = {}
    for i, rec in enumerate(records):
        if not isinstance(rec, dict) or not {"instance", "sample", "prediction", "probabilities"} <= set(rec):
            raise SubmissionError(f"entry {i} lacks instance/sample/prediction/probabilities", **where)
        key = f"{rec['instance']}_{rec['sample']}"
        try:
            traj = np.asarray(rec["prediction"], dtype=np.float64)
            probs = np.asarray(rec["probabilities"], dtype=np.float64)
        except (ValueError, TypeError):
            raise SubmissionError(f"entry {i} ({key}): prediction/probabilities are not numeric arrays", **where) from None
        if traj.ndim != 3 or traj.shape[1:] != (future_steps, 2) or probs.shape != traj.shape[:1]:
            raise SubmissionError(
                f"entry {i} ({key}): expected prediction [K][{future_steps}][2] and probabilities [K], got {list(traj.shape)} and {list(probs.shape)}",
                **where,
            )
        if not 1 <= traj.shape[0] <= MAX_SUBMISSION_MODES:
            raise SubmissionError(f"entry {i} ({key}): {traj.shape[0]} modes; 1 to {MAX_SUBMISSION_MODES} allowed", **where)
        if not (np.isfinite(traj).all() and np.isfinite(probs).all()):
            raise SubmissionError(f"entry {i} ({key}): NaN or infinite values", **where)
        if (probs < 0).any() or abs(probs.sum() - 1.0) > 1e-3:
            raise SubmissionError(f"entry {i} ({key}): probabilities sum to {probs.sum():.6g}, not 1", **where)
        if key in out:
            raise SubmissionError(f"entry {i}: {key} appears twice", **where)
        out[key] = (traj, probs)
    return out


def evaluate_submission(
    adapter: Any,
    path: Path,
    *,
    flavour: str = "paper",
    ks: Sequence[int] = DEFAULT_KS,
    progress: bool = False,
    dac: DacMode = "auto",
) -> EvalResult:
    """Score a nuScenes-format submission against the ground truth of `adapter`'s split."""
    start = time.perf_counter()
    preds = load_submission(path, adapter.protocol.future_steps)
    wanted = set(adapter.tokens)
    unknown = sorted(set(preds) - wanted)
    if unknown:
        raise SubmissionError(f"{len(unknown)} predictions are not in split {adapter.split} (first: {unknown[0]})", dataset="nuscenes", path=path)
    missing = sorted(wanted - set(preds))
    if missing:
        raise SubmissionError(f"{len(missing)} instances of split {adapter.split} have no prediction (first: {missing[0]})", dataset="nuscenes", path=path)
    chunks, n = [], 0
    with_dac: bool | None = None
    for batch in _progress(batched(iter(adapter), BATCH_SIZE), None, "submission", progress):
        k_max = max(preds[s.key][0].shape[0] for s in batch)
        traj = np.zeros((len(batch), k_max, adapter.protocol.future_steps, 2))
        probs = np.zeros((len(batch), k_max))
        valid = np.zeros((len(batch), k_max), bool)
        for b, s in enumerate(batch):
            t, p = preds[s.key]
            traj[b, : len(p)], probs[b, : len(p)], valid[b, : len(p)] = t, p, True
        gt = np.stack([s.future_xy for s in batch])
        chunk = per_sample_displacement(traj, probs, gt, ks=ks, flavour=flavour, mode_valid=valid,
                                        gt_valid=np.stack([s.future_valid for s in batch]))
        with_dac = _dac_enabled(dac, batch[0]) if with_dac is None else with_dac
        if with_dac:
            chunk.update(batch_dac(adapter, batch, traj, probs, flavour=flavour, mode_valid=valid))
        chunks.append(chunk)
        n += len(batch)
    return EvalResult(_means(chunks, n), adapter.name, adapter.split, adapter.protocol.name, f"submission:{path.name}",
                      flavour, 0, time.perf_counter() - start)
