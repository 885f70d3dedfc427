"""`check_method`: the named checks every method must pass before its numbers mean anything,
in the spirit of scikit-learn's `check_estimator`.

A method (`bench.core.method.Method`) is run on real samples of the embedded dataset under
each protocol it claims (nuScenes: 2 Hz, 6 s; Argoverse 1.1: 10 Hz, 3 s), and each check
reports by name:

- `registry_name`: the class has a `name`; when registered, the registry resolves that
  name to this class;
- `shapes`: (B, K >= 1, T, 2) trajectories and (B, K) probabilities for B samples and the
  protocol's T future frames;
- `finite`: every coordinate finite and within `bench.core.validate.MAX_ABS_COORD_M`
  metres (global frame), every probability finite;
- `probabilities`: each >= 0, each row summing to 1 (within 1e-6);
- `deterministic`: two instances with the same seed give the same output;
- `no_mutation`: every array of every input sample is unchanged after `predict`;
- `no_future`: the output does not change when the samples' ground-truth futures are
  replaced (a method must not read what it is scored against; an oracle, which sets
  `Method.reads_ground_truth`, chooses by it by definition and is exempt);
- `batch_independent`: a sample's prediction is the same alone as within the batch.

Each check runs under every protocol (`shapes[nuscenes]`, `shapes[argoverse1]`). A
failing check raises `MethodCheckError` naming it (or, with `raise_on_failure=False`,
comes back as a failed `CheckResult`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from itertools import islice
from pathlib import Path
from typing import Any, Final

import numpy as np

from bench.core.method import Method, PredictionBatch
from bench.core.schema import Sample
from bench.core.typing import NDArrayAny
from bench.core.validate import MAX_ABS_COORD_M, first_bad_index

# The embedded split each protocol's samples come from.
PROTOCOL_SPLITS: Final = {"nuscenes": "mini_val", "argoverse1": "val"}
CHECK_SAMPLES: Final = 6
PROBABILITY_ATOL: Final = 1e-6
CHECK_NAMES: Final = (
    "registry_name",
    "shapes",
    "finite",
    "probabilities",
    "deterministic",
    "no_mutation",
    "no_future",
    "batch_independent",
)


class MethodCheckError(AssertionError):
    """A method failed the check `check` (its name, e.g. `probabilities[nuscenes]`)."""

    def __init__(self, check: str, message: str) -> None:
        self.check = check
        super().__init__(f"check_method: {check} failed: {message}")


@dataclass(frozen=True)
class CheckResult:
    """One check's outcome: its name (with the protocol in brackets), and why it failed."""

    check: str
    passed: bool
    message: str = ""


def check_samples(dataset: str, n: int = CHECK_SAMPLES) -> list[Sample]:
    """The first `n` samples of the embedded `dataset`'s check split (generated on first use)."""
    from bench.datasets import open_dataset

    return list(islice(open_dataset(dataset, None, PROTOCOL_SPLITS[dataset]), n))


def _arrays(sample: Sample) -> Iterator[tuple[str, NDArrayAny]]:
    for f in dataclasses.fields(sample):
        value = getattr(sample, f.name)
        if isinstance(value, np.ndarray):
            yield f.name, value


def _predict(cls: type[Method], samples: Sequence[Sample], seed: int, options: Mapping[str, Any]) -> PredictionBatch:
    protocol = _protocol_of(samples)
    return cls(protocol, seed=seed, **options).predict(samples)


def _protocol_of(samples: Sequence[Sample]) -> Any:
    from bench.core.protocols import get_protocol

    return get_protocol(samples[0].protocol)


def _same(a: PredictionBatch, b: PredictionBatch) -> bool:
    return bool(
        a.trajectories.shape == b.trajectories.shape
        and np.array_equal(a.trajectories, b.trajectories)
        and np.array_equal(a.probabilities, b.probabilities)
    )


def _check_registry(cls: type[Method]) -> str:
    from bench.core.registry import METHODS, get_method

    name = getattr(cls, "name", None)
    if not isinstance(name, str) or not name.isidentifier():
        return f"{cls.__name__}.name must be an identifier string, got {name!r}"
    if name in METHODS and get_method(name) is not cls:
        return f"the registry resolves {name!r} to {METHODS[name]}, not to {cls.__module__}.{cls.__qualname__}"
    return ""


def _output_problem(out: PredictionBatch, samples: Sequence[Sample], check: str) -> str:
    traj, probs = np.asarray(out.trajectories), np.asarray(out.probabilities)
    steps = _protocol_of(samples).future_steps
    if check == "shapes":
        if traj.ndim != 4 or traj.shape[0] != len(samples) or traj.shape[1] < 1 or traj.shape[2:] != (steps, 2):
            return f"trajectories have shape {list(traj.shape)}; expected [{len(samples)}, K >= 1, {steps}, 2]"
        if probs.shape != traj.shape[:2]:
            return f"probabilities have shape {list(probs.shape)}; expected {list(traj.shape[:2])}"
        return ""
    if check == "finite":
        bad = first_bad_index(traj, limit=MAX_ABS_COORD_M)
        if bad is not None:
            return f"trajectory value {traj[bad]!r} at index {list(bad)} (finite, |x| <= {MAX_ABS_COORD_M:g} m)"
        if not np.isfinite(probs).all():
            return "a probability is not finite"
        return ""
    if (probs < 0).any():
        i, k = np.argwhere(probs < 0)[0]
        return f"probability {probs[i, k]!r} < 0 at sample {i}, mode {k}"
    sums = probs.sum(1)
    off = np.flatnonzero(np.abs(sums - 1.0) > PROBABILITY_ATOL)
    if off.size:
        return f"probabilities of sample {off[0]} sum to {sums[off[0]]!r}, not 1"
    return ""


