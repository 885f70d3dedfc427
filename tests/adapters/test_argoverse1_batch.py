"""The Argoverse 1.1 batch reader (`adapters.argoverse1_batch`, what reading a split uses) gives
every scene exactly what reading that file alone (`iter_scene`) gives: the same Samples bit for
bit, the same bad-neighbour-frame notes, or the same error, raised in its turn after the scenes
before it. Checked on the embedded and real files, and on batches mixing good files with every
kind of file the batch must leave to the per-file reader."""

from __future__ import annotations

import dataclasses
import os
import random
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

import adapters.argoverse1 as av1
from adapters.argoverse1_batch import BOUNDARY_ID, HEADER, read_batch
from bench.core.errors import BenchError


def _assert_same(a, b) -> None:
    for f in dataclasses.fields(a):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, np.ndarray):
            assert x.dtype == y.dtype and x.shape == y.shape, f.name
            assert x.tobytes() == y.tobytes(), f.name  # the same bits, NaN and -0.0 included
            assert not x.flags.writeable and not y.flags.writeable, f.name
        else:
            assert type(x) is type(y) and x == y, f.name


def _alone(adapter: av1.Argoverse1Adapter, ids: list[str]) -> list[object]:
    """Per scene: its samples read alone, or its error as (type, message)."""
    out: list[object] = []
    for sid in ids:
        try:
            out.append(list(adapter.iter_scene(sid)))
        except BenchError as exc:
            out.append((type(exc), str(exc)))
    return out


def _batched(adapter: av1.Argoverse1Adapter, ids: list[str]) -> list[object]:
    """Per scene: its samples from `read_scenes`, or its error, after which reading goes on from
    the next scene (as a user fixing one file at a time would see them)."""
    out: list[object] = []
    while len(out) < len(ids):
        scenes = adapter.read_scenes(ids[len(out) :])
        try:
            for sid, samples in scenes:
                assert sid == ids[len(out)]
                out.append(samples)
        except BenchError as exc:
            out.append((type(exc), str(exc)))
    return out


def _assert_batched_is_alone(root: Path, split: str | None) -> list[object]:
    alone_reader, batch_reader = av1.Argoverse1Adapter(root, split), av1.Argoverse1Adapter(root, split)
    ids = alone_reader.scene_ids()
    alone, batched = _alone(alone_reader, ids), _batched(batch_reader, ids)
    assert len(alone) == len(batched) == len(ids)
    for sid, a, b in zip(ids, alone, batched, strict=True):
        if isinstance(a, tuple):
            assert a == b, sid
        else:
            assert isinstance(b, list) and len(a) == len(b) == 1, sid
            _assert_same(a[0], b[0])
    assert alone_reader.neighbour_frame_notes() == batch_reader.neighbour_frame_notes()
    return alone


@pytest.mark.parametrize("split", ["train", "val"])
def test_a_batch_gives_the_samples_of_each_file_read_alone_on_the_embedded_files(split, embedded_root):
    alone = _assert_batched_is_alone(embedded_root / "argoverse1", split)
    assert all(isinstance(a, list) for a in alone)


@pytest.mark.realdata
def test_a_batch_gives_the_samples_of_each_file_read_alone_on_the_real_sample(shared_sample):
    alone = _assert_batched_is_alone(shared_sample("argoverse1", "forecasting_sample"), None)
    assert len(alone) == 5 and all(isinstance(a, list) for a in alone)


def test_every_embedded_file_is_read_by_the_batch_itself(embedded_root):
    """None is the batch's way out, so this checks the batch path is the one that ran."""
    adapter = av1.Argoverse1Adapter(embedded_root / "argoverse1", "val")
    datas = [(adapter.split_folder() / f"{sid}.csv").read_bytes() for sid in adapter.scene_ids()]
    assert all(g is not None for g in read_batch(datas, adapter.protocol, av1.CITIES))
    assert all(g is None for g in read_batch(datas, adapter.protocol, ("BOS",)))


# -- damaged batches ------------------------------------------------------------------------------
Edit = Callable[[list[list[str]]], list[list[str]] | str]


def _rows_of(text: str) -> list[list[str]]:
    return [line.split(",") for line in text.splitlines()[1:]]


def _text(rows: list[list[str]], header: str = HEADER.decode()) -> str:
    return header + "".join(",".join(r) + "\n" for r in rows)


def _set(rows: list[list[str]], where: Callable[[list[str]], bool], column: int, value: str) -> list[list[str]]:
    row = next(r for r in rows if where(r))
    row[column] = value
    return rows


def _neighbour(r: list[str]) -> bool:
    return r[2] == "OTHERS"


def _agent(r: list[str]) -> bool:
    return r[2] == "AGENT"


