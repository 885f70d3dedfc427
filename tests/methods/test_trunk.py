"""The shared trunk: ImageNet weights through torchvision's weights API (hub cache, offline
error), local backbone weights (weights_only), seeded init, no output activation."""

from __future__ import annotations

import socket
from dataclasses import replace

import pytest
import torch
import torchvision

from bench.core.errors import DataFormatError, MissingDataError
from bench.training.configs import load_config, named_configs
from methods.config import make_config
from methods.trunk import (
    Trunk,
    TrunkConfig,
    build_backbone,
    imagenet_weights,
    seeded_module,
    trunk_config,
)


def test_backbone_weights_from_a_local_file(tmp_path):
    reference = torchvision.models.resnet18(weights=None)
    torch.save(reference.state_dict(), tmp_path / "r18.pth")
    trunk = Trunk(TrunkConfig(backbone="resnet18", hidden=16, backbone_weights=str(tmp_path / "r18.pth")), 5)
    assert trunk.weights_origin == f"file {tmp_path / 'r18.pth'}"
    assert torch.equal(trunk.backbone.conv1.weight, reference.conv1.weight)
    random_init = Trunk(TrunkConfig(backbone="resnet18", hidden=16, seed=7), 5)
    assert random_init.weights_origin == "seeded random init (seed 7)"
    (tmp_path / "bad.pth").write_bytes(b"not a checkpoint")
    with pytest.raises(DataFormatError, match="truncated or not a torch file"):
        Trunk(TrunkConfig(backbone="resnet18", hidden=16, backbone_weights=str(tmp_path / "bad.pth")), 5)
    with pytest.raises(MissingDataError):
        Trunk(TrunkConfig(backbone="resnet18", hidden=16, backbone_weights=str(tmp_path / "none.pth")), 5)


def test_outputs_can_be_negative_and_init_is_seeded():
    state = torch.get_rng_state()
    trunk = seeded_module(lambda: Trunk(TrunkConfig(hidden=32), 50), 0)
    again = seeded_module(lambda: Trunk(TrunkConfig(hidden=32), 50), 0)
    assert torch.equal(state, torch.get_rng_state()), "building a model must not move the caller's RNG"
    out = trunk(torch.randn(4, 3, 64, 64), torch.randn(4, 3))
    assert (out < 0).any(), "no activation on the output layer (unlike the devkit's ReLU on CoverNet logits)"
    assert all(torch.equal(a, b) for a, b in zip(trunk.state_dict().values(), again.state_dict().values(), strict=True))


def test_trunk_seeds_itself_as_the_caller_did():
    """A TrunkConfig seed gives the weights `seeded_module(..., seed)` gave before it
    existed, so runs trained then rebuild identically; and it leaves the caller's RNG."""
    before = seeded_module(lambda: Trunk(TrunkConfig(hidden=32), 50), 3)
    state = torch.get_rng_state()
    own = Trunk(TrunkConfig(hidden=32, seed=3), 50)
    assert torch.equal(state, torch.get_rng_state())
    other = Trunk(TrunkConfig(hidden=32, seed=4), 50)
    pairs = list(zip(before.state_dict().values(), own.state_dict().values(), strict=True))
    assert all(torch.equal(a, b) for a, b in pairs)
    assert not torch.equal(own.hidden.weight, other.hidden.weight)
    assert own.weights_origin == "seeded random init (seed 3)"


@pytest.fixture
def no_network(monkeypatch):
    """Any connection attempt fails at once: the test can never download, even on a
    machine with internet (this one has none)."""

    def refuse(*args, **kwargs):
        raise OSError("network disabled by the test")

    monkeypatch.setattr(socket, "create_connection", refuse)
    monkeypatch.setattr(socket, "getaddrinfo", refuse)


@pytest.mark.parametrize(
    ("backbone", "enum_name", "file_name"),
    [
        ("resnet18", "ResNet18_Weights", "resnet18-f37072fd.pth"),
        ("resnet34", "ResNet34_Weights", "resnet34-b627a593.pth"),
        ("resnet50", "ResNet50_Weights", "resnet50-0676ba61.pth"),
    ],
)
def test_imagenet_weights_are_torchvisions_v1_in_the_hub_cache(backbone, enum_name, file_name, tmp_path, monkeypatch):
    monkeypatch.setenv("TORCH_HOME", str(tmp_path / "torch"))
    spec = imagenet_weights(backbone)
    assert spec.name == f"{enum_name}.IMAGENET1K_V1"
    assert spec.url == getattr(torchvision.models, enum_name).IMAGENET1K_V1.url
    assert spec.path == tmp_path / "torch" / "hub" / "checkpoints" / file_name


