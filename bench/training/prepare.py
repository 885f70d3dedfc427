"""Before a run trains: every check on the user's input (`plan_run`), then the run's
config, trajectory set and feature caches (`prepare_run`).

With `inputs: streamed` the train split gets no feature cache: `training_datasets` draws its
items from the split's parsed-sample cache, which `prepare_run` writes.

Everything a user can get wrong is checked before the folder is created or anything is
cached: the --out location (never a dataroot, never a folder the suite did not mark as a
run), the stored config and checkpoint of a resumed run, the datasets and whether the train
split fills one batch, the backbone weights. This is the part of training that opens
datasets (`bench.datasets.open_dataset`).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from adapters.synthetic.generate import GENERATOR_VERSION
from bench.core.adapter import Adapter
from bench.core.errors import BenchError, DataFormatError, MissingDataError
from bench.core.jsonio import read_json_list, read_json_object
from bench.core.outputs import check_output_dir
from bench.core.registry import get_learned
from bench.core.typing import NDArrayAny
from bench.datasets import data_id, open_dataset
from bench.inputs.feature_cache import build_feature_cache
from bench.inputs.raster import Rasterizer, get_raster_config
from bench.inputs.shared_features import (
    build_record,
    ensure_shared_cache,
    feature_key,
    features_root,
    intact,
    onroad_rows,
    write_view,
)
from bench.inputs.streamed import StreamedInputs
from bench.inputs.trajsets import (
    TrajectorySet,
    build_trajectory_set,
    load_trajectory_set,
    save_trajectory_set,
)
from bench.training.distributed import Distributed, log_status
from bench.training.rundir import Checkpoint, RunDir, read_checkpoint, read_run_config, write_run_files
from methods.config import SetMethodConfig, TrainConfig
from methods.data import CachedFeatures, ShuffledTargets, StreamedFeatures
from methods.trunk import build_backbone, seeded_module, trunk_config

# What a training phase iterates: a feature cache, items drawn on the fly, or either with
# its futures shuffled (the broken-method control).
TrainingDataset = CachedFeatures | StreamedFeatures | ShuffledTargets


def _splits(config: TrainConfig, dataroot: str | Path | None) -> tuple[Any, Any]:
    """The adapters of the config's train split (train, else mini_train, when unset) and
    val split."""
    train = open_dataset(config.dataset, dataroot, config.train_split)
    if config.train_split is None:
        name = next((s for s in ("train", "mini_train") if s in train.available_splits()), None)
        if name is None:
            raise MissingDataError(
                "no train split here; set train_split in the config", dataset=config.dataset, path=train.dataroot
            )
        train = open_dataset(config.dataset, dataroot, name)
    val = open_dataset(config.dataset, dataroot, config.val_split)
    return train, val


def _require_first_sample(adapter: Adapter) -> Any:
    """The split's first sample; a split without samples is refused naming it."""
    first = next(iter(adapter), None)
    if first is None:
        raise MissingDataError(f"the {adapter.split} split has no samples", dataset=adapter.name, path=adapter.dataroot)
    return first


def train_indices(n: int, config: TrainConfig) -> NDArrayAny:
    """The samples of an n-sample split that training uses: a nested subset, the first
    ceil(f n) of one fixed permutation (seed 0), sorted, for `train_fraction` f."""
    if config.train_fraction >= 1:
        return np.arange(n)
    keep = max(1, int(np.ceil(config.train_fraction * n)))
    return np.sort(np.random.default_rng(0).permutation(n)[:keep])


