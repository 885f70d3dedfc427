"""The shared trunk of every learned model (paper section 3, SPEC 7.1): an image backbone,
global average pooling, the agent state (speed m/s, acceleration m/s^2, yaw rate rad/s)
concatenated, one hidden fully connected layer with ReLU, and a linear output layer with
no activation (nuscenes-devkit's CoverNet has put a ReLU on its logits since 2022; the
paper's model has none)."""

from __future__ import annotations

import zipfile
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

import torch
from torch import nn

from bench.errors import DataFormatError, MissingDataError, UnknownNameError
from bench.train_config import BACKBONES, BackboneName

STATE_DIM: Final = 3


@dataclass(frozen=True)
class TrunkConfig:
    """Attributes:
    backbone: `resnet50` (the paper), `resnet18` / `resnet34`, or `small_cnn` (CPU configs).
    hidden: width of the hidden layer (the paper: 4096).
    backbone_weights: a local torchvision state-dict file (e.g. ImageNet weights); None
        means a seeded random initialisation, which the run records.
    """

    backbone: BackboneName = "small_cnn"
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


def short_reason(exc: BaseException, limit: int = 160) -> str:
    """`Type: first line of the message`, cut to `limit` characters (torch's load errors
    run to paragraphs)."""
    text = str(exc).splitlines()[0] if str(exc) else ""
    text = text if len(text) <= limit else text[: limit - 3] + "..."
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def load_torch_file(path: Path, *, what: str) -> Any:
    """The object in a torch file, loaded without running code (`weights_only`): the one
    place torch files are opened. A missing, truncated or foreign file is refused naming it;
    torch's own advice to retry with `weights_only=False` is never relayed."""
    if not path.is_file():
        raise MissingDataError(f"{what} file does not exist", path=path)
    if not zipfile.is_zipfile(path):  # torch.save writes a zip archive; a cut one has no central directory
        raise DataFormatError(f"{what}: truncated or not a torch file (not a complete zip archive)", path=path)
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 - torch raises many types for damaged or foreign files
        reason = "it holds objects other than tensors and plain containers" if "weights_only" in str(exc) \
            else short_reason(exc)
        raise DataFormatError(f"{what}: unreadable, damaged or not a torch file ({reason})", path=path) from None


def read_state_dict(path: Path, *, what: str) -> dict[str, torch.Tensor]:
    """A state dict (str -> tensor) from a torch file (`load_torch_file`)."""
    return checked_state_dict(load_torch_file(path, what=what), what=what, path=path)


def checked_state_dict(state: Any, *, what: str, path: Path) -> dict[str, torch.Tensor]:
    """`state` when it is a mapping of parameter names to tensors, else a refusal."""
    if not isinstance(state, Mapping):
        raise DataFormatError(f"{what} is a {type(state).__name__}, not a state dict (names to tensors)", path=path)
    bad = next((k for k, v in state.items() if not isinstance(k, str) or not isinstance(v, torch.Tensor)), None)
    if bad is not None:
        raise DataFormatError(f"{what}: entry {bad!r} holds {type(state[bad]).__name__}, not a tensor; "
                              "expected a state dict (parameter names to tensors)", path=path)
    return dict(state)


def _examples(names: list[str]) -> str:
    return ", ".join(names[:3]) + (f" and {len(names) - 3} more" if len(names) > 3 else "")


def fit_state_dict(module: nn.Module, state: Mapping[str, torch.Tensor], *, what: str, path: Path,
                   model: str, ignore: Callable[[str], bool] = lambda name: False) -> None:
    """Load `state` into `module`, refusing in one line naming the file when its parameter
    names or shapes do not fit (weights of another config, another backbone); names for
    which `ignore` is true may be missing or extra (a classifier the trunk drops)."""
    own = module.state_dict()
    missing = [k for k in own if k not in state and not ignore(k)]
    unexpected = [k for k in state if k not in own and not ignore(k)]
    shapes = [f"{k} {list(state[k].shape)} in the file, {list(own[k].shape)} in the model" for k in own
              if k in state and not ignore(k) and tuple(state[k].shape) != tuple(own[k].shape)]
    problems = ([f"missing {_examples(missing)}"] if missing else []) + (
        [f"unexpected {_examples(unexpected)}"] if unexpected else []) + (
        [f"shape mismatch {_examples(shapes)}"] if shapes else [])
    if problems:
        raise DataFormatError(f"{what} do not fit {model}: {'; '.join(problems)}", path=path)
    try:
        module.load_state_dict({k: v for k, v in state.items() if k in own and not ignore(k)}, strict=False)
    except RuntimeError as exc:  # e.g. a dtype torch cannot copy
        raise DataFormatError(f"{what} do not fit {model} ({exc})".splitlines()[0], path=path) from None


def build_backbone(config: TrunkConfig) -> tuple[nn.Module, int, str]:
    """(module mapping (B, 3, H, W) to (B, F), F, a description of its initial weights)."""
    if config.backbone not in BACKBONES:
        raise UnknownNameError(f"unknown backbone {config.backbone!r}; known: {', '.join(BACKBONES)}")
    if config.backbone == "small_cnn":
        if config.backbone_weights:
            raise DataFormatError("small_cnn has no pretrained weights; drop --backbone-weights")
        return SmallCNN(), SmallCNN.out_features, "random init (small_cnn)"
    import torchvision  # type: ignore[import-untyped]

    net = getattr(torchvision.models, config.backbone)(weights=None)
    origin = "random init (no weights file given; ImageNet weights cannot be downloaded here)"
    if config.backbone_weights:
        path = Path(config.backbone_weights)
        state = read_state_dict(path, what="backbone weights")
        # torchvision files carry the ImageNet classifier (fc.*), which the trunk replaces
        fit_state_dict(net, state, what="backbone weights", path=path, model=config.backbone,
                       ignore=lambda name: name.startswith("fc."))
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
