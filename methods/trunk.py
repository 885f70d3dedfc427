"""The shared trunk of every learned model (paper section 3, SPEC 7.1): an image backbone,
global average pooling, the agent state (speed m/s, acceleration m/s^2, yaw rate rad/s)
concatenated, one hidden fully connected layer with ReLU, and a linear output layer with
no activation (nuscenes-devkit's CoverNet has put a ReLU on its logits since 2022; the
paper's model has none).

Initial backbone weights (`TrainConfig.backbone_weights`): `imagenet` goes through
torchvision's weights API (`ResNet50_Weights.IMAGENET1K_V1` and its resnet18 / resnet34
siblings), read from the torch hub cache (`torch.hub.get_dir()/checkpoints/<file>`) and
downloaded there once when absent; a file path is a local state dict; None is a seeded
random initialisation. Every file is opened with `weights_only=True`.

What torchvision checks (torch.hub.load_state_dict_from_url, torchvision 0.29 / torch 2.x):
`WeightsEnum.get_state_dict(check_hash=True)` verifies the SHA-256 prefix in the file name
(`resnet50-0676ba61.pth` -> `0676ba61`) only while downloading, on a temporary file that
is moved into the cache when it matches; a file already in the cache is loaded as it is,
never re-hashed. This module does the same, so a file put there by hand is trusted by name.
"""

from __future__ import annotations

import contextlib
import io
import socket
import zipfile
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final
from urllib.parse import urlparse

import torch
from torch import nn

from bench.core.atomic import make_parents, remove_empty
from bench.core.errors import DataFormatError, MissingDataError, UnknownNameError
from methods.config import BACKBONES, IMAGENET_WEIGHTS, BackboneName, TrainConfig

STATE_DIM: Final = 3
# torchvision's weights enum per backbone; IMAGENET1K_V1 is the original ImageNet recipe
# (the one published before the paper; V2's newer recipe came later).
TORCHVISION_WEIGHTS: Final[dict[str, str]] = {
    "resnet18": "ResNet18_Weights",
    "resnet34": "ResNet34_Weights",
    "resnet50": "ResNet50_Weights",
}
IMAGENET_VERSION: Final = "IMAGENET1K_V1"
# A download that stalls (a firewalled node that drops packets) fails after this many
# seconds instead of hanging: torch.hub's urlopen has no timeout of its own.
DOWNLOAD_TIMEOUT_S: Final = 60.0


@dataclass(frozen=True)
class TrunkConfig:
    """Attributes:
    backbone: `resnet50` (the paper), `resnet18` / `resnet34`, or `small_cnn` (CPU configs).
    hidden: width of the hidden layer (the paper: 4096).
    backbone_weights: `imagenet` (torchvision's IMAGENET1K_V1 weights from the torch hub
        cache), a local torchvision state-dict file, or None: a random initialisation.
    seed: the torch seed the trunk is built under (random layers: the backbone without
        weights, the hidden and output layers); None uses the caller's torch RNG.
    """

    backbone: BackboneName = "small_cnn"
    hidden: int = 4096
    backbone_weights: str | None = None
    seed: int | None = None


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
        """(B, 3, H, W) image -> (B, 128) features, averaged over the spatial grid."""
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
        reason = (
            "it holds objects other than tensors and plain containers"
            if "weights_only" in str(exc)
            else short_reason(exc)
        )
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
        raise DataFormatError(
            f"{what}: entry {bad!r} holds {type(state[bad]).__name__}, not a tensor; "
            "expected a state dict (parameter names to tensors)",
            path=path,
        )
    return dict(state)


def _examples(names: list[str]) -> str:
    return ", ".join(names[:3]) + (f" and {len(names) - 3} more" if len(names) > 3 else "")


