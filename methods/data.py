"""torch access to model inputs: a Dataset over a feature cache's memory-mapped arrays
(`CachedFeatures`), one that draws the same items on the fly from a split's parsed-sample
cache (`StreamedFeatures`, no raster cache), and a seeded DataLoader (workers, optional
DistributedSampler) for training and evaluation."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Final

import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset, DistributedSampler, Sampler

from bench.core.typing import NDArrayAny
from bench.inputs.feature_cache import FeatureCache
from bench.inputs.streamed import StreamedInputs

# ImageNet statistics (SPEC 2.3: divide by 255, then normalise as the pretrained weights expect)
IMAGENET_MEAN: Final = (0.485, 0.456, 0.406)
IMAGENET_STD: Final = (0.229, 0.224, 0.225)


_MEAN: Final = np.asarray(IMAGENET_MEAN, dtype=np.float32)
_STD: Final = np.asarray(IMAGENET_STD, dtype=np.float32)


def _normalisation_luts() -> NDArrayAny:
    """(3, 1, 256) float32: channel c's model input for each uint8 value, computed with the
    float32 steps of the definition (/ 255, - mean, / std), so a lookup gives those values."""
    values = np.arange(256, dtype=np.float32) / np.float32(255.0)
    return np.ascontiguousarray(((values[:, None] - _MEAN) / _STD).T.reshape(3, 1, 256))


_LUTS: Final = _normalisation_luts()


def raster_tensor(raster: NDArrayAny) -> torch.Tensor:
    """A (H, W, 3) uint8 RGB raster as a (3, H, W) uint8 tensor owning a contiguous copy:
    the `image` of a dataset item, which a DataLoader worker ships at a quarter of the
    float32 model input's bytes; `normalise_images` makes it the model input after collation.

    One `cv2.split` (the channel-planar copy, on uint8 rather than on float32)."""
    import cv2

    image = np.asarray(raster)
    if image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] != 3:
        raise ValueError(f"raster_tensor: expected an (H, W, 3) uint8 raster, got {image.dtype} {image.shape}")
    out = np.empty((3, image.shape[0], image.shape[1]), np.uint8)
    for c, channel in enumerate(cv2.split(np.ascontiguousarray(image))):
        out[c] = channel
    return torch.from_numpy(out)


def normalise_images(images: torch.Tensor) -> torch.Tensor:
    """(B, 3, H, W) or (3, H, W) uint8 RGB images as the float32 model input, on their device:
    divided by 255, then normalised with the ImageNet statistics (training, evaluation and
    prediction all use this, once per collated batch).

    A table lookup per channel: the same values, bit for bit, as those steps in float32 (each
    output depends on one uint8 value, and the table holds the steps' results for all 256).
    On the CPU one `cv2.LUT` per image plane into the batch's float32 array, about ten times
    faster than the three elementwise passes (torch's intra-op threads cost more than they
    give here on a busy machine); on an accelerator the same table indexed by torch there,
    so only the uint8 bytes cross the bus."""
    if images.dtype != torch.uint8 or images.ndim not in (3, 4) or images.shape[-3] != 3:
        raise ValueError(
            f"normalise_images: expected (B, 3, H, W) or (3, H, W) uint8 images, got {images.dtype} "
            f"{tuple(images.shape)}"
        )
    if images.device.type != "cpu":
        return normalise_images_torch(images)
    import cv2

    planes = images.reshape(-1, 3, *images.shape[-2:]).numpy()
    out = np.empty(planes.shape, np.float32)
    for b in range(planes.shape[0]):
        for c in range(3):
            cv2.LUT(planes[b, c], _LUTS[c], dst=out[b, c])
    return torch.from_numpy(out.reshape(images.shape))


def normalise_images_torch(images: torch.Tensor) -> torch.Tensor:
    """`normalise_images` by torch indexing into the same table, on the images' device
    (its path off the CPU; on the CPU too, for the tests)."""
    table = torch.from_numpy(_LUTS.reshape(3, 256)).to(images.device)
    channel = torch.arange(3, device=images.device).view(3, 1, 1)
    return table[channel, images.long()]


def image_tensor(raster: NDArrayAny) -> torch.Tensor:
    """A (H, W, 3) uint8 RGB raster as the (3, H, W) float32 model input (one sample's
    `normalise_images(raster_tensor(raster))`)."""
    return normalise_images(raster_tensor(raster))


def feature_item(
    index: int,
    raster: NDArrayAny,
    state: NDArrayAny,
    future: NDArrayAny,
    future_valid: NDArrayAny,
    onroad: NDArrayAny | None,
) -> dict[str, torch.Tensor]:
    """The training item of one sample's features (see `CachedFeatures`); each tensor owns
    a copy of its values."""
    out = {
        "image": raster_tensor(raster),
        "state": torch.from_numpy(np.array(state, dtype=np.float32)),
        "future": torch.from_numpy(np.array(future, dtype=np.float32)),
        "future_valid": torch.from_numpy(np.array(future_valid).astype(bool)),
        "index": torch.tensor(index),
    }
    if onroad is not None:
        out["onroad"] = torch.from_numpy(np.array(onroad).astype(np.float32))
    return out


def model_batch(batch: dict[str, torch.Tensor], device: torch.device | str = "cpu") -> dict[str, torch.Tensor]:
    """A collated batch of items on `device` (non-blocking copies: from pinned memory when the
    loader pins), its `image` the float32 model input (`normalise_images`, applied once to the
    whole batch after the uint8 images moved), channels_last on a GPU."""
    out = {k: v.to(device, non_blocking=True) for k, v in batch.items()}
    out["image"] = normalise_images(out["image"])
    if torch.device(device).type == "cuda":
        out["image"] = out["image"].contiguous(memory_format=torch.channels_last)
    return out


class CachedFeatures(Dataset[dict[str, torch.Tensor]]):
    """Items of a feature cache as tensors.

    Each item: `image` (3, H, W) uint8 RGB (`model_batch` normalises a collated batch),
    `state` (3,) speed / acceleration / yaw rate, `future` (T, 2) agent-frame metres, `future_valid` (T,) bool, `index` (),
    and `onroad` (K,) float32 when the cache has labels. The memory maps are opened lazily
    in each worker process.
    """

    def __init__(self, folder: Path | str, indices: NDArrayAny | None = None, *, verified: bool = False) -> None:
        self.folder = Path(folder)
        self._cache: FeatureCache | None = None
        self._verified = verified  # the digests were checked by this process already
        n = len(self.cache)
        self.indices = np.arange(n) if indices is None else np.asarray(indices, dtype=np.int64)

    @property
    def cache(self) -> FeatureCache:
        """The memory-mapped cache (opened on first use in this process; its content digests
        are checked once, where the dataset is made, not again in every worker)."""
        if self._cache is None:
            self._cache = FeatureCache(self.folder, verify=not self._verified)
            self._verified = True
        return self._cache

    def __getstate__(self) -> dict[str, Any]:
        state = dict(self.__dict__)
        state["_cache"] = None  # memory maps do not cross process boundaries
        return state

    def __len__(self) -> int:
        return int(self.indices.shape[0])

    def subset(self, indices: NDArrayAny) -> CachedFeatures:
        """The items at positions `indices` of this dataset, in that order (torch's `Subset`,
        with the indices in one array rather than a list of ints a worker touches one by one)."""
        return CachedFeatures(self.folder, self.indices[np.asarray(indices, dtype=np.int64)], verified=self._verified)

    @property
    def onroad_size(self) -> int | None:
        """K, the number of on-road labels an item has, or None when the cache has none."""
        labels = self.cache.onroad
        return None if labels is None else int(labels.shape[1])

    def __getitem__(self, item: int) -> dict[str, torch.Tensor]:
        i = int(self.indices[item])
        c = self.cache
        onroad = None if c.onroad is None else c.onroad[i]
        return feature_item(i, c.rasters[i], c.states[i], c.futures[i], c.future_valid[i], onroad)


class StreamedFeatures(Dataset[dict[str, torch.Tensor]]):
    """The items of `CachedFeatures`, drawn on the fly: the same tensors, bit for bit, as a
    feature cache built from the same samples with the same raster, set and drivable maps.

    `inputs` (`bench.inputs.streamed.StreamedInputs`) reads each sample from the split's
    parsed-sample cache and renders it in the process asking (each DataLoader worker builds
    its own map canvases); `indices` selects and orders the samples (all by default), and
    an item's `index` is the sample's position in the split, as a cache's is.
    """

    def __init__(self, inputs: StreamedInputs, indices: NDArrayAny | None = None) -> None:
        self.inputs = inputs
        n = len(inputs)
        self.indices = np.arange(n) if indices is None else np.asarray(indices, dtype=np.int64)
        if len(self.indices) and not (self.indices.min() >= 0 and self.indices.max() < n):
            raise IndexError(f"StreamedFeatures: indices outside the split's {n} samples")

    def subset(self, indices: NDArrayAny) -> StreamedFeatures:
        """The items at positions `indices` of this dataset, in that order (see `CachedFeatures.subset`)."""
        return StreamedFeatures(self.inputs, self.indices[np.asarray(indices, dtype=np.int64)])

    @property
    def onroad_size(self) -> int | None:
        """K, the number of on-road labels an item has, or None without a set."""
        return self.inputs.onroad_size

    def __len__(self) -> int:
        return int(self.indices.shape[0])

    def __getitem__(self, item: int) -> dict[str, torch.Tensor]:
        i = int(self.indices[item])
        f = self.inputs.features(i)
        return feature_item(i, f.raster, f.state, f.future, f.future_valid, f.onroad)


class ShuffledTargets(Dataset[dict[str, torch.Tensor]]):
    """A control: `base`'s items, each with the `future` and `future_valid` of another item
    (a permutation of `base` seeded by `seed`, fixed for the whole run), so no relation
    between a scene and its future is left to learn (`TrainConfig.shuffle_targets`)."""

    def __init__(
        self, base: CachedFeatures | StreamedFeatures | ShuffledTargets, seed: int, positions: NDArrayAny | None = None
    ) -> None:
        self.base = base
        self.seed = seed
        self.source = np.random.default_rng(seed).permutation(len(base))
        self.positions = np.arange(len(base)) if positions is None else np.asarray(positions, dtype=np.int64)

    def __len__(self) -> int:
        return int(self.positions.shape[0])

    def subset(self, indices: NDArrayAny) -> ShuffledTargets:
        """The items at positions `indices`, each keeping the future it was given."""
        return ShuffledTargets(self.base, self.seed, self.positions[np.asarray(indices, dtype=np.int64)])

    @property
    def onroad_size(self) -> int | None:
        """K, as `base` has it (on-road labels belong to the scene, and stay with it)."""
        return self.base.onroad_size

    def __getitem__(self, item: int) -> dict[str, torch.Tensor]:
        i = int(self.positions[item])
        out = self.base[i]
        other = self.base[int(self.source[i])]
        out["future"], out["future_valid"] = other["future"], other["future_valid"]
        return out


def make_loader(
    dataset: Dataset[dict[str, torch.Tensor]],
    *,
    batch_size: int,
    shuffle: bool,
    seed: int,
    workers: int = 0,
    sampler: Sampler[int] | None = None,
    epoch: int = 0,
    drop_last: bool = False,
    pin_memory: bool = False,
) -> DataLoader[dict[str, torch.Tensor]]:
    """A DataLoader whose order depends only on (seed, epoch) (and the sampler's rank).
    Items are deterministic functions of the cache, so workers need no seeding. Batches hold
    uint8 images (`model_batch` makes them model inputs); `pin_memory` pins them for a
    non-blocking copy to a GPU (a thread's copy of every batch, wasted without one)."""
    generator = torch.Generator().manual_seed(seed * 1_000_003 + epoch)
    return DataLoader(
        dataset,
        batch_size=batch_size,
        shuffle=shuffle and sampler is None,
        sampler=sampler,
        num_workers=workers,
        generator=generator,
        persistent_workers=False,
        pin_memory=pin_memory,
        drop_last=drop_last,
    )


def epoch_loader(
    dataset: Dataset[dict[str, torch.Tensor]],
    *,
    batch_size: int,
    seed: int,
    workers: int,
    epoch: int,
    world: int = 1,
    rank: int = 0,
    pin_memory: bool = False,
) -> DataLoader[dict[str, torch.Tensor]]:
    """The loader a training epoch iterates: this rank's shuffled DistributedSampler shard
    (whole batches only) of `dataset` for (seed, epoch), in `make_loader`."""
    sampler: DistributedSampler[Any] = DistributedSampler(
        dataset, num_replicas=world, rank=rank, shuffle=True, seed=seed, drop_last=True
    )
    sampler.set_epoch(epoch)
    return make_loader(
        dataset,
        batch_size=batch_size,
        shuffle=False,
        seed=seed,
        workers=workers,
        sampler=sampler,
        epoch=epoch,
        drop_last=True,
        pin_memory=pin_memory,
    )
