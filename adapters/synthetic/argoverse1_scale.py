"""The embedded Argoverse 1.1 writer at scale: a generated forecasting tree of any size
(FORMATS.md 1), written in parallel, with the same town, simulator and map files as the
embedded dataset (`adapters.synthetic.argoverse1_writer`), for measuring the suite at the
size of the real splits (206k train, 39k val sequences).

The embedded dataset itself is not written here and does not change: its writer draws every
sequence from one random stream and goes through pandas, which is exact but slow. Here each
episode (one 30 s simulation, up to 11 sequences of 5 s) draws from its own stream,
`default_rng([seed, 3, split, episode])`, so any episode can be simulated by any process and
the tree is the same bytes whatever the number of workers. A worker writes its episode's
CSVs under a staging name; the parent takes the episodes in order and renames their files to
the sequence ids `1..train` (train) and `train+1..train+val` (val), and deletes what an
episode wrote beyond the count asked for.

Each CSV is formatted column-wise in one call (pyarrow's CSV writer, whose floats are the
shortest strings that read back to the same double, as Python's `repr`; a whole number is
written without `.0`) and written in one write. Rows are in (frame, track) order, so sorted
by TIMESTAMP with ties in track order, as the embedded writer's stable sort leaves them.
"""

from __future__ import annotations

import io
import json
import math
import os
import shutil
import sys
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Final

import numpy as np

from adapters.synthetic.argoverse1_writer import (
    CITY_OFFSET_M,
    EPISODE_S,
    SEQUENCE_FRAMES,
    START_TIMESTAMP_S,
    WINDOW_EVERY_FRAMES,
    write_map_files,
)
from adapters.synthetic.simulate import SIM_HZ, Track, simulate_episode
from adapters.synthetic.town import Town, build_town
from bench.core.atomic import atomic_dir
from bench.core.errors import BenchError
from bench.core.kinematics import MOVING_DISPLACEMENT_M
from bench.core.outputs import check_output_dir, record_files
from bench.core.typing import NDArrayAny, NDArrayBool, NDArrayFloat

SCALE_GENERATOR_VERSION: Final = 1
SCALE_MANIFEST: Final = "trajset_generated.json"
SPLITS: Final = ("train", "val")
VEHICLES_PER_EPISODE: Final = 14
WINDOWS_PER_EPISODE: Final = len(range(0, int(round(EPISODE_S * SIM_HZ)) + 1 - SEQUENCE_FRAMES, WINDOW_EVERY_FRAMES))
EPISODES_PER_SPLIT: Final = 1_000_000  # episode numbers of split i start at i * this (timestamps, track ids)
MAX_SEQUENCES_PER_SPLIT: Final = 5_000_000
HEADER: Final = b"TIMESTAMP,TRACK_ID,OBJECT_TYPE,X,Y,CITY_NAME\n"
AV_UUID: Final = "00000000-0000-0000-0000-000000000000"
STAGING: Final = ".staging"
EPISODE_TASK_CHUNK: Final = 4  # episodes per pool task


@dataclass(frozen=True)
class EpisodeArrays:
    """One simulated episode's tracks stacked (town frame).

    Attributes:
        xy: (N, F, 2) positions, metres (zero where invalid).
        valid: (N, F) where each vehicle exists.
        track_ids: (N,) the simulator's integer track ids.
    """

    xy: NDArrayFloat
    valid: NDArrayBool
    track_ids: tuple[int, ...]

    @classmethod
    def from_tracks(cls, tracks: list[Track]) -> EpisodeArrays:
        """Stack `simulate_episode`'s tracks."""
        return cls(
            xy=np.stack([t.xy for t in tracks]),
            valid=np.stack([t.valid for t in tracks]),
            track_ids=tuple(int(t.track_id) for t in tracks),
        )


def _uuid(n: int) -> str:
    return f"00000000-0000-0000-0000-{n:012d}"