def fit_state_dict(
    module: nn.Module,
    state: Mapping[str, torch.Tensor],
    *,
    what: str,
    path: Path,
    model: str,
    ignore: Callable[[str], bool] = lambda name: False,
) -> None:
    """Load `state` into `module`, refusing in one line naming the file when its parameter
    names or shapes do not fit (weights of another config, another backbone); names for
    which `ignore` is true may be missing or extra (a classifier the trunk drops)."""
    own = module.state_dict()
    missing = [k for k in own if k not in state and not ignore(k)]
    unexpected = [k for k in state if k not in own and not ignore(k)]
    shapes = [
        f"{k} {list(state[k].shape)} in the file, {list(own[k].shape)} in the model"
        for k in own
        if k in state and not ignore(k) and tuple(state[k].shape) != tuple(own[k].shape)
    ]
    problems = (
        ([f"missing {_examples(missing)}"] if missing else [])
        + ([f"unexpected {_examples(unexpected)}"] if unexpected else [])
        + ([f"shape mismatch {_examples(shapes)}"] if shapes else [])
    )
    if problems:
        raise DataFormatError(f"{what} do not fit {model}: {'; '.join(problems)}", path=path)
    try:
        module.load_state_dict({k: v for k, v in state.items() if k in own and not ignore(k)}, strict=False)
    except RuntimeError as exc:  # e.g. a dtype torch cannot copy
        raise DataFormatError(f"{what} do not fit {model} ({exc})".splitlines()[0], path=path) from None


@dataclass(frozen=True)
class ImagenetWeights:
    """torchvision's ImageNet weights of one backbone.

    Attributes:
        name: the weights API name, e.g. `ResNet50_Weights.IMAGENET1K_V1`.
        url: where torchvision downloads them from.
        path: where torchvision caches them: `torch.hub.get_dir()/checkpoints/<url's file>`
            (`$TORCH_HOME/hub/checkpoints/resnet50-0676ba61.pth`, TORCH_HOME defaulting
            to ~/.cache/torch).
    """

    name: str
    url: str
    path: Path


def _weights_enum(backbone: str) -> Any:
    """The `<Backbone>_Weights.IMAGENET1K_V1` member of torchvision's weights enums."""
    if backbone not in TORCHVISION_WEIGHTS:
        raise UnknownNameError(
            f"backbone {backbone!r} has no ImageNet weights; those with: {', '.join(TORCHVISION_WEIGHTS)}"
        )
    import torchvision  # type: ignore[import-untyped]

    return getattr(getattr(torchvision.models, TORCHVISION_WEIGHTS[backbone]), IMAGENET_VERSION)


def imagenet_weights(backbone: str) -> ImagenetWeights:
    """The ImageNet weights torchvision offers for `backbone` (a ResNet)."""
    enum_name = TORCHVISION_WEIGHTS.get(backbone, "")
    weights = _weights_enum(backbone)
    # the file name load_state_dict_from_url gives the download (the URL's last part)
    file_name = Path(urlparse(weights.url).path).name
    return ImagenetWeights(
        f"{enum_name}.{IMAGENET_VERSION}", weights.url, Path(torch.hub.get_dir()) / "checkpoints" / file_name
    )


@contextlib.contextmanager
def _socket_timeout(seconds: float) -> Iterator[None]:
    """Sockets opened in the body give up after `seconds` of silence (restored after)."""
    before = socket.getdefaulttimeout()
    socket.setdefaulttimeout(seconds)
    try:
        yield
    finally:
        socket.setdefaulttimeout(before)


def cached_imagenet_weights(backbone: str) -> ImagenetWeights:
    """The ImageNet weights of `backbone`, in the torch hub cache: downloaded there through
    torchvision's weights API (hash prefix checked) when absent. Offline, a one-line
    MissingDataError says where to put the file and which options avoid it."""
    spec = imagenet_weights(backbone)
    if spec.path.is_file():
        return spec
    try:
        # torch.hub would create the cache folders anyway; made here so that a failed
        # download leaves none of them behind
        created = make_parents(spec.path.parent)
    except OSError:
        created = []  # torch.hub's own attempt below names the problem
    try:
        # torch.hub writes `Downloading: ...` to stdout, which would corrupt `--json`
        # output; the progress bar (stderr) shows a download that does happen
        with contextlib.redirect_stdout(io.StringIO()), _socket_timeout(DOWNLOAD_TIMEOUT_S):
            _weights_enum(backbone).get_state_dict(progress=True, check_hash=True, weights_only=True)
    except Exception as exc:  # noqa: BLE001 - no network (URLError), a refused cache folder, a bad hash
        remove_empty(created)
        raise MissingDataError(
            f"ImageNet weights for {backbone} (torchvision {spec.name}) are not in the torch hub cache and "
            f"cannot be downloaded ({short_reason(exc)}); put the file from {spec.url} at {spec.path} "
            "(torch.hub.get_dir()/checkpoints, set by TORCH_HOME), or pass --backbone-weights FILE "
            "(a local state dict) or --backbone-weights none (seeded random init)"
        ) from None
    if not spec.path.is_file():  # torch.hub moves the verified download into place
        raise MissingDataError(
            f"torchvision reported {spec.name} downloaded, but it is not at the expected place", path=spec.path
        )
    return spec


