"""Argoverse 2 challenge parquet submissions against a split of the `argoverse2` adapter:
scored through the one `Scorer` (`evaluate_av2_submission`, which `submissions.evaluate_submission`
calls for an Argoverse 2 split), and written from a method's predictions (`Av2SubmissionWriter`,
`eval --write-submission`).

A sample of an Argoverse 2 scenario split is the scenario's focal track: it is matched to the
submission by (scenario id = the sample's `scene_id`, track id = its `agent_id`). Every
scenario of the split needs a prediction for its focal track; a scenario the split does not
have is an error; other tracks of a known scenario (a multi-world submission's scored tracks)
are not scored, and their count is reported as `other_tracks_ignored`. The file is read and
checked by `adapters.argoverse2_submission` (av2's reader and validation, and ours).

Defaults follow the AV2 leaderboard: the `av2` flavour (minADE of the min-FDE mode,
brier-minFDE) at k = 1 and 6.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Final

import numpy as np

from adapters.argoverse2_submission import (
    AV2_CHALLENGE_MODES,
    AV2_FUTURE_STEPS,
    is_suite_submission,
    read_av2_submission,
    write_av2_submission,
)
from bench.core.adapter import Adapter
from bench.core.errors import OutputError, SubmissionError
from bench.core.method import PredictionBatch
from bench.core.protocols import ARGOVERSE2
from bench.core.schema import Sample
from bench.core.scoring import DacMode, EvalResult, Scorer
from bench.core.typing import NDArrayBool, NDArrayFloat
from bench.evaluation.harness import BATCH_SIZE, batched, progress_bar, provenance, score_submitted_batch

AV2_FLAVOUR: Final = "av2"
AV2_KS: Final = (1, 6)  # the leaderboard's K = 1 and K = 6
DATASET: Final = "argoverse2"


def is_av2_scenario_split(adapter: Adapter) -> bool:
    """Whether `adapter` is an Argoverse 2 motion-forecasting split (one focal-track sample per
    scenario, 60 future steps), the only kind an AV2 challenge submission can be matched to."""
    return adapter.submission_format == "av2-parquet" and adapter.protocol.name == ARGOVERSE2.name


def _require_scenario_split(adapter: Adapter, path: Path) -> None:
    if not is_av2_scenario_split(adapter):
        raise SubmissionError(
            f"an AV2 challenge submission scores Argoverse 2 motion-forecasting scenarios; split {adapter.split} "
            f"of {adapter.dataroot} is protocol {adapter.protocol.name}",
            dataset=adapter.name,
            path=path,
        )


def evaluate_av2_submission(
    adapter: Adapter,
    path: Path,
    *,
    flavour: str = AV2_FLAVOUR,
    ks: Sequence[int] = AV2_KS,
    progress: bool = False,
    dac: DacMode = "auto",
    workers: int = 1,
) -> EvalResult:
    """Score an AV2 challenge parquet (a file, or a folder of them) against the ground truth of
    `adapter`'s Argoverse 2 scenario split (read by `workers` processes), through
    `bench.core.scoring.Scorer`.

    Raises:
        SubmissionError: the file is defective (see `adapters.argoverse2_submission`), a
            scenario of the split or its focal track has no prediction, the submission holds a
            scenario the split does not, or the split is not Argoverse 2 scenarios.
    """
    start = time.perf_counter()
    path = Path(path)
    _require_scenario_split(adapter, path)
    forecasts, source = read_av2_submission(path)
    wanted = set(adapter.scene_ids())
    unknown = sorted(set(forecasts) - wanted)
    if unknown:
        raise SubmissionError(
            f"{len(unknown)} scenarios are not in split {adapter.split} (first: {unknown[0]}, in {source[unknown[0]].name})",
            dataset=adapter.name,
            path=path,
        )
    missing = sorted(wanted - set(forecasts))
    if missing:
        raise SubmissionError(
            f"{len(missing)} scenarios of split {adapter.split} have no prediction (first: {missing[0]})",
            dataset=adapter.name,
            path=path,
        )
    scorer = Scorer(flavour=flavour, ks=ks, dac=dac, drivable=adapter)
    others = sum(len(tracks) for tracks in forecasts.values()) - len(forecasts)
    for batch in progress_bar(batched(adapter.samples(workers), BATCH_SIZE), None, "submission", progress):
        traj, probs, valid = _batch_forecasts(batch, forecasts, source, path)
        score_submitted_batch(scorer, adapter, batch, traj, probs, valid, [f"{s.scene_id}/{s.agent_id}" for s in batch])
    details = {**provenance(adapter, 0, start), "other_tracks_ignored": others}
    return scorer.result(dataset=adapter.name, split=adapter.split, method=f"submission:{path.name}", details=details)


def _batch_forecasts(
    batch: Sequence[Sample], forecasts: dict[str, Any], source: dict[str, Path], path: Path
) -> tuple[NDArrayFloat, NDArrayFloat, NDArrayBool]:
    """(B, 6, 60, 2) trajectories, (B, 6) probabilities and (B, 6) mode validity of the batch's
    focal tracks (fewer modes are padded with invalid ones)."""
    traj = np.zeros((len(batch), AV2_CHALLENGE_MODES, AV2_FUTURE_STEPS, 2))
    probs = np.zeros((len(batch), AV2_CHALLENGE_MODES))
    valid = np.zeros((len(batch), AV2_CHALLENGE_MODES), dtype=bool)
    for b, s in enumerate(batch):
        tracks = forecasts[s.scene_id]
        if s.agent_id not in tracks:
            shown = ", ".join(sorted(tracks)[:3]) + (", ..." if len(tracks) > 3 else "")
            raise SubmissionError(
                f"scenario {s.scene_id} has no prediction for its focal track {s.agent_id} (tracks: {shown})",
                dataset=DATASET,
                path=source[s.scene_id] if path.is_dir() else path,
            )
        f = tracks[s.agent_id]
        k = f.trajectories.shape[0]
        traj[b, :k], probs[b, :k], valid[b, :k] = f.trajectories, f.probabilities, True
    return traj, probs, valid


def check_submission_output(path: Path, flag: str = "--write-submission") -> None:
    """Refuse (`OutputError` naming `flag` and the file), before any work, an existing file
    that is not a submission the suite wrote (`adapters.argoverse2_submission.
    is_suite_submission`): the suite replaces its own submission and never a user's file."""
    path = Path(path)
    if path.exists() and not is_suite_submission(path):
        raise OutputError(
            "exists, and trajset-bench did not write it (its parquet metadata has no trajset-bench key); the "
            f"suite replaces only its own files: give {flag} another file name",
            path=path,
        )


