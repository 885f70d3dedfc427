"""Small hand-built samples and maps with hand-computable rasters, labels and metrics."""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Any

import numpy as np

from bench.core.schema import MapRef, Sample


def make_sample(**over: Any) -> Sample:
    """A two-frame sample at the origin heading +45 degrees; override any field."""
    kw: dict[str, Any] = dict(
        dataset="test",
        split="val",
        protocol="p",
        scene_id="s",
        agent_id="a",
        frame_id="f",
        timestamp_s=0.0,
        hz=2.0,
        agent_category="vehicle.car",
        agent_size_m=[4.5, 2.0],
        history_xy=[[0, 0], [1, 1]],
        history_heading=[0.0, np.pi / 4],
        history_velocity=np.zeros((2, 2)),
        history_valid=[True, True],
        future_xy=np.ones((3, 2)),
        future_valid=[True] * 3,
        speed_mps=1.0,
        accel_mps2=0.0,
        yaw_rate_radps=0.0,
    )
    kw.update(over)
    return Sample(**kw)


def sample_at(
    xy: tuple[float, float], yaw: float, *, history: int = 3, speed: float = 5.0, map_name: str = "m", **over: Any
) -> Sample:
    """A sample driving straight at `speed` m/s along `yaw`, present position `xy`, 2 Hz."""
    d = np.array([np.cos(yaw), np.sin(yaw)])
    steps = np.arange(-history + 1, 1, dtype=np.float64) / 2.0
    hist = np.asarray(xy) + steps[:, None] * speed * d
    fut = np.asarray(xy) + np.arange(1, 13)[:, None] / 2.0 * speed * d
    kw: dict[str, Any] = dict(
        history_xy=hist,
        history_heading=np.full(history, yaw),
        history_velocity=np.tile(speed * d, (history, 1)),
        history_valid=np.ones(history, bool),
        future_xy=fut,
        future_valid=np.ones(12, bool),
        map_ref=MapRef("test", "", map_name),
    )
    kw.update(over)
    return make_sample(**kw)


def copy_av1_val(embedded_root: Any, tmp_path: Any) -> Any:
    """A copy of the embedded Argoverse 1.1 val split (100 CSVs, `201.csv` ... `300.csv`) under
    `tmp_path/av1`, to damage or change without touching the session's dataset."""
    import shutil

    root = tmp_path / "av1"
    shutil.copytree(embedded_root / "argoverse1" / "val", root / "val")
    return root


def drop_a_neighbour_x(path: Any) -> None:
    """Set X to NaN on the first non-AGENT row of an Argoverse 1.1 CSV (that frame is then dropped and counted)."""
    lines = path.read_text().splitlines()
    row = next(i for i, line in enumerate(lines) if i and ",AGENT," not in line)
    cells = lines[row].split(",")
    cells[3] = "nan"
    lines[row] = ",".join(cells)
    path.write_text("\n".join(lines) + "\n")


def tree_digest(folder: Path) -> str:
    """SHA-256 over every file under `folder`: its relative path and its bytes, in path order."""
    h = hashlib.sha256()
    for p in sorted(Path(folder).rglob("*")):
        if p.is_file():
            h.update(p.relative_to(folder).as_posix().encode())
            h.update(p.read_bytes())
    return h.hexdigest()
