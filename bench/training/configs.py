"""The named training configs (`train --config NAME`, the rows of the paper's tables): the
CPU ones that train the embedded default in seconds, and the paper's (SPEC 7.2), and
`load_config`, which reads a named config or a config file with overrides.

The config contract itself (`TrainConfig`, `SetMethodConfig`, field checks) lives in
`methods.config`, below the methods that declare their own config classes on it.

Paper settings (SPEC 7.2): 20 epochs, global batch 32, lr 1e-3 x 0.9 per epoch, SGD with
momentum 0.9 and weight decay 5e-4 (the paper names no optimizer; a co-author's CoverNet
recipe), ResNet-50 at 0.25 m/px 400 x 400. CPU configs shrink the image, backbone and
hidden layer so the embedded default trains in seconds; they use Adam, which converges in
few epochs, and say so.
"""

from __future__ import annotations

from dataclasses import replace
from functools import cache
from pathlib import Path
from typing import Any, Final

from bench.core.errors import DataFormatError, MissingDataError, UnknownNameError
from bench.core.jsonio import read_json_object
from methods.config import IMAGENET_WEIGHTS, ConfigFieldError, TrainConfig, config_from_dict, make_config, option_name

# The paper: "a ResNet-50 backbone with pretrained ImageNet weights" (torchvision's model
# zoo); every paper config is `paper_base(method)` with its data and set replaced.
PAPER_SETTINGS: Final[dict[str, Any]] = dict(
    raster="paper",
    backbone="resnet50",
    backbone_weights=IMAGENET_WEIGHTS,
    hidden=4096,
    epochs=20,
    batch_size=32,
    lr=1e-3,
    lr_decay=0.9,
    optimizer="sgd",
    momentum=0.9,
    weight_decay=5e-4,
    workers=4,
    inputs="streamed",  # Argoverse train's raw raster cache would be ~99 GB
)
# The paper builds Argoverse sets from 60,000 training futures, nuScenes sets from all of them.
PAPER_ARGOVERSE_SET_FUTURES: Final = 60_000
# The paper's data per dataset, as config fields: nuScenes trains on `train` and evaluates on
# `val` (the prediction challenge's splits); Argoverse sets come from PAPER_ARGOVERSE_SET_FUTURES.
PAPER_SPLITS: Final[dict[str, dict[str, str]]] = {"nuscenes": {"train_split": "train", "val_split": "val"}}
PAPER_SET_FUTURES: Final[dict[str, int]] = {"argoverse1": PAPER_ARGOVERSE_SET_FUTURES}


def paper_base(method: str) -> TrainConfig:
    """The paper's training settings (`PAPER_SETTINGS`) on the method's defaults."""
    return replace(make_config(method, name=f"{method}_paper"), **PAPER_SETTINGS)


def paper_config(method: str, dataset: str, name: str | None = None, **fields_: Any) -> TrainConfig:
    """`paper_base(method)` on `dataset`: nuScenes trains on `train` and evaluates on `val`,
    and an Argoverse set is built from `PAPER_ARGOVERSE_SET_FUTURES` training futures."""
    base = paper_base(method)
    data: dict[str, Any] = {"dataset": dataset, **PAPER_SPLITS.get(dataset, {})}
    if base.needs_set and dataset in PAPER_SET_FUTURES:
        data["set_max_samples"] = PAPER_SET_FUTURES[dataset]
    return replace(base, name=name or f"{method}_paper_{dataset}", **data, **fields_)


@cache
def named_configs() -> dict[str, TrainConfig]:
    """The named configs (`train --config NAME`): CPU ones that train the embedded default in
    seconds, and the paper's."""
    configs = (
        make_config("covernet", name="covernet_cpu"),
        make_config("covernet", name="covernet_offroad_cpu", offroad_lambda=1.0),
        make_config("covernet", name="covernet_wce_cpu", ce_weighting="wce_max", wce_tau_m=3.0),
        make_config("multipath", name="multipath_cpu"),
        make_config("mtp", name="mtp_cpu"),
        paper_config("covernet", "argoverse1", "covernet_paper_argoverse_eps2"),
        paper_config("covernet", "argoverse1", "covernet_offroad_paper_argoverse_eps2", offroad_lambda=1.0),
        paper_config("covernet", "nuscenes", "covernet_paper_nuscenes_eps2"),
        paper_config("multipath", "argoverse1", "multipath_paper_argoverse_64", set_size=64),
        paper_config("mtp", "nuscenes", "mtp_paper_nuscenes"),
    )
    return {c.name: c for c in configs}


def load_config(name_or_file: str, **overrides: Any) -> TrainConfig:
    """A named config or a JSON file (an object of TrainConfig fields), with field
    overrides from the command line (None values are ignored)."""
    path = Path(name_or_file)
    source: Path | None = None
    named = named_configs()
    if name_or_file in named:
        base = named[name_or_file]
    elif path.suffix == ".json" or path.exists():
        if not path.exists():
            raise MissingDataError("config file does not exist", path=path)
        source = path
        base = config_from_dict(read_json_object(path, what="config file"), source=path)
    else:
        raise UnknownNameError(f"unknown config {name_or_file!r}; named configs: {', '.join(named)}")
    clean = {k: v for k, v in overrides.items() if v is not None}
    try:
        return replace(base, **clean)
    except ConfigFieldError as exc:
        if exc.field in clean:
            raise DataFormatError(f"{option_name(exc.field)} {exc.problem}") from None
        raise DataFormatError(f"config field {exc.field!r} {exc.problem}", path=source) from None
