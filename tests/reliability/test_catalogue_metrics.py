"""Catalogue, metrics: a non-finite value never becomes a score (issue 8, class 2 "Metrics" and
"Submissions").

Three doors lead a number into the metrics, and each is covered here:

- a nuScenes-challenge submission (`eval --submission FILE`): one valid submission of the
  embedded nuScenes mini_val split is built once, and each case corrupts one thing in a copy;
- a method's output (`eval --method NAME`): a test method registered for the duration of a
  case returns NaN, an infinity, an absurd coordinate or no modes for one sample;
- the Python metric API (`bench.core.metrics`, `bench.core.drivable`), which raises `NonFiniteError`
  naming the input.

Every CLI case checks the catalogue guarantees (conftest.py): exit 2, one line naming the file
(or the method and the sample), no traceback, the submission's folder untouched.
"""

from __future__ import annotations

import copy
import json
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import pytest

from bench.core import registry
from bench.core.errors import BenchError, MissingDataError, NonFiniteError
from bench.core.method import Method, PredictionBatch
from bench.core.schema import Sample
from tests.reliability.conftest import Snapshot, assert_success, assert_user_error

ENTRY = 3  # the entry every submission case corrupts
STEPS = 12  # the nuScenes challenge: 6 s at 2 Hz
EVAL_NUSCENES = ["eval", "--dataset", "nuscenes", "--split", "mini_val"]

Records = list[dict[str, Any]]
Corruption = Callable[[Records], "Records | str | bytes | None"]


@pytest.fixture(scope="module")
def submission(embedded_root: Path) -> tuple[Records, list[str]]:
    """The constant-velocity submission of the embedded mini_val split (records, built once,
    as tests/cli/test_cli.py's `write_submission` does) and the split's sample keys in order."""
    from baselines.constant_velocity import ConstantVelocity
    from bench.datasets import open_dataset

    adapter = open_dataset("nuscenes", None, "mini_val")
    samples = list(adapter)
    pred = ConstantVelocity(adapter.protocol).predict(samples)
    records = [
        {
            "instance": s.agent_id,
            "sample": s.frame_id,
            "prediction": pred.trajectories[i].tolist(),
            "probabilities": [1.0],
        }
        for i, s in enumerate(samples)
    ]
    assert len(records) > ENTRY + 1
    return records, [s.key for s in samples]


# --- corruptions of one entry (or of the whole file) -------------------------------------------

RAW = "@@raw@@"  # a string marker replaced by a literal JSON cannot express through json.dumps


def set_at(*where: Any, value: Any) -> Corruption:
    """Set records[ENTRY][where...] = value (a RAW-prefixed string becomes that raw literal)."""

    def corrupt(records: Records) -> Records | str:
        target: Any = records[ENTRY]
        for key in where[:-1]:
            target = target[key]
        target[where[-1]] = value
        if isinstance(value, str) and value.startswith(RAW):
            return json.dumps(records).replace(json.dumps(value), value[len(RAW) :])
        return records

    return corrupt


def two_modes(probabilities: list[Any]) -> Corruption:
    """Entry ENTRY gets its mode twice, with these probabilities."""

    def corrupt(records: Records) -> Records:
        rec = records[ENTRY]
        rec["prediction"] = [rec["prediction"][0], copy.deepcopy(rec["prediction"][0])]
        rec["probabilities"] = probabilities
        return records

    return corrupt


def modes(n: int) -> Corruption:
    def corrupt(records: Records) -> Records:
        rec = records[ENTRY]
        rec["prediction"] = [copy.deepcopy(rec["prediction"][0]) for _ in range(n)]
        rec["probabilities"] = [1.0 / n] * n
        return records

    return corrupt


def replace_entry(value: Any) -> Corruption:
    def corrupt(records: Records) -> Records:
        records[ENTRY] = value
        return records

    return corrupt


def drop_field(name: str) -> Corruption:
    def corrupt(records: Records) -> Records:
        del records[ENTRY][name]
        return records

    return corrupt


def duplicate(records: Records) -> Records:
    return [*records, copy.deepcopy(records[ENTRY])]


def drop_entry(records: Records) -> Records:
    return records[:ENTRY] + records[ENTRY + 1 :]


def not_utf8(records: Records) -> bytes:
    return json.dumps(records).replace(records[ENTRY]["instance"], "caf\u00e9", 1).encode("latin-1")