def _check_enough_samples(train: Any, config: TrainConfig, world: int, needs_set: bool) -> None:
    """Refuse, before anything is cached, a train split too small for the config: fewer
    samples (after `train_fraction`) than one global batch, since each rank's
    DistributedSampler shard holds floor(n / world) samples and its loader drops the
    incomplete last batch, so an epoch would run nothing; or fewer fully observed futures
    than the `set_size` anchors the set is to have. Only as many samples are streamed as it
    takes to decide."""
    per_rank = config.batch_size // world
    enough = int((config.batch_size - 1) / config.train_fraction) + 2  # ceil(f * enough) >= batch_size
    anchors = config.set_size if isinstance(config, SetMethodConfig) and not config.set_file and config.set_size else 0
    n = full = 0
    for sample in train:
        n += 1
        full += int(bool(sample.future_valid.all()) and sample.future_xy.shape[0] == train.protocol.future_steps)
        if n >= enough and full >= anchors:
            break
    usable = len(train_indices(n, config))
    if usable // world < per_rank:
        fraction = f" ({usable} with train_fraction {config.train_fraction:g})" if config.train_fraction < 1 else ""
        ranks = f" over {world} processes" if world > 1 else ""
        raise MissingDataError(
            f"the {train.split} split has {n} training samples{fraction}, fewer than one batch of "
            f"batch_size {config.batch_size}{ranks}; lower batch_size or train on more data",
            dataset=train.name,
            path=train.dataroot,
        )
    if full < anchors:
        raise MissingDataError(
            f"the {train.split} split has {full} fully observed futures, fewer than the set_size "
            f"{anchors} anchors of config {config.name!r}; lower set_size",
            dataset=train.name,
            path=train.dataroot,
        )


@dataclass(frozen=True)
class RunPlan:
    """What `train_run` checked before touching the run folder (see `plan_run`).

    Attributes:
        train: the train split's adapter.
        val: the val split's adapter.
        head_cls: the learned method's head class.
        has_map: per role (`train`, `val`), whether its split has maps.
        trajectory_set: the run's set.npz, or the config's set_file, when there is one.
        resume_from: the checkpoint to resume from (`--resume` on a run that has one).
    """

    train: Any
    val: Any
    head_cls: Any
    has_map: dict[str, bool]
    trajectory_set: TrajectorySet | None
    resume_from: Checkpoint | None


def _protected_root(dataroot: str | Path | None) -> Path:
    """The dataroot a run folder must not overlap: the one given, or the embedded dataset's."""
    if dataroot is not None:
        return Path(dataroot)
    from adapters.synthetic.generate import default_dataroot

    return default_dataroot()


def plan_run(
    config: TrainConfig, run_dir: Path, dataroot: str | Path | None, resume: bool, ddp: Distributed
) -> RunPlan:
    """Every check that can fail on the user's input, before the run folder is created or
    anything is cached: the --out location, the stored config and checkpoint of a resumed
    run, the datasets and their sample counts, the set specification, the backbone weights."""
    run = RunDir(run_dir)
    check_output_dir(run_dir, "run", dataroots=[_protected_root(dataroot)])
    if not resume and run.checkpoint.is_file():
        raise BenchError(
            "run directory already has a checkpoint; pass --resume to continue it or use a new --out", path=run_dir
        )
    if run.config.exists() and read_run_config(run.config) != config:
        raise BenchError(
            "the run directory holds a different config; use a new --out or the same config", path=run.config
        )
    if config.batch_size % ddp.world:
        raise BenchError(f"batch_size {config.batch_size} must be divisible by the {ddp.world} processes")
    head_cls = get_learned(config.method)
    train, val = _splits(config, dataroot)
    has_map = {
        "train": _require_first_sample(train).map_ref is not None,
        "val": _require_first_sample(val).map_ref is not None,
    }
    _check_enough_samples(train, config, ddp.world, head_cls.needs_set)
    if not has_map["train"] and (config.offroad_lambda > 0 or config.map_only_epochs):
        raise MissingDataError(
            f"config {config.name!r} uses the off-road loss, which needs maps, and the {train.split} split has none",
            dataset=train.name,
            path=train.dataroot,
        )
    if config.backbone_weights:  # read and fit the file now, not after an hour of caching
        seeded_module(lambda: build_backbone(trunk_config(config)), config.seed)
    trajectory_set = None
    if isinstance(config, SetMethodConfig):
        if run.trajectory_set.exists():
            trajectory_set = load_trajectory_set(run.trajectory_set, train.protocol)
        elif config.set_file:
            trajectory_set = load_trajectory_set(config.set_file, train.protocol)
    resume_from = read_checkpoint(run.checkpoint) if resume and run.checkpoint.exists() else None
    return RunPlan(train, val, head_cls, has_map, trajectory_set, resume_from)