def _protocol_checks(
    cls: type[Method], samples: list[Sample], options: Mapping[str, Any], seed: int
) -> Iterator[tuple[str, Callable[[], str]]]:
    """(check name, a callable returning '' or why it failed) for one protocol's samples."""
    state: dict[str, PredictionBatch] = {}

    def first() -> PredictionBatch:
        if "out" not in state:
            state["out"] = _predict(cls, samples, seed, options)
        return state["out"]

    def mutation() -> str:
        before = [{k: v.copy() for k, v in _arrays(s)} for s in samples]
        _predict(cls, samples, seed, options)
        for i, (s, saved) in enumerate(zip(samples, before, strict=True)):
            for k, v in _arrays(s):
                if not np.array_equal(v, saved[k], equal_nan=True):
                    return f"predict changed sample {i}'s {k}"
        return ""

    def future() -> str:
        if cls.reads_ground_truth:
            return ""  # an oracle, by its definition
        hidden = [
            dataclasses.replace(
                s, future_xy=np.full_like(s.future_xy, 1.0e5), future_valid=np.zeros_like(s.future_valid)
            )
            for s in samples
        ]
        return "" if _same(first(), _predict(cls, hidden, seed, options)) else "the output depends on the ground truth"

    def alone() -> str:
        out = first()
        for i in (0, len(samples) - 1):
            single = _predict(cls, samples[i : i + 1], seed, options)
            ok = single.trajectories.shape[1:] == out.trajectories.shape[1:] and np.allclose(
                single.trajectories[0], out.trajectories[i], atol=1e-6
            )
            if not ok or not np.allclose(single.probabilities[0], out.probabilities[i], atol=1e-6):
                return f"sample {i} predicted alone differs from sample {i} predicted in a batch of {len(samples)}"
        return ""

    yield "shapes", lambda: _output_problem(first(), samples, "shapes")
    yield "finite", lambda: _output_problem(first(), samples, "finite")
    yield "probabilities", lambda: _output_problem(first(), samples, "probabilities")
    yield (
        "deterministic",
        lambda: "" if _same(first(), _predict(cls, samples, seed, options)) else "two runs with one seed differ",
    )
    yield "no_mutation", mutation
    yield "no_future", future
    yield "batch_independent", alone


def check_method(
    cls: type[Method],
    *,
    options: Mapping[str, Any] | None = None,
    protocols: Sequence[str] = tuple(PROTOCOL_SPLITS),
    samples: Mapping[str, Sequence[Sample]] | None = None,
    seed: int = 3,
    raise_on_failure: bool = True,
) -> list[CheckResult]:
    """Run every named check (module docstring) on the method class `cls`, constructed as
    `cls(protocol, seed=seed, **options)`, under each of `protocols` (`nuscenes`,
    `argoverse1`) on `samples[protocol]` (default: embedded samples). Raises
    `MethodCheckError` at the first failure unless `raise_on_failure` is False; returns
    every check's result."""
    options = dict(options or {})
    results: list[CheckResult] = []

    def record(name: str, problem: str) -> None:
        results.append(CheckResult(name, not problem, problem))
        if problem and raise_on_failure:
            raise MethodCheckError(name, problem)

    record("registry_name", _check_registry(cls))
    for protocol in protocols:
        if protocol not in PROTOCOL_SPLITS:
            raise ValueError(f"check_method: unknown protocol {protocol!r}; known: {', '.join(PROTOCOL_SPLITS)}")
        batch = list(samples[protocol]) if samples and protocol in samples else check_samples(protocol)
        for name, run in _protocol_checks(cls, batch, options, seed):
            try:
                problem = run()
            except MethodCheckError:
                raise
            except Exception as exc:  # noqa: BLE001 - a check that crashes the method fails, by name
                problem = f"predict raised {type(exc).__name__}: {exc}"
            record(f"{name}[{protocol}]", problem)
    return results


def check_run(run_dir: Path, *, raise_on_failure: bool = True) -> list[CheckResult]:
    """`check_method` on a finished run of a learned method (the registered method `run`,
    `bench.training.trained.TrainedMethod`), under the protocol it was trained for, on embedded
    samples with their maps. A learned method is checked this way: through what it learned.
    A run that cannot be loaded raises the `BenchError` naming its file before any check
    runs (bad input, not a failed check)."""
    from bench.core.errors import BenchError
    from bench.core.jsonio import read_json_object
    from bench.core.protocols import get_protocol
    from bench.core.registry import get_method
    from bench.datasets import open_dataset
    from bench.training.rundir import RunDir

    meta_path = RunDir(Path(run_dir)).meta
    meta = read_json_object(meta_path, what="run metadata")
    protocol = meta.get("protocol")
    if not isinstance(protocol, str) or protocol not in PROTOCOL_SPLITS:
        raise BenchError(
            f"the run predicts under the {protocol!r} protocol; check_run checks {', '.join(PROTOCOL_SPLITS)} runs",
            path=meta_path,
        )
    loader = open_dataset(protocol, None, PROTOCOL_SPLITS[protocol]).load_map
    method = get_method("run")
    # Load the run once before any check: a run that cannot be read (a missing, truncated or
    # other-config final.pt, a bad config.json) is bad input, one line naming the file, not
    # a failure of every check that would construct it.
    method(get_protocol(protocol), run_dir=Path(run_dir), map_loader=loader)
    return check_method(
        method,
        options={"run_dir": Path(run_dir), "map_loader": loader},
        protocols=(protocol,),
        raise_on_failure=raise_on_failure,
    )
