"""The Argoverse 1.1 reader's two paths give the same Samples, bit for bit: pyarrow's CSV
reader with vectorised gridding (the fast path, for well-formed files) and pandas' reader
(`read_sequence_csv`, which also diagnoses malformed files). Both parse every decimal to its
correctly rounded double, as `float()` does."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

import adapters.argoverse1 as av1


@pytest.fixture
def sample_root(shared_sample) -> Path:
    """The official Argoverse 1.1 forecasting sample (five sequences) in the shared data."""
    return shared_sample("argoverse1", "forecasting_sample")


def _samples(adapter, *, fast: bool, monkeypatch) -> list:
    with monkeypatch.context() as m:
        if not fast:
            m.setattr(av1, "_read_with_pyarrow", lambda path: None)
        return [s for sid in adapter.scene_ids() for s in adapter.iter_scene(sid)]


def _assert_same(a, b) -> None:
    for f in dataclasses.fields(a):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, np.ndarray):
            assert x.dtype == y.dtype and x.shape == y.shape, f.name
            assert np.array_equal(x, y, equal_nan=x.dtype.kind == "f"), f.name
        else:
            assert x == y, f.name


@pytest.mark.parametrize("split", ["train", "val"])
def test_both_paths_give_the_same_samples_on_the_embedded_files(split, embedded_root, monkeypatch):
    adapter = av1.Argoverse1Adapter(embedded_root / "argoverse1", split)
    fast, slow = (
        _samples(adapter, fast=True, monkeypatch=monkeypatch),
        _samples(adapter, fast=False, monkeypatch=monkeypatch),
    )
    assert len(fast) == len(slow) == len(adapter.scene_ids()) > 0
    for a, b in zip(fast, slow, strict=True):
        _assert_same(a, b)


@pytest.mark.realdata
def test_both_paths_give_the_same_samples_on_the_real_sample(sample_root, monkeypatch):
    adapter = av1.Argoverse1Adapter(sample_root)
    fast, slow = (
        _samples(adapter, fast=True, monkeypatch=monkeypatch),
        _samples(adapter, fast=False, monkeypatch=monkeypatch),
    )
    assert len(fast) == 5
    for a, b in zip(fast, slow, strict=True):
        _assert_same(a, b)


@pytest.mark.realdata
def test_coordinates_are_the_correctly_rounded_doubles_of_the_file(sample_root):
    for path in sorted((sample_root / "data").glob("*.csv")):
        lines = path.read_text().splitlines()[1:]
        exact = np.array([[float(v) for v in line.split(",")[3:5]] for line in lines])
        for seq in (av1._read_with_pyarrow(path), None):
            if seq is None:
                df = av1.read_sequence_csv(path)
                got = df[["X", "Y"]].to_numpy()
            else:
                got = seq.xy
            assert np.array_equal(got, exact), path.name


def _write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "1.csv"
    path.write_text(text)
    return path


GOOD_HEADER = "TIMESTAMP,TRACK_ID,OBJECT_TYPE,X,Y,CITY_NAME\n"


@pytest.mark.parametrize(
    "body",
    [
        "1.0,a,AGENT,1.0,2.0,PIT\n1.0,,OTHERS,1.0,2.0,PIT\n",  # empty TRACK_ID
        "1.0,a,AGENT,1.0,2.0,PIT\n1.0,NA,OTHERS,1.0,2.0,PIT\n",  # pandas reads NA as missing
        "1.0,a,AGENT,x1,2.0,PIT\n",  # non-numeric X
        "nan,a,AGENT,1.0,2.0,PIT\n",  # non-finite TIMESTAMP
        "1.0,a,OTHERS,1.0,2.0,PIT\n",  # no AGENT track
        "1.0,a,AGENT,1.0,2.0,PIT\n1.0,b,AGENT,1.0,2.0,PIT\n",  # two AGENT tracks
        "1.0,a,AGENT,1.0,2.0\n",  # a short row
    ],
)
def test_the_fast_path_leaves_every_malformed_file_to_the_diagnosing_reader(body, tmp_path):
    path = _write(tmp_path, GOOD_HEADER + body)
    assert av1._read_with_pyarrow(path) is None
    with pytest.raises(av1.DataFormatError, match="1.csv"):
        av1.read_sequence(path)


def test_a_missing_column_is_named(tmp_path):
    path = _write(tmp_path, "TIMESTAMP,TRACK_ID,OBJECT_TYPE,X,Y\n1.0,a,AGENT,1.0,2.0\n")
    assert av1._read_with_pyarrow(path) is None
    with pytest.raises(av1.DataFormatError, match="lacks column.*CITY_NAME"):
        av1.read_sequence(path)


# The issue-time reader (tests/perf/reference_argoverse1_reader.py, adapters/argoverse1.py at
# d6259a1, all pandas) parsed decimals with pandas' default float parser, which is off by one ulp
# on some of them. Run with float_precision="round_trip" it parses every decimal to its correctly
# rounded double, as today's reader does: then every Sample must be the same, bit for bit. Run as
# it was, only the floats may differ, by what one ulp in a position gives.


def _reference(root: Path, split: str | None, float_precision: str | None):
    from tests.perf.reference_argoverse1_reader import IssueTimeArgoverse1Adapter

    return IssueTimeArgoverse1Adapter(root, split, float_precision=float_precision)


def _pairs(root: Path, split: str | None, float_precision: str | None, every: int = 1):
    """(ours, reference) Samples of every `every`-th scene (the reference reads ~100 files/s)."""
    ours, ref = av1.Argoverse1Adapter(root, split), _reference(root, split, float_precision)
    ids = ours.scene_ids()
    assert ids == ref.scene_ids() and ids
    for sid in ids[::every]:
        (a,) = ours.iter_scene(sid)
        (b,) = ref.iter_scene(sid)
        yield a, b
    assert ours.neighbour_frame_notes() == ref.neighbour_frame_notes()


@pytest.mark.parametrize("split", ["train", "val"])
def test_the_samples_are_the_issue_time_readers_on_the_embedded_files(split, embedded_root):
    """Every 10th file here; every file in the slow test below."""
    assert sum(_assert_same(a, b) is None for a, b in _pairs(embedded_root / "argoverse1", split, "round_trip", 10)) > 0


@pytest.mark.slow
@pytest.mark.parametrize("split", ["train", "val"])
def test_the_samples_are_the_issue_time_readers_on_every_embedded_file(split, embedded_root):
    root = embedded_root / "argoverse1"
    n = sum(_assert_same(a, b) is None for a, b in _pairs(root, split, "round_trip"))
    assert n == len(av1.Argoverse1Adapter(root, split).scene_ids())


@pytest.mark.realdata
def test_the_samples_are_the_issue_time_readers_on_the_real_sample(sample_root):
    assert sum(_assert_same(a, b) is None for a, b in _pairs(sample_root, None, "round_trip")) == 5


def _assert_within_parsing_error(a, b) -> None:
    """Everything but the floats equal; positions within one ulp, what follows from them close."""
    for f in dataclasses.fields(a):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, np.ndarray) and x.dtype.kind == "f":
            assert x.shape == y.shape, f.name
            if f.name.endswith("_xy"):
                assert np.all(np.abs(x - y) <= np.spacing(np.abs(x))), f.name
            else:
                assert np.allclose(x, y, rtol=1e-9, atol=1e-9), f.name
        elif isinstance(x, float):
            assert x == pytest.approx(y, rel=1e-9, abs=1e-9), f.name
        elif isinstance(x, np.ndarray):
            assert x.dtype == y.dtype and np.array_equal(x, y), f.name
        else:
            assert x == y, f.name


def _changed_by_float_parsing(pairs) -> int:
    """How many (ours, issue-time reader) pairs differ in their history, each checked to differ
    by its float parsing only."""
    changed = 0
    for a, b in pairs:
        _assert_within_parsing_error(a, b)
        changed += not np.array_equal(a.history_xy, b.history_xy)
    return changed


def test_the_issue_time_reader_as_it_was_differs_only_by_its_float_parsing(embedded_root):
    pairs = list(_pairs(embedded_root / "argoverse1", "val", None, every=10))
    assert _changed_by_float_parsing(pairs) > 0  # pandas' default parser does round some decimals differently


@pytest.mark.realdata
def test_the_issue_time_reader_as_it_was_differs_only_by_its_float_parsing_on_the_real_sample(sample_root):
    pairs = list(_pairs(sample_root, None, None))
    assert len(pairs) == 5 and _changed_by_float_parsing(pairs) > 0


@pytest.mark.parametrize("spelling", ["None", "<NA>", "NA", ""])
def test_a_coordinate_pandas_reads_as_missing_is_a_missing_neighbour_frame_on_both_paths(
    spelling, embedded_root, tmp_path, monkeypatch
):
    src = av1.Argoverse1Adapter(embedded_root / "argoverse1", "val")
    lines = (src.split_folder() / f"{src.scene_ids()[0]}.csv").read_text().splitlines(keepends=True)
    row = next(i for i, line in enumerate(lines[1:], 1) if ",OTHERS," in line)
    cells = lines[row].split(",")
    cells[3] = spelling
    lines[row] = ",".join(cells)
    (tmp_path / "val" / "data").mkdir(parents=True)
    (tmp_path / "val" / "data" / "1.csv").write_text("".join(lines))
    assert av1._read_with_pyarrow(tmp_path / "val" / "data" / "1.csv") is not None
    adapter = av1.Argoverse1Adapter(tmp_path, "val")
    fast, slow = (
        _samples(adapter, fast=True, monkeypatch=monkeypatch),
        _samples(adapter, fast=False, monkeypatch=monkeypatch),
    )
    _assert_same(fast[0], slow[0])
    assert adapter.bad_neighbour_frames == 1


def test_a_file_of_several_blocks_reads_as_one(embedded_root, monkeypatch):
    """Files beyond pyarrow's block are parsed in several batches, each with its own dictionaries:
    with a 4 KB block every embedded file is, and the Samples must not change."""
    adapter = av1.Argoverse1Adapter(embedded_root / "argoverse1", "val")
    ids = adapter.scene_ids()[:10]
    whole = [s for sid in ids for s in adapter.iter_scene(sid)]
    arrow = av1.arrow_csv()
    small = arrow.csv.ReadOptions(use_threads=False, block_size=4096)
    monkeypatch.setattr(av1, "arrow_csv", lambda: dataclasses.replace(arrow, read_options=small))
    path = adapter.split_folder() / f"{ids[0]}.csv"
    table = arrow.csv.open_csv(arrow.pa.BufferReader(path.read_bytes()), read_options=small).read_all()
    assert table.column(0).num_chunks > 1
    for a, sid in zip(whole, ids, strict=True):
        (b,) = adapter.iter_scene(sid)
        _assert_same(a, b)


def test_first_rows_of_codes_in_any_numbering():
    appearance = np.array([0, 0, 1, 0, 2, 1, 3])
    assert av1._first_rows(appearance, 4).tolist() == [0, 2, 4, 6]
    other = np.array([2, 0, 2, 1, 0])  # not numbered by first appearance: the stable sort decides
    assert av1._first_rows(other, 3).tolist() == [1, 3, 0]
