"""The shared trunk of every learned model (paper section 3, SPEC 7.1): an image backbone,
global average pooling, the agent state (speed m/s, acceleration m/s^2, yaw rate rad/s)
concatenated, one hidden fully connected layer with ReLU, and a linear output layer with
no activation (nuscenes-devkit's CoverNet has put a ReLU on its logits since 2022; the
paper's model has none)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

import torch
from torch import nn

from bench.errors import DataFormatError, MissingDataError

BACKBONES: Final = ("small_cnn", "resnet18", "resnet34", "resnet50")
STATE_DIM: Final = 3


@dataclass(frozen=True)
class TrunkConfig:
    """Attributes:
    backbone: `resnet50` (the paper), `resnet18` / `resnet34`, or `small_cnn` (CPU configs).
    hidden: width of the hidden layer (the paper: 4096).
    backbone_weights: a local torchvision state-dict file (e.g. ImageNet weights); None
        means a seeded random initialisation, which the run records.
    """

    backbone: str = "small_cnn"
    hidden: int = 4096
    backbone_weights: str | None = None


class SmallCNN(nn.Module):
    """Four stride-2 conv + ReLU blocks (16-128 channels), no normalisation layers, so
    data-parallel training equals single-process training batch for batch."""

    out_features = 128

    def __init__(self) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        for c_in, c_out in ((3, 16), (16, 32), (32, 64), (64, 128)):
            layers += [nn.Conv2d(c_in, c_out, 3, stride=2, padding=1), nn.ReLU(inplace=True)]
        self.features = nn.Sequential(*layers)

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        out: torch.Tensor = self.features(image).mean(dim=(2, 3))
        return out


def build_backbone(config: TrunkConfig) -> tuple[nn.Module, int, str]:
    """(module mapping (B, 3, H, W) to (B, F), F, a description of its initial weights)."""
    if config.backbone not in BACKBONES:
        raise ValueError(f"unknown backbone {config.backbone!r}; known: {', '.join(BACKBONES)}")
    if config.backbone == "small_cnn":
        if config.backbone_weights:
            raise ValueError("small_cnn has no pretrained weights; drop --backbone-weights")
        return SmallCNN(), SmallCNN.out_features, "random init (small_cnn)"
    import torchvision  # type: ignore[import-untyped]

    net = getattr(torchvision.models, config.backbone)(weights=None)
    origin = "random init (no weights file given; ImageNet weights cannot be downloaded here)"
    if config.backbone_weights:
        path = Path(config.backbone_weights)
        if not path.is_file():
            raise MissingDataError("backbone weights file does not exist", path=path)
        try:
            state = torch.load(path, map_location="cpu", weights_only=True)
        except Exception as exc:  # noqa: BLE001 - torch raises many types for bad files
            raise DataFormatError(f"not a loadable state dict ({type(exc).__name__}: {exc})".splitlines()[0], path=path) from None
        missing, unexpected = net.load_state_dict(state, strict=False)
        if [k for k in missing if not k.startswith("fc.")] or [k for k in unexpected if not k.startswith("fc.")]:
            raise DataFormatError(f"weights do not fit {config.backbone}: missing {missing[:3]}, unexpected {unexpected[:3]}",
                                  path=path)
        origin = f"weights from {path}"
    features = int(net.fc.in_features)
    net.fc = nn.Identity()
    return net, features, origin


class Trunk(nn.Module):
    """Image + agent state -> `out_features` raw outputs.

    Args:
        config: backbone and hidden width.
        out_features: the head's output size (|K| logits, |K|(2N + 1), ...).
    """

    def __init__(self, config: TrunkConfig, out_features: int) -> None:
        super().__init__()
        self.backbone, features, self.weights_origin = build_backbone(config)
        self.hidden = nn.Linear(features + STATE_DIM, config.hidden)
        self.output = nn.Linear(config.hidden, out_features)

    def forward(self, image: torch.Tensor, state: torch.Tensor) -> torch.Tensor:
        x = torch.cat([self.backbone(image), state], dim=1)
        out: torch.Tensor = self.output(torch.relu(self.hidden(x)))
        return out


def seeded_module(build: Any, seed: int) -> Any:
    """Build a module under a fixed torch seed without disturbing the caller's RNG state."""
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        return build()