class Av2SubmissionWriter:
    """Collects a method's predictions of an Argoverse 2 scenario split, batch by batch (as
    `harness.evaluate_method`'s `on_batch`), and writes them as an AV2 challenge parquet.

    Each focal track keeps the method's `AV2_CHALLENGE_MODES` most probable modes (stable
    order), their probabilities renormalised to sum to 1, so a method with more modes makes a
    valid submission; minADE_k, minFDE_k, MissRate_k and brier-minFDE_k for k <= 6 are the
    same on it as on the method's own output.
    """

    def __init__(self, adapter: Adapter, path: Path) -> None:
        _require_scenario_split(adapter, Path(path))
        check_submission_output(Path(path), flag="the writer")  # before the predictions are made
        self.path = Path(path)
        self._forecasts: dict[str, tuple[str, NDArrayFloat, NDArrayFloat]] = {}

    def __call__(self, batch: Sequence[Sample], pred: PredictionBatch) -> None:
        """Keep one batch's predictions (global frame, the split's 60 future steps)."""
        trajectories = np.asarray(pred.trajectories, dtype=np.float64)
        probabilities = np.asarray(pred.probabilities, dtype=np.float64)
        order = np.argsort(-probabilities, axis=1, kind="stable")[:, :AV2_CHALLENGE_MODES]
        top_p = np.take_along_axis(probabilities, order, axis=1)
        top_t = np.take_along_axis(trajectories, order[:, :, None, None], axis=1)
        for b, s in enumerate(batch):
            self._forecasts[s.scene_id] = (s.agent_id, top_t[b], top_p[b] / top_p[b].sum())

    def write(self) -> None:
        """Write everything collected (atomically, validated by av2 first)."""
        write_av2_submission(self.path, self._forecasts)