def _reordered(rows: list[list[str]]) -> str:
    order = [3, 0, 5, 1, 4, 2]
    names = HEADER.decode().strip().split(",")
    return ",".join(names[i] for i in order) + "\n" + "".join(",".join(r[i] for i in order) + "\n" for r in rows)


def _timestamps_from_zero(rows: list[list[str]]) -> list[list[str]]:
    first = float(rows[0][0])
    for r in rows:
        r[0] = repr(float(r[0]) - first)
    return rows


def _first_frames(rows: list[list[str]], n: int) -> list[list[str]]:
    times = sorted({float(r[0]) for r in rows})[:n]
    return [r for r in rows if float(r[0]) in times]


def _extra_frames(rows: list[list[str]]) -> list[list[str]]:
    last = max(float(r[0]) for r in rows)
    return rows + [[repr(last + 0.1 * k), *r[1:]] for k in (1, 2, 3) for r in rows if _agent(r)][:3]


def _shuffled(rows: list[list[str]]) -> list[list[str]]:
    random.Random(0).shuffle(rows)
    return rows


def _duplicate_frame(rows: list[list[str]]) -> list[list[str]]:
    i = next(i for i, r in enumerate(rows) if _neighbour(r))
    moved = [*rows[i]]
    moved[3] = repr(float(moved[3]) + 3.0)
    return [*rows[: i + 1], moved, *rows[i + 1 :]]


