"""Argoverse 2 challenge parquet submissions (`eval --submission FILE --dataset argoverse2`,
`eval --write-submission`): the round trip on the embedded split and on the real AV2 scenario,
multi-mode files against the scorer fed the same arrays, and every defect as one line naming
the file (the reliability catalogue's guarantees, as for the nuScenes JSON in
tests/reliability/test_catalogue_metrics.py)."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest
from numpy.testing import assert_allclose

from adapters.argoverse2_submission import read_av2_submission, write_av2_submission
from bench.core.errors import SubmissionError
from bench.core.method import PredictionBatch
from bench.core.scoring import Scorer
from bench.datasets import open_dataset
from bench.evaluation.av2_parquet import Av2SubmissionWriter
from bench.evaluation.harness import evaluate_method, ground_truth
from bench.evaluation.submissions import evaluate_submission
from tests.reliability.conftest import Result, Snapshot, assert_success, assert_user_error, run_cli

EVAL_AV2 = ["eval", "--dataset", "argoverse2"]
Frame = pd.DataFrame


@pytest.fixture
def cli(capsys: pytest.CaptureFixture[str]) -> Callable[[list[Any]], Result]:
    return lambda argv: run_cli(list(argv), capsys)


@pytest.fixture(scope="module")
def adapter(embedded_root: Path) -> Any:
    return open_dataset("argoverse2")


@pytest.fixture(scope="module")
def cv_parquet(adapter: Any, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Any]:
    """Constant velocity's submission of the embedded val split, and its own av2-flavour result."""
    path = tmp_path_factory.mktemp("cv") / "cv.parquet"
    writer = Av2SubmissionWriter(adapter, path)
    result = evaluate_method(adapter, "cv", flavour="av2", ks=(1, 6), on_batch=writer)
    writer.write()
    return path, result


def _same_metrics(a: Any, b: Any) -> None:
    assert a.samples == b.samples
    assert set(a.metrics) == set(b.metrics)
    for key, value in a.metrics.items():
        assert_allclose(b.metrics[key], value, rtol=0, atol=1e-12, err_msg=key)


def test_round_trip_cv_embedded(adapter, cv_parquet):
    path, direct = cv_parquet
    scored = evaluate_submission(adapter, path)  # defaults: av2 flavour, k = 1, 6
    assert scored.flavour == "av2" and scored.method == "submission:cv.parquet"
    assert {"minADE_6", "brier-minFDE_6", "MissRate_1_2", "DAC_6"} <= set(scored.metrics)
    _same_metrics(direct, scored)
    assert scored.details["other_tracks_ignored"] == 0


def test_cli_writes_and_scores(cv_parquet, cli, tmp_path):
    out = tmp_path / "sub" / "cv.parquet"
    made = cli([*EVAL_AV2, "--method", "cv", "--flavour", "av2", "--write-submission", out, "--json"])
    assert_success(made)
    ours, theirs = read_av2_submission(out)[0], read_av2_submission(cv_parquet[0])[0]
    assert ours.keys() == theirs.keys()
    for sid, tracks in ours.items():
        (tid, f), (tid2, g) = *tracks.items(), *theirs[sid].items()
        assert tid == tid2 and np.array_equal(f.trajectories, g.trajectories)
        assert np.array_equal(f.probabilities, g.probabilities)
    assert [p.name for p in out.parent.iterdir()] == ["cv.parquet"]  # no temporary left behind
    scored = cli([*EVAL_AV2, "--submission", out, "--json"])
    assert_success(scored)
    metrics = json.loads(scored.out)
    assert metrics["flavour"] == "av2" and metrics["samples"] == 75
    assert_allclose(metrics["brier-minFDE_6"], cv_parquet[1].metrics["brier-minFDE_6"], rtol=0, atol=1e-12)
    text = cli([*EVAL_AV2, "--submission", out])
    assert_success(text)
    assert "k=6" in text.out and "brier-minFDE" in text.out


def _six_modes(adapter: Any, seed: int, extra: int = 0) -> tuple[list[Any], np.ndarray, np.ndarray]:
    """The split's samples with 6 + `extra` noisy modes around the truth, Dirichlet probabilities
    (on a coarse grid for some samples: ties)."""
    rng = np.random.default_rng(seed)
    samples = list(adapter)
    gt = np.stack([s.future_xy for s in samples])
    k = 6 + extra
    traj = gt[:, None] + np.cumsum(rng.normal(scale=0.4, size=(len(samples), k, gt.shape[1], 2)), axis=2)
    probs = rng.dirichlet(np.ones(k), size=len(samples))
    probs[::3] = np.full(k, 1.0 / k)
    return samples, traj, probs


