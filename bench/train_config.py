"""Typed training configs, stored with every run, and the named ones.

Paper settings (SPEC 7.2): 20 epochs, global batch 32, lr 1e-3 x 0.9 per epoch, SGD with
momentum 0.9 and weight decay 5e-4 (the paper names no optimizer; a co-author's CoverNet
recipe), ResNet-50 at 0.25 m/px 400 x 400. CPU configs shrink the image, backbone and
hidden layer so the embedded default trains in seconds; they use Adam, which converges in
few epochs, and say so.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path
from typing import Any, Final

from bench.errors import DataFormatError, MissingDataError, UnknownNameError

CE_WEIGHTINGS: Final = ("none", "wce_max", "wce_mean", "avoid_nearby")


@dataclass(frozen=True)
class TrainConfig:
    """One training run.

    Attributes:
        name: config name.
        method: learned-method registry key (`covernet`, `multipath`, `mtp`).
        dataset, train_split, val_split: data (splits default to the dataset's train / val).
        train_fraction: nested seeded subset of the training samples (the pretraining figure).
        raster: raster preset (`paper`, `paper_narrow`, `cpu`, `devkit`).
        set_epsilon_m / set_size / set_method / set_max_samples / set_file: the trajectory
            set, built from the training futures unless `set_file` names one.
        backbone, hidden, backbone_weights: the trunk (methods.trunk.TrunkConfig).
        epochs, batch_size (global), lr, lr_decay (per epoch), optimizer (`sgd`, `adam`),
            momentum, weight_decay.
        offroad_lambda, offroad_reduction: L = CE + lambda * Omega (`sum` over K, or `mean`).
        ce_weighting: `none`, `wce_max`, `wce_mean` or `avoid_nearby`, with wce_tau_m,
            wce_delta0_m, avoid_radius_m and avoid_normalize.
        mtp_modes, mtp_angle_threshold_deg, regression_weight: MTP / MultiPath.
        map_only_epochs: map-only off-road pretraining epochs before training (rasters
            without agents, loss Omega only, agent state 0).
        seed, workers: reproducibility and DataLoader worker processes.
    """

    name: str = "custom"
    method: str = "covernet"
    dataset: str = "argoverse1"
    train_split: str | None = None
    val_split: str | None = None
    train_fraction: float = 1.0
    raster: str = "cpu"
    set_epsilon_m: float | None = 2.0
    set_size: int | None = None
    set_method: str = "greedy"
    set_max_samples: int | None = None
    set_file: str | None = None
    backbone: str = "small_cnn"
    hidden: int = 256
    backbone_weights: str | None = None
    epochs: int = 20
    batch_size: int = 32
    lr: float = 3e-3
    lr_decay: float = 0.9
    optimizer: str = "adam"
    momentum: float = 0.9
    weight_decay: float = 5e-4
    offroad_lambda: float = 0.0
    offroad_reduction: str = "sum"
    ce_weighting: str = "none"
    wce_tau_m: float = 1000.0
    wce_delta0_m: float = 0.01
    avoid_radius_m: float = 2.0
    avoid_normalize: bool = True
    mtp_modes: int = 1
    mtp_angle_threshold_deg: float = 5.0
    regression_weight: float = 1.0
    map_only_epochs: int = 0
    seed: int = 0
    workers: int = 0

    def __post_init__(self) -> None:
        if self.ce_weighting not in CE_WEIGHTINGS:
            raise ValueError(f"ce_weighting must be one of {', '.join(CE_WEIGHTINGS)}, got {self.ce_weighting!r}")
        if self.optimizer not in ("sgd", "adam"):
            raise ValueError(f"optimizer must be 'sgd' or 'adam', got {self.optimizer!r}")
        if not 0 < self.train_fraction <= 1:
            raise ValueError(f"train_fraction must be in (0, 1], got {self.train_fraction}")
        if self.epochs < 1 or self.batch_size < 1:
            raise ValueError("epochs and batch_size must be positive")

    def to_json(self) -> str:
        """The config as JSON (stored in each run directory)."""
        return json.dumps(asdict(self), indent=1, sort_keys=True)

    @classmethod
    def from_dict(cls, data: dict[str, Any], *, source: str | Path | None = None) -> TrainConfig:
        """Build from a mapping, naming unknown keys."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise DataFormatError(f"unknown config keys {unknown}; known: {sorted(known)}", path=source)
        try:
            return cls(**data)
        except (TypeError, ValueError) as exc:
            raise DataFormatError(f"bad config ({exc})", path=source) from None


_PAPER: Final = dict(raster="paper", backbone="resnet50", hidden=4096, epochs=20, batch_size=32, lr=1e-3,
                     lr_decay=0.9, optimizer="sgd", momentum=0.9, weight_decay=5e-4, workers=4)
NAMED_CONFIGS: Final[dict[str, TrainConfig]] = {
    c.name: c
    for c in (
        TrainConfig(name="covernet_cpu", method="covernet"),
        TrainConfig(name="covernet_offroad_cpu", method="covernet", offroad_lambda=1.0),
        TrainConfig(name="covernet_wce_cpu", method="covernet", ce_weighting="wce_max", wce_tau_m=3.0),
        TrainConfig(name="multipath_cpu", method="multipath", set_epsilon_m=None, set_size=16),
        TrainConfig(name="mtp_cpu", method="mtp", set_epsilon_m=None, mtp_modes=1),
        TrainConfig(name="covernet_paper_argoverse_eps2", method="covernet", dataset="argoverse1",
                    set_max_samples=60_000, **_PAPER),  # type: ignore[arg-type]
        TrainConfig(name="covernet_offroad_paper_argoverse_eps2", method="covernet", dataset="argoverse1",
                    set_max_samples=60_000, offroad_lambda=1.0, **_PAPER),  # type: ignore[arg-type]
        TrainConfig(name="covernet_paper_nuscenes_eps2", method="covernet", dataset="nuscenes", train_split="train",
                    val_split="val", **_PAPER),  # type: ignore[arg-type]
        TrainConfig(name="multipath_paper_argoverse_64", method="multipath", dataset="argoverse1", set_epsilon_m=None,
                    set_size=64, set_max_samples=60_000, **_PAPER),  # type: ignore[arg-type]
        TrainConfig(name="mtp_paper_nuscenes", method="mtp", dataset="nuscenes", train_split="train", val_split="val",
                    set_epsilon_m=None, **_PAPER),  # type: ignore[arg-type]
    )
}


def load_config(name_or_file: str, **overrides: Any) -> TrainConfig:
    """A named config or a JSON file, with field overrides (None values are ignored)."""
    path = Path(name_or_file)
    if name_or_file in NAMED_CONFIGS:
        base = NAMED_CONFIGS[name_or_file]
    elif path.suffix == ".json" or path.exists():
        if not path.is_file():
            raise MissingDataError("config file does not exist", path=path)
        try:
            data = json.loads(path.read_text())
        except json.JSONDecodeError as exc:
            raise DataFormatError(f"malformed config JSON ({exc})", path=path) from None
        base = TrainConfig.from_dict(data, source=path)
    else:
        raise UnknownNameError(f"unknown config {name_or_file!r}; named configs: {', '.join(NAMED_CONFIGS)}")
    clean = {k: v for k, v in overrides.items() if v is not None}
    try:
        return replace(base, **clean)
    except (TypeError, ValueError) as exc:
        raise DataFormatError(f"bad config override ({exc})", path=path if path.exists() else None) from None