def test_imagenet_offline_is_one_line_naming_the_file_and_the_alternatives(tmp_path, monkeypatch, no_network):
    home = tmp_path / "torch"
    monkeypatch.setenv("TORCH_HOME", str(home))
    config = TrunkConfig(backbone="resnet50", hidden=16, backbone_weights="imagenet", seed=0)
    with pytest.raises(MissingDataError) as info:
        Trunk(config, 5)
    message = str(info.value)
    assert "\n" not in message
    assert str(home / "hub" / "checkpoints" / "resnet50-0676ba61.pth") in message
    assert "https://download.pytorch.org/models/resnet50-0676ba61.pth" in message
    assert "ResNet50_Weights.IMAGENET1K_V1" in message
    assert "--backbone-weights FILE" in message and "--backbone-weights none" in message
    assert not home.exists(), "a failed download leaves no file and no folder it created"


def test_imagenet_offline_without_the_test_blocking_sockets(tmp_path, monkeypatch):
    """The real failure of this machine (no route, no DNS): the same one-line error. On a
    machine with internet this would download 45 MB, so it runs only where none exists."""
    try:
        socket.getaddrinfo("download.pytorch.org", 443)
    except OSError:
        pass
    else:
        pytest.skip("this machine can reach download.pytorch.org; the offline error is tested by no_network")
    monkeypatch.setenv("TORCH_HOME", str(tmp_path / "torch"))
    with pytest.raises(MissingDataError, match="resnet18-f37072fd.pth.*--backbone-weights none"):
        build_backbone(TrunkConfig(backbone="resnet18", hidden=16, backbone_weights="imagenet"))


@pytest.mark.parametrize("backbone", ["resnet18", "resnet50"])
def test_imagenet_weights_load_from_the_hub_cache_without_the_network(backbone, tmp_path, monkeypatch, no_network):
    """A state dict under torchvision's cache name is loaded as it is: torchvision checks the
    file name's hash prefix only on download, so a seeded stand-in (whose hash does not
    match) is accepted, as torchvision itself accepts it."""
    monkeypatch.setenv("TORCH_HOME", str(tmp_path / "torch"))
    spec = imagenet_weights(backbone)
    reference = seeded_module(lambda: getattr(torchvision.models, backbone)(weights=None), 11)
    spec.path.parent.mkdir(parents=True)
    torch.save(reference.state_dict(), spec.path)  # with its fc.* classifier, as torchvision's file has
    trunk = Trunk(TrunkConfig(backbone=backbone, hidden=16, backbone_weights="imagenet", seed=0), 5)
    assert trunk.weights_origin == f"imagenet (torchvision {spec.name}, {spec.path})"
    for name, tensor in trunk.backbone.state_dict().items():
        assert torch.equal(tensor, reference.state_dict()[name]), name
    assert (
        torchvision.models.get_weight(spec.name).get_state_dict(weights_only=True).keys()
        == reference.state_dict().keys()
    ), "torchvision's own API reads the same cached file offline"


def test_imagenet_cache_file_of_another_backbone_is_refused(tmp_path, monkeypatch, no_network):
    monkeypatch.setenv("TORCH_HOME", str(tmp_path / "torch"))
    spec = imagenet_weights("resnet50")
    spec.path.parent.mkdir(parents=True)
    torch.save(torchvision.models.resnet18(weights=None).state_dict(), spec.path)
    with pytest.raises(DataFormatError, match="resnet50-0676ba61.pth.*do not fit resnet50"):
        build_backbone(TrunkConfig(backbone="resnet50", hidden=16, backbone_weights="imagenet"))


def test_paper_configs_default_to_imagenet_and_cpu_configs_to_seeded_init():
    for name, config in named_configs().items():
        expected = "imagenet" if config.backbone == "resnet50" else None
        assert config.backbone_weights == expected, name
    assert any(c.backbone_weights == "imagenet" for c in named_configs().values())
    paper = named_configs()["covernet_paper_argoverse_eps2"]
    assert load_config(paper.name, backbone_weights="none").backbone_weights is None
    assert replace(paper, backbone_weights="none") == replace(paper, backbone_weights=None)
    assert load_config(paper.name, backbone_weights="w.pt").backbone_weights == "w.pt"
    assert trunk_config(named_configs()["covernet_cpu"]) == TrunkConfig(backbone="small_cnn", hidden=256, seed=0)
    assert trunk_config(paper, pretrained=False).backbone_weights is None


@pytest.mark.parametrize("weights", ["imagenet", "w.pt"])
def test_small_cnn_with_weights_is_a_config_error_naming_the_field(weights):
    with pytest.raises(DataFormatError, match=f"--backbone-weights '{weights}' is not allowed with backbone small_cnn"):
        load_config("covernet_cpu", backbone_weights=weights)
    with pytest.raises(ValueError, match="backbone_weights: .*small_cnn"):
        make_config(backbone="small_cnn", backbone_weights=weights)
    with pytest.raises(ValueError, match="backbone_weights: is empty"):
        make_config(backbone="resnet18", backbone_weights="")
