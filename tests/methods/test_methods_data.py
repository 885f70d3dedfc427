"""The torch DataLoader over a feature cache: worker processes, seeded order, normalisation."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch


@pytest.fixture(scope="module")
def feature_dir(embedded_root, tmp_path_factory):
    from bench.cli.main import main

    out = tmp_path_factory.mktemp("features")
    assert main(["sets", "build", "--dataset", "argoverse1", "--epsilon", "2", "--out", str(out / "set.npz")]) == 0
    assert (
        main(
            [
                "features",
                "build",
                "--dataset",
                "argoverse1",
                "--split",
                "val",
                "--preset",
                "cpu",
                "--set",
                str(out / "set.npz"),
                "--out",
                str(out / "val"),
            ]
        )
        == 0
    )
    return out / "val"


def test_loader_with_workers_matches_single_process(feature_dir):
    from methods.data import IMAGENET_MEAN, IMAGENET_STD, CachedFeatures, make_loader, normalise_images

    ds = CachedFeatures(feature_dir)
    meta = json.loads((feature_dir / "meta.json").read_text())
    assert len(ds) == meta["count"] == 100 and meta["raster"]["name"] == "cpu" and meta["split"] == "val"

    def run(workers):
        return [b for b in make_loader(ds, batch_size=16, shuffle=True, seed=3, workers=workers)]

    single, multi = run(0), run(2)
    assert [b["index"].tolist() for b in single] == [b["index"].tolist() for b in multi]
    assert all(
        torch.equal(a["image"], b["image"]) and torch.equal(a["onroad"], b["onroad"])
        for a, b in zip(single, multi, strict=True)
    )
    assert sorted(i for b in single for i in b["index"].tolist()) == list(range(100))
    item = ds[0]
    assert item["image"].dtype == torch.uint8 and single[0]["image"].dtype == torch.uint8  # workers ship uint8
    assert torch.equal(item["image"].permute(1, 2, 0), torch.from_numpy(np.array(ds.cache.rasters[0])))
    raw = np.array(ds.cache.rasters[0], dtype=np.float32) / 255.0
    back = normalise_images(item["image"]).permute(1, 2, 0).numpy() * np.array(IMAGENET_STD) + np.array(IMAGENET_MEAN)
    assert np.allclose(back, raw, atol=1e-5) and item["onroad"].shape[0] == meta["set"]["size"]
    other = [b["index"].tolist() for b in make_loader(ds, batch_size=16, shuffle=True, seed=3, epoch=1)]
    assert other != [b["index"].tolist() for b in single]  # a new epoch, a new order


def test_image_tensor_is_the_torch_normalisation_bit_for_bit():
    """The model input equals the torch steps it replaces (uint8 -> float32, / 255, - mean,
    / std), exactly, for every uint8 value in every channel."""
    from methods.data import IMAGENET_MEAN, IMAGENET_STD, image_tensor

    raster = np.stack([np.arange(256, dtype=np.uint8)] * 3, axis=-1)[::-1].reshape(16, 16, 3)
    raster[..., 1] = np.roll(raster[..., 1], 7)  # the channels differ, so a mixed-up channel shows
    reference = torch.from_numpy(raster.copy()).permute(2, 0, 1).float().div_(255.0)
    reference = (reference - torch.tensor(IMAGENET_MEAN).view(3, 1, 1)) / torch.tensor(IMAGENET_STD).view(3, 1, 1)
    got = image_tensor(raster)
    assert got.dtype == torch.float32 and got.shape == (3, 16, 16)
    assert torch.equal(got, reference)


def test_batch_normalisation_is_the_per_item_one_bit_for_bit():
    """A collated uint8 batch normalised once (the CPU's `cv2.LUT` path and the torch
    indexing an accelerator uses) equals each raster's `image_tensor` stacked, exactly."""
    from methods.data import image_tensor, model_batch, normalise_images, normalise_images_torch, raster_tensor

    rasters = np.random.default_rng(4).integers(0, 256, (5, 24, 20, 3), dtype=np.uint8)
    rasters[0, :16, :16] = np.arange(256, dtype=np.uint8).reshape(16, 16, 1)  # every value, every channel
    reference = torch.stack([image_tensor(r) for r in rasters])
    batch = torch.stack([raster_tensor(r) for r in rasters])
    assert batch.dtype == torch.uint8 and batch.shape == (5, 3, 24, 20)
    for got in (normalise_images(batch), normalise_images_torch(batch), model_batch({"image": batch})["image"]):
        assert got.dtype == torch.float32 and got.shape == reference.shape and torch.equal(got, reference)
    assert torch.equal(normalise_images(batch[2]), reference[2])
    with pytest.raises(ValueError, match="uint8"):
        normalise_images(reference)
    with pytest.raises(ValueError, match="uint8"):
        raster_tensor(rasters[0].astype(np.float32))