def prepare_run(config: TrainConfig, run_dir: Path, plan: RunPlan, ddp: Distributed) -> TrajectorySet | None:
    """Config, trajectory set and feature caches of a run (built by rank 0, reused on
    resume); returns the set as stored in set.npz (float32)."""
    train, val, head_cls = plan.train, plan.val, plan.head_cls
    run = RunDir(run_dir)
    ts_opt: TrajectorySet | None = None
    if ddp.main:
        meta = {
            "dataset": config.dataset,
            "dataroot": str(train.dataroot),
            "train_split": train.split,
            "val_split": val.split,
            "protocol": train.protocol.name,
        }
        write_run_files(run, config, meta)
        if isinstance(config, SetMethodConfig) and not run.trajectory_set.is_file():
            ts = plan.trajectory_set
            if ts is None:
                log_status(f"building the trajectory set from {train.name}/{train.split} futures", ddp)
                try:
                    ts = build_trajectory_set(
                        train.samples(), train.protocol, dataset=train.name, **config.set_build_options()
                    )
                except ValueError as exc:  # e.g. more anchors asked for than there are futures
                    raise BenchError(
                        f"cannot build the trajectory set of config {config.name!r}: {exc}", dataset=train.name
                    ) from None
            save_trajectory_set(ts, run.trajectory_set)
        ts_opt = load_trajectory_set(run.trajectory_set, train.protocol) if head_cls.needs_set else None
        if config.inputs == "streamed":  # the train items are drawn from its parsed-sample cache
            log_status(f"reading {train.name}/{train.split} into its parsed-sample cache", ddp)
            train.sample_cache_folder()
        for split, adapter in (("train", train), ("val", val)):
            if split == "train" and config.inputs == "streamed":
                continue
            for variant in ("", "_maponly"):
                if variant and (split == "val" or config.map_only_epochs == 0):
                    continue
                folder = run.features(split, variant)
                if intact_feature_cache(folder):
                    continue
                log_status(f"caching {adapter.name}/{adapter.split} features{variant} into {folder}", ddp)
                cache_features(config, folder, adapter, ts_opt if plan.has_map[split] else None, variant)
    ddp.barrier()
    if head_cls.needs_set and ts_opt is None:  # ranks other than 0 read what rank 0 wrote
        ts_opt = load_trajectory_set(run.trajectory_set, train.protocol)
    return ts_opt


def split_identity(adapter: Adapter) -> dict[str, Any]:
    """What names a split's data for a shared feature cache: dataset, split, protocol, the
    resolved dataroot, the scene ids (`bench.datasets.data_id`) and the embedded generator's
    version (a regenerated embedded dataset at the same path is other data)."""
    return {
        "dataset": adapter.name,
        "split": adapter.split,
        "protocol": adapter.protocol.name,
        "dataroot": str(Path(adapter.dataroot).expanduser().resolve()),
        "scenes": data_id(adapter, adapter.dataroot),
        "generator_version": GENERATOR_VERSION,
    }


def shared_features_folder(config: TrainConfig, adapter: Adapter, variant: str = "") -> Path:
    """The shared feature cache of the split of `adapter` as a run of `config` reads it
    (`bench.inputs.shared_features`): `$TRAJSET_BENCH_CACHE/features/<dataset>-<split><variant>-<key>`."""
    raster = get_raster_config(config.raster, draw_agents=variant != "_maponly")
    key = feature_key(split_identity(adapter), raster, adapter.protocol.future_steps)
    return features_root() / f"{adapter.name}-{adapter.split}{variant}-{key}"


def cache_features(
    config: TrainConfig, folder: Path, adapter: Adapter, trajectory_set: TrajectorySet | None, variant: str = ""
) -> None:
    """Give the run of `config` its feature cache `folder` of the split of `adapter`: the
    shared cache of its inputs (`shared_features_folder`; rendered with the config's raster
    preset, agents drawn but for the `_maponly` variant, when no process has yet), and the
    run's view over it with off-road labels against `trajectory_set` where the split has maps."""
    raster = get_raster_config(config.raster, draw_agents=variant != "_maponly")
    has_map = _require_first_sample(adapter).map_ref is not None
    shared = shared_features_folder(config, adapter, variant)

    def build(out: Path) -> None:
        build_feature_cache(
            adapter.samples(),
            out,
            rasterizer=Rasterizer(raster, adapter.load_map),
            future_steps=adapter.protocol.future_steps,
            provenance={
                "dataset": adapter.name,
                "split": adapter.split,
                "protocol": adapter.protocol.name,
                "built": build_record(),
            },
        )

    # a damaged view was noted already (intact_feature_cache); its shared cache then fails quietly
    ensure_shared_cache(shared, build, note=not folder.exists())
    if trajectory_set is not None and has_map:
        keys = read_json_list(shared / "keys.json", str, what="feature-cache sample keys")
        labels = onroad_rows(adapter.samples(), adapter.drivable_raster, trajectory_set.trajectories, keys)
        write_view(folder, shared, labels=labels, set_meta=trajectory_set.metadata())
    else:
        write_view(folder, shared)