def _scored_directly(adapter: Any, samples: list[Any], traj: np.ndarray, probs: np.ndarray, ks=(1, 6)) -> Any:
    scorer = Scorer(flavour="av2", ks=ks, dac="off")
    gt, gt_valid = ground_truth(adapter, samples)
    scorer.add(traj, probs, gt, gt_valid=gt_valid)
    return scorer.result(dataset="argoverse2", split="val", method="direct")


@pytest.mark.parametrize("seed", [0, 1])
def test_six_mode_file_scores_as_its_arrays(adapter, tmp_path, seed):
    samples, traj, probs = _six_modes(adapter, seed)
    path = tmp_path / "six.parquet"
    write_av2_submission(path, {s.scene_id: (s.agent_id, traj[i], probs[i]) for i, s in enumerate(samples)})
    scored = evaluate_submission(adapter, path, ks=(1, 2, 6), dac="off")
    # The file scores exactly as the arrays av2's reader returns, matched by (scenario, track).
    loaded, _ = read_av2_submission(path)
    forecasts = [loaded[s.scene_id][s.agent_id] for s in samples]
    as_loaded = np.stack([f.trajectories for f in forecasts]), np.stack([f.probabilities for f in forecasts])
    _same_metrics(_scored_directly(adapter, samples, *as_loaded, ks=(1, 2, 6)), scored)
    # And as the arrays written: at k = 6 whatever the order; at k = 1, 2 where no two
    # probabilities tie (av2's reader sorts ties in an order of its own).
    direct = _scored_directly(adapter, samples, traj, probs, ks=(6,))
    for key in ("minADE_6", "minFDE_6", "MissRate_6_2", "brier-minFDE_6"):
        assert_allclose(scored.metrics[key], direct.metrics[key], rtol=0, atol=1e-12, err_msg=key)
    untied = [i for i in range(len(samples)) if i % 3]
    sub = [samples[i] for i in untied]
    _same_metrics(
        _scored_directly(adapter, sub, traj[untied], probs[untied], ks=(1, 2)),
        _scored_directly(adapter, sub, as_loaded[0][untied], as_loaded[1][untied], ks=(1, 2)),
    )


def test_writer_keeps_the_six_most_probable_modes(adapter, tmp_path):
    samples, traj, probs = _six_modes(adapter, 3, extra=4)  # 10 modes
    probs = np.random.default_rng(3).dirichlet(np.ones(10), size=len(samples))  # no ties
    path = tmp_path / "ten.parquet"
    writer = Av2SubmissionWriter(adapter, path)
    writer(samples, PredictionBatch(traj, probs))
    writer.write()
    scored = evaluate_submission(adapter, path, dac="off")
    direct = _scored_directly(adapter, samples, traj, probs)
    _same_metrics(direct, scored)
    loaded, _ = read_av2_submission(path)
    assert {len(t.probabilities) for tracks in loaded.values() for t in tracks.values()} == {6}


@pytest.mark.realdata
def test_real_av2_scenario_round_trip(shared_sample, tmp_path):
    root = shared_sample("av2", "motion_forecasting")
    real = open_dataset("argoverse2", root)
    path = tmp_path / "real.parquet"
    writer = Av2SubmissionWriter(real, path)
    direct = evaluate_method(real, "cv", flavour="av2", ks=(1, 6), on_batch=writer)
    writer.write()
    scored = evaluate_submission(real, path)
    _same_metrics(direct, scored)
    assert scored.samples == 1 and scored.metrics["minFDE_6"] > 0


@pytest.mark.realdata
def test_sensor_log_split_is_refused(shared_sample, cv_parquet, cli):
    logs = shared_sample("av2", "sensor_logs")
    result = cli([*EVAL_AV2, "--dataroot", logs, "--split", "sample", "--submission", cv_parquet[0]])
    assert_user_error(result, str(cv_parquet[0]), "scores Argoverse 2 motion-forecasting scenarios")


# --- defects: each one line naming the file, the submission's folder untouched ------------------


def _frame(cv_parquet: tuple[Path, Any]) -> Frame:
    return pd.read_parquet(cv_parquet[0])


