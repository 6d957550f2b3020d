"""The shared encoders built from a FeatureSpec."""

import pytest
import torch
from conftest import tiny_batch, tiny_spec

from tacbench.policies.config import EncoderConfig
from tacbench.policies.encoders import (
    MapEncoder,
    ObsEncoder,
    ResNetEncoder,
    modality_keys,
)

CFG = EncoderConfig(d=16, base_channels=4, blocks=(1, 1, 1), groups=4, token_grid=2, map_channels=4)


@pytest.mark.parametrize("hw", [(16, 16), (12, 16), (112, 96)])
def test_resnet_shapes(hw):
    net = ResNetEncoder(3, hw, CFG)
    emb, tok = net(torch.rand(2, 3, *hw))
    assert emb.shape == (2, 16) and tok.shape == (2, 4, 16)


def test_resnet_width_multiplier_scales_parameters():
    small = sum(p.numel() for p in ResNetEncoder(3, (32, 32), CFG).parameters())
    wide = sum(p.numel() for p in ResNetEncoder(3, (32, 32), EncoderConfig(d=16, base_channels=8, blocks=(1, 1, 1),
                                                                              groups=4, token_grid=2)).parameters())
    assert wide > 3 * small


def test_resnet_uses_groupnorm_not_batchnorm():
    mods = list(ResNetEncoder(3, (16, 16), CFG).modules())
    assert any(isinstance(m, torch.nn.GroupNorm) for m in mods)
    assert not any(isinstance(m, torch.nn.modules.batchnorm._BatchNorm) for m in mods)


def test_map_encoder_applies_normaliser_affine():
    a = MapEncoder(1, CFG, scale=1.0, offset=0.0)
    b = MapEncoder(1, CFG, scale=0.5, offset=0.0)
    b.load_state_dict({**a.state_dict(), "scale": torch.tensor(0.5)})
    x = torch.rand(2, 1, 16, 16)
    assert torch.allclose(a(x * 0.5)[0], b(x)[0], atol=1e-6)


def test_modalities_follow_the_spec_not_key_names():
    groups = modality_keys(tiny_spec())
    assert groups == {"vision": ["rgb"], "touch": ["tactile_left", "tactile_right"], "proprio": ["proprio"]}


def test_obs_encoder_embeddings_and_tokens():
    spec = tiny_spec(to=2)
    enc = ObsEncoder(spec, CFG, ("vision", "touch", "proprio"), tokens=("vision", "touch", "proprio"))
    emb, tok = enc(tiny_batch(spec, b=3)["obs"])
    assert {m: e.shape for m, e in emb.items()} == {m: (3, 16) for m in ("vision", "touch", "proprio")}
    # vision: 1 key x 2 frames x 2x2 grid; touch: 2 keys x 2 frames x 4; proprio: 2 frames
    assert (tok["vision"].shape == (3, 8, 16) and tok["touch"].shape == (3, 16, 16)
            and tok["proprio"].shape == (3, 2, 16))


def test_obs_encoder_dropped_modality_has_no_parameters():
    enc = ObsEncoder(tiny_spec(), CFG, ("vision", "proprio"))
    assert enc.modalities == ("vision", "proprio")
    assert not any("tactile" in name for name, _ in enc.named_parameters())
