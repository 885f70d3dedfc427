"""The embedded Argoverse 1.1 writer at scale (`adapters.synthetic.argoverse1_scale`,
`trajset-bench data generate --dataset argoverse1 --train N --val M`): the same bytes for any
number of workers, files that the Argoverse 1.1 reader opens unmodified, and the output rules
(a foreign folder is refused and left as it was)."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from adapters.argoverse1 import Argoverse1Adapter, read_sequence_csv
from adapters.synthetic.argoverse1_scale import (
    SCALE_MANIFEST,
    VEHICLES_PER_EPISODE,
    episode_csvs,
    generate_argoverse1,
)
from adapters.synthetic.argoverse1_writer import CITY_OFFSET_M, EPISODE_S
from adapters.synthetic.simulate import simulate_episode
from adapters.synthetic.town import build_town
from bench.cli.main import main
from bench.core.errors import OutputError
from bench.core.outputs import read_marker
from tests.factories import tree_digest


@pytest.fixture(scope="module")
def tree(tmp_path_factory):
    """A 60 + 25 sequence tree written by one process."""
    out = tmp_path_factory.mktemp("scale") / "av1"
    manifest = generate_argoverse1(out, train=60, val=25, seed=0, workers=1)
    assert manifest["argoverse1"] == {"train": 60, "val": 25}
    return out


def test_the_same_bytes_whatever_the_number_of_workers(tree, tmp_path):
    two = tmp_path / "two"
    generate_argoverse1(two, train=60, val=25, seed=0, workers=2)
    assert tree_digest(two) == tree_digest(tree)
    town = build_town()
    assert episode_csvs(town, 1, 0, 0) != episode_csvs(town, 0, 0, 0)  # the seed matters


def test_a_smaller_tree_is_a_prefix_and_replaces_the_folder(tree, tmp_path):
    """Sequence n of the train split depends only on the seed, not on how many were asked
    for; writing a generated folder again replaces it whole, leaving nothing beside it."""
    small = tmp_path / "small"
    generate_argoverse1(small, train=30, val=0, seed=0)
    for n in (1, 17, 30):
        assert (small / "train" / "data" / f"{n}.csv").read_bytes() == (
            tree / "train" / "data" / f"{n}.csv"
        ).read_bytes()
    generate_argoverse1(small, train=2, val=1, seed=0)
    assert sorted(p.name for p in (small / "train" / "data").iterdir()) == ["1.csv", "2.csv"]
    assert [p.name for p in (small / "val" / "data").iterdir()] == ["3.csv"]
    assert [p.name for p in tmp_path.iterdir()] == ["small"]  # no temporary or staging folder left


def test_layout_ids_and_manifest(tree):
    train = sorted(int(p.stem) for p in (tree / "train" / "data").iterdir())
    val = sorted(int(p.stem) for p in (tree / "val" / "data").iterdir())
    assert train == list(range(1, 61)) and val == list(range(61, 86))
    assert {p.name for p in tree.iterdir()} == {"train", "val", "map_files", SCALE_MANIFEST, ".trajset-bench.json"}
    assert read_marker(tree) == "embedded_dataset"
    assert json.loads((tree / SCALE_MANIFEST).read_text())["seed"] == 0


def test_the_files_follow_the_argoverse_format(tree):
    """FORMATS.md 1.1: the header, rows sorted by TIMESTAMP on a 10 Hz grid of 50 steps, one AGENT
    observed on all of them, at most one AV, city PIT or MIA on every row; pandas' default
    reader (the Argoverse API's) and the suite's pandas path read the same values."""
    for path in sorted((tree / "val" / "data").iterdir())[:10]:
        assert path.read_bytes().startswith(b"TIMESTAMP,TRACK_ID,OBJECT_TYPE,X,Y,CITY_NAME\n")
        df = pd.read_csv(path)
        ts = df["TIMESTAMP"].to_numpy()
        assert (np.diff(ts) >= 0).all()
        steps = np.unique(ts)
        assert steps.size == 50 and np.allclose(np.diff(steps), 0.1)
        agent = df[df["OBJECT_TYPE"] == "AGENT"]
        assert agent["TRACK_ID"].nunique() == 1 and len(agent) == 50
        assert df.loc[df["OBJECT_TYPE"] == "AV", "TRACK_ID"].nunique() <= 1
        assert df["CITY_NAME"].nunique() == 1 and df["CITY_NAME"].iloc[0] in ("PIT", "MIA")
        text = [line.split(",") for line in path.read_text().splitlines()[1:]]
        exact = np.array([[float(r[3]), float(r[4])] for r in text])
        np.testing.assert_array_equal(read_sequence_csv(path)[["X", "Y"]].to_numpy(), exact)


def test_the_rows_are_the_simulated_positions():
    """The AGENT's rows are the simulator's positions plus the city offset, exactly: the CSV
    holds the shortest string that reads back to the same double."""
    from io import BytesIO

    town = build_town()
    files = episode_csvs(town, 0, 0, 0)
    assert 1 <= len(files) <= 11 and episode_csvs(town, 0, 0, 0) == files
    tracks = simulate_episode(town, np.random.default_rng([0, 3, 0, 0]), EPISODE_S, VEHICLES_PER_EPISODE)
    df = pd.read_csv(BytesIO(files[0]), float_precision="round_trip")
    agent = df[df["OBJECT_TYPE"] == "AGENT"]
    track = tracks[int(agent["TRACK_ID"].iloc[0].rsplit("-", 1)[1]) - 1]
    offset = CITY_OFFSET_M[df["CITY_NAME"].iloc[0]]
    windows = [track.xy[w0 : w0 + 50] + offset for w0 in range(0, 251, 25)]
    assert any(np.array_equal(agent[["X", "Y"]].to_numpy(), w) for w in windows)


def test_loads_through_the_adapter_and_scores(tree, capsys):
    adapter = Argoverse1Adapter(tree, "val")
    samples = list(adapter.samples(cache=False))
    assert len(samples) == 25 and {s.map_ref.name for s in samples} == {"PIT", "MIA"}
    assert all(s.future_valid.all() and s.history_valid.all() for s in samples)
    assert main(["eval", "--dataset", "argoverse1", "--dataroot", str(tree), "--method", "cv", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["samples"] == 25 and np.isfinite(result["minADE_1"]) and "DAC_1" in result


def test_a_foreign_folder_is_refused_and_left_alone(tmp_path, capsys):
    foreign = tmp_path / "mine"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("keep me")
    with pytest.raises(OutputError, match="did not create"):
        generate_argoverse1(foreign, train=3, val=0)
    args = ["data", "generate", "--dataset", "argoverse1", "--train", "3", "--out", str(foreign)]
    assert main(args) == 2
    assert "did not create" in capsys.readouterr().err
    assert [p.name for p in foreign.iterdir()] == ["notes.txt"] and (foreign / "notes.txt").read_text() == "keep me"


def test_the_cli_flags_go_together(tmp_path, capsys):
    assert main(["data", "generate", "--train", "5", "--out", str(tmp_path / "a")]) == 2
    assert "--dataset argoverse1" in capsys.readouterr().err
    assert main(["data", "generate", "--dataset", "argoverse1", "--out", str(tmp_path / "b")]) == 2
    assert "--train" in capsys.readouterr().err
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()