def episode_csvs(town: Town, seed: int, split_index: int, episode: int) -> list[bytes]:
    """The CSV files (bytes, header included) of one episode of split `split_index`, in
    window order; a window without a moving fully observed track gives no file.

    The rules are the embedded writer's: a window is 50 frames (5 s at 10 Hz), windows start
    every 25 frames; the AGENT is drawn among the tracks observed on every frame of the
    window that move at least `MOVING_DISPLACEMENT_M`; the AV is the first other fully
    observed track; every track seen in the window is written, positions in city metres
    (town + `CITY_OFFSET_M`); the city alternates with the window.
    """
    rng = np.random.default_rng([seed, 3, split_index, episode])
    ep = EpisodeArrays.from_tracks(simulate_episode(town, rng, EPISODE_S, VEHICLES_PER_EPISODE))
    number = split_index * EPISODES_PER_SPLIT + episode
    uuids = np.array([_uuid(i + 1000 * number) for i in ep.track_ids])
    frames = ep.valid.shape[1]
    out: list[bytes] = []
    for w_index, w0 in enumerate(range(0, frames - SEQUENCE_FRAMES, WINDOW_EVERY_FRAMES)):
        xy, valid = ep.xy[:, w0 : w0 + SEQUENCE_FRAMES], ep.valid[:, w0 : w0 + SEQUENCE_FRAMES]
        full = np.flatnonzero(valid.all(axis=1))
        moving = full[np.linalg.norm(xy[full, -1] - xy[full, 0], axis=1) >= MOVING_DISPLACEMENT_M]
        if not moving.size:
            continue
        agent = int(moving[int(rng.integers(moving.size))])
        others_full = full[full != agent]
        city = ("PIT", "MIA")[(episode + w_index) % 2]
        kinds = np.full(len(ep.track_ids), "OTHERS", dtype=object)
        kinds[agent] = "AGENT"
        ids = uuids.astype(object)
        if others_full.size:
            kinds[others_full[0]] = "AV"
            ids[others_full[0]] = AV_UUID
        times = START_TIMESTAMP_S + number * 100.0 + np.arange(SEQUENCE_FRAMES) / SIM_HZ
        frame, track = np.nonzero(valid.T)  # (frame, track) order: by timestamp, ties in track order
        points = xy[track, frame] + CITY_OFFSET_M[city]
        out.append(_format_csv(times[frame], ids[track], kinds[track], points, city))
    return out


def _format_csv(
    timestamp_s: NDArrayFloat, track_ids: NDArrayAny, kinds: NDArrayAny, xy: NDArrayFloat, city: str
) -> bytes:
    """One sequence CSV: (R,) timestamps (s), track ids, object types and (R, 2) city xy (m)."""
    import pyarrow as pa
    from pyarrow import csv as pacsv

    table = pa.table(
        {
            "TIMESTAMP": pa.array(timestamp_s, pa.float64()),
            "TRACK_ID": pa.array(track_ids, pa.string()),
            "OBJECT_TYPE": pa.array(kinds, pa.string()),
            "X": pa.array(xy[:, 0], pa.float64()),
            "Y": pa.array(xy[:, 1], pa.float64()),
            "CITY_NAME": pa.array([city] * len(timestamp_s), pa.string()),
        }
    )
    buffer = io.BytesIO()
    buffer.write(HEADER)
    pacsv.write_csv(table, buffer, pacsv.WriteOptions(include_header=False, quoting_style="none"))
    return buffer.getvalue()


# The state a forked episode writer works with: (town, seed, split index, staging folder).
_WORKER_STATE: tuple[Town, int, int, Path] | None = None


def _write_episode(episode: int) -> tuple[int, list[str]]:
    """Write one episode's CSVs under staging names; returns the episode and the names."""
    state = _WORKER_STATE
    if state is None:
        raise RuntimeError("the episode writer has no state (it runs only inside write_split)")
    town, seed, split_index, staging = state
    names = []
    for w, data in enumerate(episode_csvs(town, seed, split_index, episode)):
        name = f"{episode}-{w}.csv"
        with (staging / name).open("wb") as fh:
            fh.write(data)
        names.append(name)
    return episode, names


