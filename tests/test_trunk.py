"""The shared trunk: local backbone weights (weights_only), seeded init, no output activation."""

from __future__ import annotations

import pytest

torch = pytest.importorskip("torch")

from bench.errors import DataFormatError, MissingDataError  # noqa: E402
from methods.trunk import Trunk, TrunkConfig, seeded_module  # noqa: E402


def test_backbone_weights_from_a_local_file(tmp_path):
    import torchvision

    reference = torchvision.models.resnet18(weights=None)
    torch.save(reference.state_dict(), tmp_path / "r18.pth")
    trunk = Trunk(TrunkConfig(backbone="resnet18", hidden=16, backbone_weights=str(tmp_path / "r18.pth")), 5)
    assert trunk.weights_origin.startswith("weights from")
    assert torch.equal(trunk.backbone.conv1.weight, reference.conv1.weight)
    random_init = Trunk(TrunkConfig(backbone="resnet18", hidden=16), 5)
    assert "random init" in random_init.weights_origin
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