def intact_feature_cache(folder: Path) -> bool:
    """Whether `folder` holds a complete feature cache that passes its checks (metadata,
    sizes, content digests; through a view's links, its shared cache's too). A damaged one is
    noticed on one line and counts as absent: the caller rebuilds it, so no number is
    computed from it."""
    return intact(folder, note=True)


def repair_features(run_dir: Path, split: str) -> None:
    """Rebuild the `split` (`train` or `val`) feature cache of the finished run in `run_dir`
    when it is missing or damaged (`intact_feature_cache`), from the data the run recorded
    (run.json: dataroot and split) and its trajectory set: the evaluation of a run never
    reads a changed cache."""
    run = RunDir(run_dir)
    folder = run.features(split)
    if intact_feature_cache(folder):
        return
    config = read_run_config(run.config)
    meta = read_json_object(run.meta, what="run metadata")
    split_name = meta.get(f"{split}_split")
    if not isinstance(split_name, str) or not isinstance(meta.get("dataroot"), str):
        raise DataFormatError(f"run metadata lacks the dataroot or the {split} split to rebuild from", path=run.meta)
    adapter = open_dataset(config.dataset, meta["dataroot"], split_name)
    ts = load_trajectory_set(run.trajectory_set, adapter.protocol) if run.trajectory_set.is_file() else None
    cache_features(config, folder, adapter, ts)


def training_datasets(
    config: TrainConfig, run_dir: Path, plan: RunPlan, trajectory_set: TrajectorySet | None
) -> dict[str, TrainingDataset]:
    """The datasets of the run's training phases: `train`, and `pretrain` (map-only rasters)
    when the config pretrains. `cached` inputs read the feature caches `prepare_run` built;
    `streamed` inputs draw the same items from the train split's parsed-sample cache, with
    off-road labels against `trajectory_set` where the split has maps; `shuffle_targets`
    gives each training item another item's future (`ShuffledTargets`). A streamed split's
    first item is drawn here, so a split that cannot be drawn (no map files) fails before
    training, naming the problem, rather than in a DataLoader worker."""
    datasets = _phase_datasets(config, run_dir, plan, trajectory_set)
    if config.shuffle_targets:
        datasets["train"] = ShuffledTargets(datasets["train"], config.seed)
    return datasets


def _phase_datasets(
    config: TrainConfig, run_dir: Path, plan: RunPlan, trajectory_set: TrajectorySet | None
) -> dict[str, TrainingDataset]:
    run = RunDir(run_dir)
    if config.inputs == "cached":
        datasets: dict[str, TrainingDataset] = {"train": CachedFeatures(run.features("train"))}
        if config.map_only_epochs:
            datasets["pretrain"] = CachedFeatures(run.features("train", "_maponly"))
        return datasets
    train = plan.train
    folder = train.sample_cache_folder()
    has_map = plan.has_map["train"]

    def inputs(draw_agents: bool) -> StreamedInputs:
        return StreamedInputs(
            folder,
            get_raster_config(config.raster, draw_agents=draw_agents),
            train.load_map,
            future_steps=train.protocol.future_steps,
            drivable=train.drivable_raster if has_map else None,
            set_xy=trajectory_set.trajectories if trajectory_set is not None and has_map else None,
        )

    inputs(True).features(0)  # a probe, dropped with its canvases: each worker builds its own
    streamed: dict[str, TrainingDataset] = {"train": StreamedFeatures(inputs(True))}
    if config.map_only_epochs:
        streamed["pretrain"] = StreamedFeatures(inputs(False))
    return streamed