def _streamed(feature_dir, split="val", **raster_overrides):
    from bench.datasets import open_dataset
    from bench.inputs.raster import get_raster_config
    from bench.inputs.streamed import StreamedInputs
    from bench.inputs.trajsets import load_trajectory_set
    from methods.data import StreamedFeatures

    adapter = open_dataset("argoverse1", None, split)
    ts = load_trajectory_set(feature_dir.parent / "set.npz", adapter.protocol)
    inputs = StreamedInputs(
        adapter.sample_cache_folder(),
        get_raster_config("cpu", **raster_overrides),
        adapter.load_map,
        future_steps=adapter.protocol.future_steps,
        drivable=adapter.drivable_raster,
        set_xy=ts.trajectories,
    )
    return StreamedFeatures(inputs)


def test_streamed_items_are_the_cached_items_bit_for_bit(feature_dir):
    """Drawn on the fly in 2 worker processes, every item equals the feature cache's (built by
    `features build` from the same split, raster preset and set): every tensor, bit for bit."""
    from methods.data import CachedFeatures, make_loader

    cached, streamed = CachedFeatures(feature_dir), _streamed(feature_dir)
    assert len(streamed) == len(cached) == 100 and streamed.onroad_size == cached.onroad_size > 0

    def batches(ds, workers):
        return list(make_loader(ds, batch_size=16, shuffle=True, seed=5, workers=workers))

    for a, b in zip(batches(cached, 0), batches(streamed, 2), strict=True):
        assert a.keys() == b.keys()
        for k in a:
            assert a[k].dtype == b[k].dtype and torch.equal(a[k], b[k]), k
    subset = type(streamed)(streamed.inputs, np.array([7, 3]))
    assert [int(subset[j]["index"]) for j in range(2)] == [7, 3]
    assert torch.equal(subset[0]["image"], cached[7]["image"])


def test_streamed_map_only_rasters_differ_from_the_full_ones(feature_dir):
    """The map-only variant (pretraining: no agents) is a raster option, drawn as asked."""
    full, maponly = _streamed(feature_dir), _streamed(feature_dir, draw_agents=False)
    a, b = full[0], maponly[0]
    assert not torch.equal(a["image"], b["image"]) and torch.equal(a["onroad"], b["onroad"])


def test_shuffled_targets_gives_each_item_another_items_future(feature_dir):
    """The broken-method control: scenes keep their images and states, futures are permuted
    (the same multiset, fixed by the seed), and a subset keeps each item's assigned future."""
    from methods.data import CachedFeatures, ShuffledTargets

    base = CachedFeatures(feature_dir)
    shuffled = ShuffledTargets(base, seed=0)
    n = len(base)
    assert len(shuffled) == n and shuffled.onroad_size == base.onroad_size
    futures = np.stack([base[i]["future"].numpy() for i in range(n)])
    given = np.stack([shuffled[i]["future"].numpy() for i in range(n)])
    assert np.array_equal(shuffled[3]["image"].numpy(), base[3]["image"].numpy())
    assert int(shuffled[3]["index"]) == int(base[3]["index"])
    assert sorted(map(bytes, given)) == sorted(map(bytes, futures))  # a permutation of the futures
    assert np.mean([np.array_equal(g, f) for g, f in zip(given, futures, strict=True)]) < 0.1
    again = ShuffledTargets(base, seed=0)
    assert np.array_equal(again[5]["future"].numpy(), given[5])
    assert not np.array_equal(ShuffledTargets(base, seed=1).source, shuffled.source)
    part = shuffled.subset(np.array([7, 2]))
    assert np.array_equal(part[0]["future"].numpy(), given[7]) and np.array_equal(part[1]["future"].numpy(), given[2])