def _episodes(workers: int, first: int, count: int) -> Iterator[tuple[int, list[str]]]:
    """Episodes `first .. first + count - 1` written in order, by this process or a fork pool."""
    episodes = range(first, first + count)
    if workers <= 1:
        yield from map(_write_episode, episodes)
        return
    import multiprocessing

    with multiprocessing.get_context("fork").Pool(workers) as pool:
        yield from pool.imap(_write_episode, episodes, chunksize=EPISODE_TASK_CHUNK)


def write_split(
    town: Town,
    data_dir: Path,
    *,
    seed: int,
    split_index: int,
    sequences: int,
    first_id: int,
    workers: int = 1,
    progress: bool = False,
) -> int:
    """Write `sequences` CSVs named `first_id .. first_id + sequences - 1` into `data_dir`
    (a folder inside the generator's temporary tree); returns the number written."""
    from tqdm import tqdm

    global _WORKER_STATE
    staging = data_dir.parent / STAGING
    data_dir.mkdir(parents=True, exist_ok=True)
    staging.mkdir()
    written, episode = 0, 0
    _WORKER_STATE = (town, seed, split_index, staging)
    split = SPLITS[split_index]
    try:
        with tqdm(
            total=sequences, desc=f"generate argoverse1/{split}", unit="seq", file=sys.stderr, disable=not progress
        ) as bar:
            while written < sequences:
                # An episode gives at most WINDOWS_PER_EPISODE sequences: a round never overshoots
                # by more than one task per worker; the next rounds fill what is left.
                count = math.ceil((sequences - written) / WINDOWS_PER_EPISODE) + workers * EPISODE_TASK_CHUNK
                for _, names in _episodes(workers, episode, count):
                    for name in names:
                        if written < sequences:
                            os.replace(staging / name, data_dir / f"{first_id + written}.csv")
                            written += 1
                            bar.update()
                        else:
                            (staging / name).unlink()
                episode += count
                if episode >= EPISODES_PER_SPLIT:
                    raise BenchError(f"{sequences} sequences need more than {EPISODES_PER_SPLIT} episodes")
    finally:
        _WORKER_STATE = None
        shutil.rmtree(staging, ignore_errors=True)
    return written


def generate_argoverse1(
    out: Path, *, train: int, val: int, seed: int = 0, workers: int = 1, progress: bool = False
) -> dict[str, object]:
    """Write a generated Argoverse 1.1 forecasting tree: `out/{train,val}/data/<n>.csv` and
    `out/map_files/` (both cities), plus a manifest; returns the manifest.

    The tree is written into a temporary sibling and renamed into place; `out` must be new,
    empty or a folder the suite generated (marked `embedded_dataset`, holding only the files
    it recorded writing: `bench.core.outputs.check_recorded_files`). The same `seed`
    gives the same bytes whatever `workers`.
    """
    out = Path(out)
    for name, n in (("train", train), ("val", val)):
        if not 0 <= n <= MAX_SEQUENCES_PER_SPLIT:
            raise BenchError(f"--{name} must be between 0 and {MAX_SEQUENCES_PER_SPLIT}, got {n}")
    if workers < 1:
        raise BenchError(f"--workers must be >= 1, got {workers}")
    check_output_dir(out, "embedded_dataset")
    with atomic_dir(out, "embedded_dataset") as tmp:
        town = build_town()
        counts, first_id = {}, 1
        for split_index, (split, n) in enumerate((("train", train), ("val", val))):
            counts[split] = write_split(
                town,
                tmp / split / "data",
                seed=seed,
                split_index=split_index,
                sequences=n,
                first_id=first_id,
                workers=workers,
                progress=progress,
            )
            first_id += n
        write_map_files(town, tmp / "map_files")
        manifest: dict[str, object] = {
            "generator": "argoverse1_scale",
            "generator_version": SCALE_GENERATOR_VERSION,
            "seed": seed,
            "argoverse1": counts,
        }
        (tmp / SCALE_MANIFEST).write_text(json.dumps(manifest, indent=2) + "\n")
        record_files(tmp, "embedded_dataset")  # so a later replacement can refuse a file a user added
    return manifest