def random_origin(seed: int | None) -> str:
    """How a randomly initialised module's weights were drawn."""
    return f"seeded random init (seed {seed})" if seed is not None else "random init (the caller's torch RNG)"


def build_backbone(config: TrunkConfig) -> tuple[nn.Module, int, str]:
    """(module mapping (B, 3, H, W) to (B, F), F, where its initial weights came from:
    `imagenet (torchvision ResNet50_Weights.IMAGENET1K_V1, <path>)`, `file <path>` or
    `seeded random init (seed N)`). Random layers draw from the caller's torch RNG (the
    Trunk seeds it with `config.seed`)."""
    if config.backbone not in BACKBONES:
        raise UnknownNameError(f"unknown backbone {config.backbone!r}; known: {', '.join(BACKBONES)}")
    if config.backbone == "small_cnn":
        if config.backbone_weights:
            raise DataFormatError(
                "small_cnn has no pretrained weights (ImageNet or file); pass --backbone-weights none"
            )
        return SmallCNN(), SmallCNN.out_features, random_origin(config.seed)
    import torchvision

    net = getattr(torchvision.models, config.backbone)(weights=None)
    origin = random_origin(config.seed)
    if config.backbone_weights:
        if config.backbone_weights == IMAGENET_WEIGHTS:
            spec = cached_imagenet_weights(config.backbone)
            path, what = spec.path, f"ImageNet weights ({spec.name})"
            origin = f"imagenet (torchvision {spec.name}, {path})"
        else:
            path, what = Path(config.backbone_weights), "backbone weights"
            origin = f"file {path}"
        state = read_state_dict(path, what=what)
        # torchvision files carry the ImageNet classifier (fc.*), which the trunk replaces
        fit_state_dict(
            net, state, what=what, path=path, model=config.backbone, ignore=lambda name: name.startswith("fc.")
        )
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
        with seeded(config.seed):
            self.backbone, features, self.weights_origin = build_backbone(config)
            self.hidden = nn.Linear(features + STATE_DIM, config.hidden)
            self.output = nn.Linear(config.hidden, out_features)

    def forward(self, image: torch.Tensor, state: torch.Tensor) -> torch.Tensor:
        """(B, 3, H, W) raster and (B, 3) state (speed m/s, acceleration m/s^2, yaw rate rad/s) ->
        (B, out_features) raw outputs (no activation on the last layer)."""
        x = torch.cat([self.backbone(image), state], dim=1)
        out: torch.Tensor = self.output(torch.relu(self.hidden(x)))
        return out


@contextlib.contextmanager
def seeded(seed: int | None) -> Iterator[None]:
    """The body draws from torch's CPU RNG seeded with `seed`, and the caller's RNG state is
    restored after; None leaves the caller's RNG in use."""
    if seed is None:
        yield
        return
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        yield


def seeded_module(build: Any, seed: int) -> Any:
    """Build a module under a fixed torch seed without disturbing the caller's RNG state."""
    with seeded(seed):
        return build()


def trunk_config(config: TrainConfig, *, pretrained: bool = True) -> TrunkConfig:
    """The trunk of a TrainConfig, seeded with its seed; `pretrained=False` leaves out the
    backbone weights (a checkpoint's weights are loaded next)."""
    return TrunkConfig(
        backbone=config.backbone,
        hidden=config.hidden,
        backbone_weights=config.backbone_weights if pretrained else None,
        seed=config.seed,
    )
