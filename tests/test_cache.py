import numpy as np
import pytest

from adapters.argoverse1 import Argoverse1Adapter
from bench.cache import read_cache, write_cache
from bench.errors import DataFormatError


def test_round_trip(embedded_root, tmp_path):
    samples = list(Argoverse1Adapter(embedded_root / "argoverse1", "val"))[:20]
    assert write_cache(samples, tmp_path / "c.npz") == 20
    back = list(read_cache(tmp_path / "c.npz"))
    assert len(back) == 20
    for a, b in zip(samples, back, strict=True):
        assert (a.key, a.scene_id, a.map_ref, a.neighbour_ids, a.neighbour_categories) == (b.key, b.scene_id, b.map_ref, b.neighbour_ids, b.neighbour_categories)
        for name in ("history_xy", "future_xy", "history_heading", "neighbour_xy", "neighbour_valid"):
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
        assert a.speed_mps == b.speed_mps and a.timestamp_s == b.timestamp_s


def test_truncated_cache_is_clear(embedded_root, tmp_path):
    samples = list(Argoverse1Adapter(embedded_root / "argoverse1", "val"))[:3]
    write_cache(samples, tmp_path / "c.npz")
    (tmp_path / "c.npz").write_bytes((tmp_path / "c.npz").read_bytes()[:100])
    with pytest.raises(DataFormatError, match="c.npz"):
        list(read_cache(tmp_path / "c.npz"))


def test_atomic_writes_get_normal_permissions(tmp_path):
    import os

    from bench.atomic import write_text_atomic

    write_text_atomic(tmp_path / "a.csv", "x\n")
    mask = os.umask(0)
    os.umask(mask)
    assert (tmp_path / "a.csv").stat().st_mode & 0o777 == 0o666 & ~mask