EDITS: dict[str, Edit] = {
    "good": lambda rows: rows,
    "columns in another order": _reordered,
    "a quoted city": lambda rows: _text(rows).replace(",MIA\n", ',"MIA"\n').replace(",PIT\n", ',"PIT"\n'),
    "crlf line ends": lambda rows: _text(rows).replace("\n", "\r\n"),
    "a blank line": lambda rows: _text(rows[:7]) + "\n" + _text(rows[7:], header=""),
    "no final newline": lambda rows: _text(rows)[:-1],
    "spaces around a number": lambda rows: _set(rows, _neighbour, 3, " 12.5 "),
    "a neighbour's X is NaN": lambda rows: _set(rows, _neighbour, 3, "nan"),
    "a neighbour's Y is far out": lambda rows: _set(rows, _neighbour, 4, "1e12"),
    "a neighbour's X reads as missing": lambda rows: _set(rows, _neighbour, 3, "NA"),
    "the agent's X is NaN": lambda rows: _set(rows, _agent, 3, "nan"),
    "a TIMESTAMP is inf": lambda rows: _set(rows, _neighbour, 0, "inf"),
    "a TIMESTAMP is text": lambda rows: _set(rows, _neighbour, 0, "soon"),
    "an empty TRACK_ID": lambda rows: _set(rows, _neighbour, 1, ""),
    "a TRACK_ID reads as missing": lambda rows: _set(rows, _neighbour, 1, "NA"),
    "the boundary's TRACK_ID": lambda rows: _set(rows, _neighbour, 1, BOUNDARY_ID),
    "an empty OBJECT_TYPE": lambda rows: _set(rows, _neighbour, 2, ""),
    "an empty CITY_NAME": lambda rows: _set(rows, _neighbour, 5, ""),
    "a city that is not one": lambda rows: [[*r[:5], "BOS"] for r in rows],
    "rows out of order": _shuffled,
    "timestamps from zero": _timestamps_from_zero,
    "a track seen twice in a frame": _duplicate_frame,
    "frames beyond the protocol's": _extra_frames,
    "too few frames": lambda rows: _first_frames(rows, 40),
    "two AGENT tracks": lambda rows: _set(rows, _neighbour, 2, "AGENT"),
    "no AGENT track": lambda rows: [[*r[:2], "OTHERS" if _agent(r) else r[2], *r[3:]] for r in rows],
    "the AGENT track's first row says OTHERS": lambda rows: _set(rows, _agent, 2, "OTHERS"),
    "the AGENT track misses a frame": lambda rows: [
        r for i, r in enumerate(rows) if not (_agent(r) and i > len(rows) // 2)
    ],
    "a short row": lambda rows: _text(rows).replace(",MIA\n", "\n", 1).replace(",PIT\n", "\n", 1),
    "a long row": lambda rows: _set(rows, _neighbour, 5, "PIT,7"),
    "a byte that is not UTF-8": lambda rows: _text(rows).replace(",OTHERS,", ",OTH\udcffERS,", 1),
    "only the header": lambda rows: [],
    "an empty file": lambda rows: "",
}


def _write_split(folder: Path, source: Path, edits: list[str]) -> None:
    folder.mkdir(parents=True)
    base = _rows_of(source.read_text())
    for i, name in enumerate(edits):
        edited = EDITS[name]([list(r) for r in base])
        text = edited if isinstance(edited, str) else _text(edited)
        (folder / f"{i + 1}.csv").write_bytes(text.encode("utf-8", errors="surrogateescape"))


# the edits that send a whole batch to be read file by file: pyarrow refuses it, or the files'
# boundaries cannot be told apart
WHOLE_BATCH_ALONE = (
    "a TIMESTAMP is text",
    "a short row",
    "a long row",
    "a byte that is not UTF-8",
    "the boundary's TRACK_ID",
)


def _damaged(embedded_root: Path, root: Path, names: list[str]) -> list[str]:
    """A val split of one file per edit of a real-looking embedded file, a good file between any
    two damaged ones; returns each file's edit."""
    source = sorted((embedded_root / "argoverse1" / "val" / "data").glob("*.csv"))[0]
    edits = [e for name in names for e in ("good", name)] + ["good"]
    _write_split(root / "val" / "data", source, edits)
    return edits


@pytest.fixture
def damaged(embedded_root, tmp_path) -> Path:
    _damaged(embedded_root, tmp_path, [n for n in EDITS if n != "good"])
    return tmp_path


@pytest.mark.parametrize("batch_files", [64, 3, 1])
@pytest.mark.parametrize("together", [True, False], ids=["parseable-together", "all-edits"])
@pytest.mark.parametrize("maps", [False, True], ids=["no-maps", "maps"])
def test_a_damaged_batch_gives_each_file_what_reading_it_alone_gives(
    embedded_root, tmp_path, batch_files, together, maps, monkeypatch
):
    monkeypatch.setattr(av1, "BATCH_FILES", batch_files)
    names = [n for n in EDITS if n != "good" and not (together and n in WHOLE_BATCH_ALONE)]
    edits = _damaged(embedded_root, tmp_path, names)
    if maps:
        os.symlink(embedded_root / "argoverse1" / "map_files", tmp_path / "map_files")
    alone = _assert_batched_is_alone(tmp_path, "val")
    failed = {name for name, a in zip(edits, alone, strict=True) if isinstance(a, tuple)}
    # the edits that must be errors are errors, and the readable ones read
    assert "good" not in failed
    assert {"the agent's X is NaN", "two AGENT tracks", "too few frames", "an empty file", "only the header"} <= failed
    assert {"columns in another order", "a quoted city", "crlf line ends", "rows out of order"}.isdisjoint(failed)
    assert ("a city that is not one" in failed) == maps
    if together:  # the batch itself read the good files, between all the damaged ones
        adapter = av1.Argoverse1Adapter(tmp_path, "val")
        datas = [(adapter.split_folder() / f"{sid}.csv").read_bytes() for sid in adapter.scene_ids()]
        batch = read_batch(datas, adapter.protocol, av1.CITIES if maps else None)
        assert all(g is not None for e, g in zip(edits, batch, strict=True) if e == "good")


def test_a_batch_of_files_pyarrow_cannot_read_together_is_read_file_by_file(damaged):
    """One unparseable file (a text TIMESTAMP) makes pyarrow refuse the whole batch: every file
    then comes back as None, for the per-file reader."""
    adapter = av1.Argoverse1Adapter(damaged, "val")
    datas = [(adapter.split_folder() / f"{sid}.csv").read_bytes() for sid in adapter.scene_ids()]
    assert all(g is None for g in read_batch(datas, adapter.protocol, None))
    good = [d for d in datas if d == datas[0]]
    assert len(good) > 1 and all(g is not None for g in read_batch(good, adapter.protocol, None))


def test_reading_a_split_raises_the_first_bad_files_error_after_the_samples_before_it(damaged):
    adapter = av1.Argoverse1Adapter(damaged, "val")
    seen: list[str] = []
    samples = iter(adapter)
    with pytest.raises(BenchError) as caught:
        seen.extend(sample.scene_id for sample in samples)
    first_bad = next(sid for sid in adapter.scene_ids() if isinstance(_alone(adapter, [sid])[0], tuple))
    assert seen == adapter.scene_ids()[: adapter.scene_ids().index(first_bad)]
    assert f"{first_bad}.csv" in str(caught.value)


def test_a_parsed_batch_keeps_nothing_of_the_reused_scratch_buffer(embedded_root):
    """`_parse` writes each batch into one buffer kept between batches: the table it returns
    (and so every Sample) must not change when the buffer is overwritten."""
    from adapters import argoverse1_batch as batch

    files = sorted((embedded_root / "argoverse1" / "val" / "data").glob("*.csv"))[:3]
    table = batch._parse([f.read_bytes() for f in files])
    before = table.to_pydict()
    scratch = batch._scratch.buffer
    scratch[:] = b"9" * len(scratch)
    assert table.to_pydict() == before
