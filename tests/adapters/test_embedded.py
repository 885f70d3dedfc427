"""The embedded dataset: real formats, determinism, multimodality."""

import numpy as np

from adapters.argoverse1 import Argoverse1Adapter
from adapters.argoverse1_map import load_city_map
from adapters.argoverse2 import Argoverse2Adapter
from adapters.nuscenes import NuScenesAdapter
from adapters.synthetic.nuscenes_writer import write_nuscenes
from adapters.synthetic.town import build_town
from tests.factories import tree_digest


def test_same_seed_same_files(tmp_path):
    town = build_town()
    write_nuscenes(town, tmp_path / "a", seed=3)
    write_nuscenes(town, tmp_path / "b", seed=3)
    write_nuscenes(town, tmp_path / "c", seed=4)
    assert tree_digest(tmp_path / "a") == tree_digest(tmp_path / "b") != tree_digest(tmp_path / "c")


def test_counts_per_dataset(embedded_root):
    counts = {
        "nuscenes": sum(
            len(list(NuScenesAdapter(embedded_root / "nuscenes", split=s))) for s in ("mini_train", "mini_val")
        ),
        "argoverse1": sum(len(list(Argoverse1Adapter(embedded_root / "argoverse1", s))) for s in ("train", "val")),
        "argoverse2": sum(len(list(Argoverse2Adapter(embedded_root / "argoverse2", s))) for s in ("train", "val")),
    }
    print(counts)
    assert all(200 <= n <= 1000 for n in counts.values()), counts


def test_argoverse1_maps_load_both_cities(embedded_root):
    samples = list(Argoverse1Adapter(embedded_root / "argoverse1", "val"))
    assert {s.map_ref.name for s in samples} == {"PIT", "MIA"}
    for city in ("PIT", "MIA"):
        m = load_city_map(embedded_root / "argoverse1" / "map_files", city)
        assert len(m.lanes) > 100
        futures = np.concatenate([s.future_xy for s in samples if s.map_ref.name == city])
        assert m.drivable.contains(futures).mean() > 0.99


def test_nuscenes_map_expansion_opens_in_devkit(embedded_root):
    from nuscenes.map_expansion.map_api import NuScenesMap

    for name in ("singapore-onenorth", "singapore-hollandvillage", "singapore-queenstown", "boston-seaport"):
        nmap = NuScenesMap(dataroot=str(embedded_root / "nuscenes"), map_name=name)
        lane = nmap.lane[0]["token"]
        pts = np.asarray(nmap.discretize_lanes([lane], 1.0)[lane])
        assert len(pts) > 10
        assert nmap.get_closest_lane(pts[5, 0], pts[5, 1]) == lane


def test_multimodal_futures(embedded_root):
    """Agents at nearly the same place and heading end up in clearly different places."""
    samples = [s for split in ("train", "val") for s in Argoverse2Adapter(embedded_root / "argoverse2", split)]
    pos = np.stack([s.present_xy for s in samples])
    yaw = np.array([s.present_yaw for s in samples])
    ends = np.stack([s.to_agent(s.future_xy[-1]) for s in samples])
    close = (np.linalg.norm(pos[:, None] - pos[None], axis=-1) < 8.0) & (
        np.abs(np.angle(np.exp(1j * (yaw[:, None] - yaw[None])))) < 0.2
    )
    lateral_gap = np.abs(ends[:, None, 0] - ends[None, :, 0])
    assert (close & (lateral_gap > 15.0)).any()