def _write(frame: Frame, path: Path) -> None:
    """`frame` as parquet, NaN kept as NaN (pandas' own writer would turn a NaN in a list into null)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    columns = {c: pa.array([_plain(v) for v in frame[c]], from_pandas=False) for c in frame.columns}
    pq.write_table(pa.table(columns) if columns else pa.table({}), path)


def _plain(value: Any) -> Any:
    return value.tolist() if isinstance(value, np.ndarray) else value


def _set_row(column: str, value: Any, row: int = 3) -> Callable[[Frame], Frame]:
    def corrupt(df: Frame) -> Frame:
        df.at[row, column] = value
        return df

    return corrupt


def _set_point(column: str, step: int, value: float, row: int = 3) -> Callable[[Frame], Frame]:
    def corrupt(df: Frame) -> Frame:
        points = np.array(df.at[row, column], dtype=np.float64)
        points[step] = value
        df.at[row, column] = points
        return df

    return corrupt


def _short(df: Frame) -> Frame:
    for column in ("predicted_trajectory_x", "predicted_trajectory_y"):
        df[column] = [np.asarray(v)[:59] for v in df[column]]
    return df


def _seven_modes(df: Frame) -> Frame:
    rows = pd.concat([df.iloc[[3]]] * 7, ignore_index=True).assign(probability=1 / 7)
    return pd.concat([df.drop(index=3), rows], ignore_index=True)


def _sum_to(total: float) -> Callable[[Frame], Frame]:
    def corrupt(df: Frame) -> Frame:
        two = pd.concat([df.iloc[[3]]] * 2, ignore_index=True).assign(probability=[0.5, total - 0.5])
        return pd.concat([df.drop(index=3), two], ignore_index=True)

    return corrupt


def _unknown_scenario(df: Frame) -> Frame:
    return pd.concat([df, df.iloc[[3]].assign(scenario_id="00000000-0000-0000-0000-00000000dead")], ignore_index=True)


def _other_track(rows: int, probabilities: list[float]) -> Callable[[Frame], Frame]:
    """Scenario of row 3 gains a track 999 of `rows` modes (row 3's focal mode, repeated)."""

    def corrupt(df: Frame) -> Frame:
        other = pd.concat([df.iloc[[3]]] * rows, ignore_index=True).assign(track_id="999", probability=probabilities)
        return pd.concat([df, other], ignore_index=True)

    return corrupt


def _disagreeing_tracks(df: Frame) -> Frame:
    """Row 3's scenario: its focal track in two worlds of 0.5, a track 999 in worlds of 0.3, 0.7."""
    worlds = pd.concat([df.iloc[[3]]] * 2, ignore_index=True)
    other = worlds.assign(track_id="999", probability=[0.3, 0.7])
    return pd.concat([df.drop(index=3), worlds.assign(probability=0.5), other], ignore_index=True)


def _other_focal(df: Frame) -> Frame:
    df.at[3, "track_id"] = "not-the-focal"
    return df


FRAME_CASES = [
    pytest.param(lambda df: df.drop(columns=["probability"]), ["lacks column probability"], id="no-probability"),
    pytest.param(lambda df: df.assign(scenario_id=range(len(df))), ["column scenario_id holds int64"], id="int-ids"),
    pytest.param(lambda df: df.assign(probability="1.0"), ["column probability holds", "not numbers"], id="text-prob"),
    pytest.param(lambda df: df.iloc[:0], ["holds no predictions"], id="no-rows"),
    pytest.param(
        lambda df: _set_row("probability", None)(df.astype({"probability": object})),
        ["row 3: probability is null"],
        id="null-probability",
    ),
    pytest.param(_set_row("probability", np.nan), ["row 3", "probability NaN"], id="nan-probability"),
    pytest.param(lambda df: _set_row("track_id", None)(df), ["row 3: track_id is null"], id="null-track"),
    pytest.param(_short, ["row 0 (scenario", "has 59 points; expected 60"], id="59-points"),
    pytest.param(_set_point("predicted_trajectory_y", 17, np.nan), ["row 3", "step 17 y = NaN"], id="nan"),
    pytest.param(_set_point("predicted_trajectory_x", 0, np.inf), ["step 0 x = inf"], id="inf"),
    pytest.param(_set_point("predicted_trajectory_x", 59, 1e7), ["step 59 x = 1e+07 (beyond"], id="1e7"),
    pytest.param(
        _set_row("probability", -0.1), ["row 3", "probability -0.1; probabilities must be in [0, 1]"], id="neg"
    ),
    pytest.param(_set_row("probability", 1.5), ["probability 1.5"], id="above-one"),
    pytest.param(_seven_modes, ["has 7 predicted modes; the AV2 challenge takes 1 to 6"], id="7-modes"),
    pytest.param(_set_row("probability", 0.9), ["av2's validation refused it", "must sum to 1", "0.9"], id="sum-0.9"),
    pytest.param(_sum_to(1 + 5e-5), ["av2's validation refused it", "must sum to 1"], id="sum-beyond-tolerance"),
    pytest.param(lambda df: df.drop(index=3), ["1 scenarios of split val have no prediction"], id="missing-scenario"),
    pytest.param(_other_focal, ["has no prediction for its focal track", "not-the-focal"], id="missing-focal"),
    pytest.param(_other_track(2, [0.5, 0.5]), ["its tracks have between 1 and 2 modes"], id="uneven-tracks"),
    pytest.param(_disagreeing_tracks, ["its tracks give different world probabilities"], id="tracks-disagree"),
    pytest.param(_unknown_scenario, ["1 scenarios are not in split val", "dead"], id="unknown-scenario"),
]


@pytest.mark.parametrize(("corrupt", "needles"), FRAME_CASES)
def test_bad_parquet(corrupt, needles, cv_parquet, cli, tmp_path):
    folder = tmp_path / "submission"
    folder.mkdir()
    path = folder / "sub.parquet"
    _write(corrupt(_frame(cv_parquet)), path)
    snap = Snapshot(folder)
    assert_user_error(cli([*EVAL_AV2, "--submission", path]), str(path), *needles)
    snap.assert_unchanged()


def test_other_tracks_of_a_scenario_are_ignored(adapter, cv_parquet, tmp_path):
    """A multi-world file also predicts scored tracks: only the focal track is scored."""
    path = tmp_path / "multi.parquet"
    _write(_other_track(1, [1.0])(_frame(cv_parquet)), path)
    scored = evaluate_submission(adapter, path)
    _same_metrics(cv_parquet[1], scored)
    assert scored.details["other_tracks_ignored"] == 1


def test_probabilities_within_av2_tolerance_are_accepted(adapter, cv_parquet, tmp_path):
    path = tmp_path / "close.parquet"
    _write(_sum_to(1 + 5e-6)(_frame(cv_parquet)), path)  # numpy.isclose: |sum - 1| <= 1e-8 + 1e-5
    assert evaluate_submission(adapter, path).samples == 75


BYTE_CASES = [
    pytest.param(lambda data: b"", ["the file is empty"], id="empty"),
    pytest.param(lambda data: b'[{"instance": "x"}]', ["not a parquet file"], id="json"),
    pytest.param(lambda data: data[: len(data) // 2], ["not a parquet file"], id="truncated"),
    pytest.param(lambda data: data[: len(data) // 2] + data[-8:], ["unreadable parquet"], id="broken-footer"),
]


@pytest.mark.parametrize(("make", "needles"), BYTE_CASES)
def test_not_a_parquet(make, needles, cv_parquet, cli, tmp_path):
    path = tmp_path / "sub.parquet"
    path.write_bytes(make(cv_parquet[0].read_bytes()))
    snap = Snapshot(tmp_path)
    assert_user_error(cli([*EVAL_AV2, "--submission", path]), str(path), *needles)
    snap.assert_unchanged()


def test_folder_of_parquets(adapter, cv_parquet, cli, tmp_path):
    df = _frame(cv_parquet)
    folder = tmp_path / "parts"
    folder.mkdir()
    _write(df.iloc[:40], folder / "a.parquet")
    _write(df.iloc[40:], folder / "b.parquet")
    _same_metrics(cv_parquet[1], evaluate_submission(adapter, folder))
    _write(df.iloc[[5]], folder / "c.parquet")  # scenario of row 5 again
    assert_user_error(cli([*EVAL_AV2, "--submission", folder]), "c.parquet", "appears in a.parquet too")
    empty = tmp_path / "empty"
    empty.mkdir()
    assert_user_error(cli([*EVAL_AV2, "--submission", empty]), str(empty), "holds no .parquet file")


def test_absent_submission(cli, tmp_path, embedded_root):
    path = tmp_path / "nothing.parquet"
    assert_user_error(cli([*EVAL_AV2, "--submission", path]), str(path), "does not exist")


@pytest.mark.parametrize(
    ("extra", "needles"),
    [
        (["--submission", "x.parquet"], ["writes a method's predictions: give --method"]),
        (["--method", "cv", "--dataset", "nuscenes"], ["use --dataset argoverse2"]),
        (["--method", "cv"], ["needs a .parquet file name"]),
    ],
)
def test_write_submission_options(extra, needles, cli, tmp_path, embedded_root):
    out = tmp_path / ("out.parquet" if "--submission" in extra or "nuscenes" in extra else "out.csv")
    argv = ["eval", *([] if "nuscenes" in extra else ["--dataset", "argoverse2"]), *extra]
    result = cli([*argv, "--write-submission", out])
    assert_user_error(result, *needles)
    assert not out.exists()


def test_write_refused_by_av2_writes_nothing(tmp_path):
    path = tmp_path / "bad.parquet"
    traj = np.zeros((2, 60, 2))
    with pytest.raises(SubmissionError, match="av2's validation refused the forecasts"):
        write_av2_submission(path, {"s": ("t", traj, np.array([0.5, 0.4]))})
    assert list(tmp_path.iterdir()) == []


def test_other_dataset_refuses_submission(cli, tmp_path, embedded_root):
    result = cli(["eval", "--dataset", "argoverse1", "--submission", tmp_path / "x.parquet"])
    assert_user_error(result, "--dataset argoverse2")