SUBMISSION_CASES = [
    # values that are not numbers, or numbers that are not coordinates
    pytest.param(
        set_at("prediction", 0, 4, 0, value=float("nan")),
        ["prediction entry 3 mode 0 step 4: x = NaN"],
        id="pred-nan-literal",
    ),
    pytest.param(
        set_at("prediction", 0, 11, 1, value=float("nan")),
        ["prediction entry 3 mode 0 step 11: y = NaN"],
        id="pred-nan-last-step-y",
    ),
    pytest.param(
        set_at("prediction", 0, 0, 0, value=float("inf")),
        ["prediction entry 3 mode 0 step 0: x = inf"],
        id="pred-infinity-literal",
    ),
    pytest.param(
        set_at("prediction", 0, 2, 1, value=float("-inf")),
        ["entry 3 mode 0 step 2: y = -inf"],
        id="pred-minus-infinity",
    ),
    pytest.param(
        set_at("prediction", 0, 4, 0, value=RAW + "1e400"),
        ["entry 3 mode 0 step 4: x = inf"],
        id="pred-overflowing-literal",
    ),
    pytest.param(
        set_at("prediction", 0, 4, 0, value=1e308), ["entry 3 mode 0 step 4: x = 1e+308", "beyond"], id="pred-1e308"
    ),
    pytest.param(
        set_at("prediction", 0, 4, 1, value=-2.5e6),
        ["entry 3 mode 0 step 4: y = -2.5e+06", "beyond"],
        id="pred-beyond-1e6-m",
    ),
    pytest.param(
        set_at("prediction", 0, 4, 0, value=10**30),
        ["entry 3 mode 0 step 4: x = 1e+30", "beyond"],
        id="pred-huge-integer",
    ),
    pytest.param(
        set_at("prediction", 0, 4, 0, value=RAW + "1" + "0" * 400),
        ["entry 3: prediction holds an integer too large for a float"],
        id="pred-integer-beyond-float",
    ),
    pytest.param(
        set_at("prediction", 0, 4, 0, value="1.0"),
        ["entry 3: prediction holds a string '1.0'", "mode 0 step 4"],
        id="pred-string-number",
    ),
    pytest.param(
        set_at("prediction", 0, 4, 0, value=True), ["entry 3: prediction holds a boolean true"], id="pred-boolean"
    ),
    pytest.param(set_at("prediction", 0, 4, 1, value=None), ["entry 3: prediction holds null", "(y)"], id="pred-null"),
    pytest.param(
        set_at("prediction", 0, 4, 0, value=[1.0]),
        ["entry 3: prediction holds a list of 1"],
        id="pred-nested-list-coordinate",
    ),
    # probabilities
    pytest.param(two_modes([1.5, -0.5]), ["probability -0.5 at entry 3, mode 1", ">= 0"], id="prob-negative"),
    pytest.param(set_at("probabilities", 0, value=float("nan")), ["probability NaN at entry 3, mode 0"], id="prob-nan"),
    pytest.param(set_at("probabilities", 0, value=float("inf")), ["probability inf at entry 3, mode 0"], id="prob-inf"),
    pytest.param(
        set_at("probabilities", 0, value="1.0"),
        ["entry 3: probabilities hold a string '1.0' at mode 0"],
        id="prob-string-number",
    ),
    pytest.param(
        set_at("probabilities", 0, value=True), ["entry 3: probabilities hold a boolean true"], id="prob-boolean"
    ),
    pytest.param(set_at("probabilities", value=[0.7]), ["entry 3: probabilities sum to 0.7, not 1"], id="prob-sum-0.7"),
    pytest.param(two_modes([0.6, 0.6]), ["entry 3: probabilities sum to 1.2, not 1"], id="prob-sum-1.2"),
    pytest.param(
        set_at("probabilities", value=[0.5, 0.5]),
        ["entry 3: 2 probabilities for 1 prediction modes"],
        id="prob-count-mismatch",
    ),
    pytest.param(
        set_at("probabilities", value=1.0), ["entry 3: expected probabilities [K]", "a number 1"], id="prob-not-a-list"
    ),
    # shapes
    pytest.param(
        set_at("prediction", 0, value=[[0.0, 0.0]] * 5),
        ["entry 3: expected prediction [K][12][2]", "mode 0 is a list of 5"],
        id="shape-5-steps",
    ),
    pytest.param(
        set_at("prediction", 0, 2, value=[0.0, 0.0, 0.0]),
        ["entry 3: expected prediction", "mode 0 step 2 is a list of 3"],
        id="shape-3-coordinates",
    ),
    pytest.param(
        set_at("prediction", value=[[0.0, 0.0]] * STEPS),
        ["entry 3: expected prediction", "mode 0 is a list of 2"],
        id="shape-missing-mode-axis",
    ),
    pytest.param(
        set_at("prediction", value=[]), ["entry 3: expected prediction", "got a list of 0"], id="shape-no-modes"
    ),
    pytest.param(
        set_at("prediction", value="[[0, 0]]"),
        ["entry 3: expected prediction", "got a string"],
        id="shape-prediction-string",
    ),
    pytest.param(modes(26), ["entry 3: 26 modes; 1 to 25 allowed"], id="shape-too-many-modes"),
    # entry types and keys
    pytest.param(
        set_at("instance", value=5), ["entry 3: instance must be a token string, got a number 5"], id="instance-number"
    ),
    pytest.param(
        set_at("instance", value=True),
        ["entry 3: instance must be a token string, got a boolean true"],
        id="instance-boolean",
    ),
    pytest.param(set_at("sample", value=None), ["entry 3: sample must be a token string, got null"], id="sample-null"),
    pytest.param(set_at("sample", value=""), ["entry 3: sample must be a token string"], id="sample-empty"),
    pytest.param(
        replace_entry([1, 2]), ["entry 3: expected an object with instance", "got a list of 2"], id="entry-a-list"
    ),
    pytest.param(drop_field("probabilities"), ["entry 3 lacks probabilities"], id="entry-lacks-probabilities"),
    pytest.param(duplicate, ["appears twice (first at entry 3)"], id="duplicate-entry"),
    pytest.param(set_at("instance", value="0" * 32), ["not in split mini_val", "0" * 32], id="unknown-instance"),
    pytest.param(drop_entry, ["1 instances of split mini_val have no prediction"], id="missing-instance"),
    # the file as a whole
    pytest.param(not_utf8, ["not UTF-8 text (byte 0xe9 at offset"], id="file-latin-1"),
    pytest.param(
        lambda r: json.dumps(r).encode("utf-16"), ["not UTF-8 text (byte 0xff at offset 0)"], id="file-utf-16"
    ),
    pytest.param(lambda r: b"", ["the file is empty"], id="file-empty"),
    pytest.param(lambda r: " \n\t\n", ["the file is empty"], id="file-whitespace"),
    pytest.param(
        lambda r: json.dumps({"predictions": r}),
        ["expected a JSON list of predictions, got a JSON object"],
        id="file-json-object",
    ),
    pytest.param(lambda r: '"sub.json"', ["expected a JSON list of predictions, got a string"], id="file-json-string"),
    pytest.param(
        lambda r: json.dumps(r)[: len(json.dumps(r)) // 2], ["malformed JSON at line 1 column"], id="file-truncated"
    ),
    pytest.param(lambda r: "[" * 100_000, ["malformed JSON"], id="file-absurd-nesting"),
    pytest.param(lambda r: [], ["have no prediction"], id="file-empty-list"),
]


@pytest.mark.parametrize(("corrupt", "needles"), SUBMISSION_CASES)
def test_bad_submission(corrupt: Corruption, needles: Sequence[str], submission, cli, tmp_path: Path) -> None:
    records, _ = submission
    folder = tmp_path / "submission"
    folder.mkdir()
    path = folder / "sub.json"
    content = corrupt(copy.deepcopy(records))
    if isinstance(content, bytes):
        path.write_bytes(content)
    else:
        path.write_text(content if isinstance(content, str) else json.dumps(content))
    snap = Snapshot(folder)
    assert_user_error(cli([*EVAL_NUSCENES, "--submission", path]), str(path), *needles)
    snap.assert_unchanged()


@pytest.mark.parametrize("kind", ["folder", "absent"])
def test_submission_that_is_not_a_file(kind: str, submission, cli, tmp_path: Path) -> None:
    path = tmp_path / "sub.json"
    if kind == "folder":
        path.mkdir()
        (path / "inside.json").write_text("[]")
    snap = Snapshot(tmp_path)
    assert_user_error(
        cli([*EVAL_NUSCENES, "--submission", path]), str(path), "is a folder" if kind == "folder" else "does not exist"
    )
    snap.assert_unchanged()


def test_valid_submission_still_scores(submission, cli, tmp_path: Path) -> None:
    """The control: the uncorrupted submission scores, with finite strict JSON."""
    path = tmp_path / "sub.json"
    path.write_text(json.dumps(submission[0]))
    result = cli([*EVAL_NUSCENES, "--submission", path, "--json"])
    assert_success(result)
    metrics = json.loads(result.out)
    assert metrics["samples"] == len(submission[0]) and 0.0 <= metrics["MissRate_5_2"] <= 1.0


# --- a method whose output is not a prediction -------------------------------------------------


class CorruptMethod(Method):
    """Constant velocity with two modes, except that sample `TARGET` of each batch gets the
    corruption `KIND` (set by the test that registers it)."""

    name = "corrupt_for_test"
    TARGET: ClassVar[int] = ENTRY
    KIND: ClassVar[str] = "nan"

    def predict(self, samples: Sequence[Sample]) -> PredictionBatch:
        from baselines.constant_velocity import ConstantVelocity

        base = ConstantVelocity(self.protocol).predict(samples)
        traj = np.concatenate([base.trajectories, base.trajectories + 1.0], axis=1)
        probs = np.tile([0.6, 0.4], (len(samples), 1))
        b = self.TARGET
        corruptions: dict[str, Callable[[], None]] = {
            "nan": lambda: traj.__setitem__((b, 0, 4, 0), np.nan),
            "nan-second-mode": lambda: traj.__setitem__((b, 1, 11, 1), np.nan),
            "inf": lambda: traj.__setitem__((b, 0, 0, 1), -np.inf),
            "huge": lambda: traj.__setitem__((b, 1, 3, 0), 1e308),
            "prob-nan": lambda: probs.__setitem__((b, 1), np.nan),
            "prob-inf": lambda: probs.__setitem__((b, 0), np.inf),
        }
        if self.KIND == "no-modes":
            return PredictionBatch(traj[:, :0], probs[:, :0])
        if self.KIND == "short":
            return PredictionBatch(traj[:, :, :5], probs)
        corruptions[self.KIND]()
        return PredictionBatch(traj, probs)


METHOD_CASES = [
    pytest.param("nan", ["mode 0 step 4: x = NaN"], id="method-nan"),
    pytest.param("nan-second-mode", ["mode 1 step 11: y = NaN"], id="method-nan-in-a-lesser-mode"),
    pytest.param("inf", ["mode 0 step 0: y = -inf"], id="method-minus-inf"),
    pytest.param("huge", ["mode 1 step 3: x = 1e+308", "beyond"], id="method-1e308"),
    pytest.param("prob-nan", ["probability NaN at mode 1"], id="method-prob-nan"),
    pytest.param("prob-inf", ["probability inf at mode 0"], id="method-prob-inf"),
]


@pytest.fixture
def corrupt_method(monkeypatch: pytest.MonkeyPatch) -> Callable[[str], str]:
    """Register `CorruptMethod` with a given corruption for this test only; returns its name."""

    def register(kind: str) -> str:
        monkeypatch.setitem(registry.METHODS, CorruptMethod.name, f"{__name__}:CorruptMethod")
        monkeypatch.setattr(CorruptMethod, "KIND", kind)
        return CorruptMethod.name

    return register


@pytest.mark.parametrize(("kind", "needles"), METHOD_CASES)
def test_method_returning_non_finite(kind, needles, corrupt_method, submission, cli, tmp_path, monkeypatch) -> None:
    """The line names the method and the sample; nothing is written anywhere."""
    keys = submission[1]
    name = corrupt_method(kind)
    monkeypatch.chdir(tmp_path)
    snap = Snapshot(tmp_path)
    assert_user_error(
        cli([*EVAL_NUSCENES, "--method", name]),
        f"method {name!r}",
        f"sample {keys[ENTRY]}",
        "refusing to score it",
        *needles,
    )
    snap.assert_unchanged()


@pytest.mark.parametrize("kind", ["no-modes", "short"])
def test_method_returning_the_wrong_shape(kind, corrupt_method, submission, cli, tmp_path, monkeypatch) -> None:
    n = len(submission[1])
    name = corrupt_method(kind)
    monkeypatch.chdir(tmp_path)
    snap = Snapshot(tmp_path)
    assert_user_error(
        cli([*EVAL_NUSCENES, "--method", name]), f"method {name!r}", f"expected [{n}, K >= 1, 12, 2] and [{n}, K]"
    )
    snap.assert_unchanged()


def test_method_nan_without_dac(corrupt_method, cli, embedded_root, tmp_path, monkeypatch) -> None:
    """Argoverse 1 with DAC off: the check does not depend on the map path."""
    name = corrupt_method("nan")
    monkeypatch.chdir(tmp_path)
    assert_user_error(
        cli(["eval", "--dataset", "argoverse1", "--method", name, "--dac", "off"]),
        "[argoverse1]",
        f"method {name!r}",
        "x = NaN",
    )


# --- the Python metric API ---------------------------------------------------------------------


def case(b: int = 4, k: int = 3, t: int = 6) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(0)
    gt = np.cumsum(rng.normal(size=(b, t, 2)), axis=1)
    pred = gt[:, None] + rng.normal(size=(b, k, t, 2))
    return pred, rng.dirichlet(np.ones(k), size=b), gt


def displacement(pred, probs, gt, **kw) -> dict[str, Any]:
    from bench.core.metrics import displacement_metrics

    return displacement_metrics(pred, probs, gt, ks=(1, 2), **kw)


def _with(array: np.ndarray, index: tuple[int, ...], value: float) -> np.ndarray:
    out = array.copy()
    out[index] = value
    return out


API_CASES = [
    pytest.param(
        lambda p, q, g: displacement(_with(p, (2, 1, 3, 0), np.nan), q, g),
        "trajectories holds NaN at index [2, 1, 3, 0]",
        id="api-trajectories-nan",
    ),
    pytest.param(
        lambda p, q, g: displacement(_with(p, (0, 0, 0, 1), np.inf), q, g),
        "trajectories holds inf",
        id="api-trajectories-inf",
    ),
    pytest.param(
        lambda p, q, g: displacement(_with(p, (1, 2, 5, 0), 1e308), q, g),
        "trajectories holds 1e+308",
        id="api-trajectories-1e308",
    ),
    pytest.param(
        lambda p, q, g: displacement(p, q, _with(g, (3, 5, 1), np.nan)),
        "ground_truth holds NaN at index [3, 5, 1]",
        id="api-ground-truth-nan",
    ),
    pytest.param(
        lambda p, q, g: displacement(p, _with(q, (1, 2), np.nan), g),
        "probabilities holds NaN at index [1, 2]",
        id="api-probabilities-nan",
    ),
    pytest.param(
        lambda p, q, g: _mode_errors(_with(p, (0, 1, 2, 0), -np.inf), g),
        "trajectories holds -inf",
        id="api-mode-errors-inf",
    ),
    pytest.param(
        lambda p, q, g: _dac(_with(q, (0, 0), np.nan)), "probabilities holds NaN", id="api-dac-probabilities-nan"
    ),
    pytest.param(
        lambda p, q, g: _dac_by_rank(_with(q, (2, 1), np.inf)), "probabilities holds inf", id="api-dac-by-rank-inf"
    ),
    pytest.param(
        lambda p, q, g: _offroad(_with(p, (1, 0, 2, 1), np.nan)), "trajectories holds NaN", id="api-offroad-nan"
    ),
]


def _mode_errors(pred, gt):
    from bench.core.metrics import mode_errors

    return mode_errors(pred, gt)


def _dac(probs):
    from bench.core.metrics import per_sample_dac

    return per_sample_dac(np.zeros(probs.shape, bool), probs, 2)


def _dac_by_rank(probs):
    from bench.core.metrics import dac_by_rank

    return dac_by_rank(np.zeros(probs.shape, bool), probs, probs.shape[1])


def _offroad(pred):
    from bench.core.drivable import DrivableRaster, offroad_modes

    return offroad_modes(pred, DrivableRaster(np.ones((10, 10), np.uint8), np.eye(3)))


@pytest.mark.parametrize(("call", "needle"), API_CASES)
def test_metric_api_refuses_non_finite(call, needle) -> None:
    pred, probs, gt = case()
    with pytest.raises(NonFiniteError, match=r"refusing to score it") as info:
        call(pred, probs, gt)
    assert needle in str(info.value)
    assert isinstance(info.value, BenchError)  # the CLI turns it into exit 2


def test_unobserved_ground_truth_may_hold_anything() -> None:
    """A NaN at a frame `gt_valid` marks unobserved is never read: same score as a zero there."""
    pred, probs, gt = case()
    valid = np.ones(gt.shape[:2], bool)
    valid[1, 2:4] = False
    with_nan = displacement(pred, probs, _with(gt, (1, 2, 0), np.nan), gt_valid=valid)
    with_zero = displacement(pred, probs, _with(gt, (1, 2, 0), 0.0), gt_valid=valid)
    assert with_nan == with_zero and all(np.isfinite(v) for v in with_nan.values())


def test_padded_modes_may_hold_anything() -> None:
    """Modes that `mode_valid` marks absent (a batch padded to a common K) are never read."""
    pred, probs, gt = case()
    valid = np.ones(probs.shape, bool)
    valid[0, 2] = False
    a = displacement(_with(pred, (0, 2, 1, 0), np.nan), _with(probs, (0, 2), np.nan), gt, mode_valid=valid)
    b = displacement(pred, probs, gt, mode_valid=valid)
    assert a == b


def test_a_sample_without_a_score_is_refused() -> None:
    """No observed ground-truth frame, or no valid mode: there is nothing to score."""
    from bench.core.errors import DataFormatError

    pred, probs, gt = case()
    valid = np.ones(gt.shape[:2], bool)
    valid[2] = False
    with pytest.raises(DataFormatError, match="sample 2 has no observed frame"):
        displacement(pred, probs, gt, gt_valid=valid)
    modes_valid = np.ones(probs.shape, bool)
    modes_valid[1] = False
    with pytest.raises(ValueError, match="sample 1 has no valid mode"):
        displacement(pred, probs, gt, mode_valid=modes_valid)


def test_an_empty_batch_has_no_mean() -> None:
    from bench.core.metrics import drivable_area_compliance

    pred, probs, gt = case()
    with pytest.raises(MissingDataError, match="no samples"):
        displacement(pred[:0], probs[:0], gt[:0])
    with pytest.raises(MissingDataError, match="no samples"):
        drivable_area_compliance(np.zeros((0, 3), bool), probs[:0], 1)


def test_dac_by_rank_leaves_out_ranks_without_modes() -> None:
    """A rank no sample has is left out, never NaN; ranks count only the samples that have them."""
    from bench.core.metrics import dac_by_rank

    offroad = np.array([[False, True, True], [True, False, False]])
    probs = np.array([[0.5, 0.3, 0.2], [0.6, 0.3, 0.1]])
    valid = np.array([[True, True, False], [True, False, False]])
    by_rank = dac_by_rank(offroad, probs, 5, valid)
    np.testing.assert_allclose(by_rank, [0.5, 0.0])  # rank 2: sample 0 only; rank 3: nobody
    np.testing.assert_allclose(dac_by_rank(offroad, probs, 5), [0.5, 0.5, 0.5])  # K = 3 ranks exist
    assert dac_by_rank(offroad[:0], probs[:0], 3).shape == (0,)
    assert json.loads(json.dumps(dac_by_rank(offroad, probs, 5, valid).tolist(), allow_nan=False)) == [0.5, 0.0]


def test_harness_ground_truth_names_the_sample() -> None:
    """The harness's one ground-truth check names the sample and the frame, and lets an
    unobserved NaN frame pass."""
    from bench.evaluation.harness import ground_truth
    from tests.factories import make_sample

    class Adapter:
        name = "test"

    fut = np.ones((3, 2))
    fut[1, 1] = np.nan
    bad = make_sample(agent_id="b", future_xy=fut)
    hidden = make_sample(agent_id="h", future_xy=fut, future_valid=[True, False, True])
    with pytest.raises(NonFiniteError, match=r"sample b_f, future step 1: y = NaN in the ground truth"):
        ground_truth(Adapter(), [hidden, bad])
    gt, valid = ground_truth(Adapter(), [hidden])
    assert not valid[0, 1] and np.isnan(gt[0, 1, 1])
