"""Backbone table, local checkpoints, shapes of every variant (hub downloads: test_model_hub)."""

from __future__ import annotations

import pytest
import torch

from lift3d_rl.config import EncoderConfig, EnvConfig
from lift3d_rl.models.backbones import (
    BACKBONES,
    build_backbone,
    load_backbone_weights,
    positional_grid,
)
from lift3d_rl.models.encoders import build_encoder


def test_unknown_backbone_lists_the_valid_names():
    with pytest.raises(ValueError, match="clip_vit_b32.*policy.encoder.backbone"):
        build_backbone("vit_huge")


def test_random_init_backbone_has_no_pretrained_weights():
    with pytest.raises(ValueError, match="pretrained=false"):
        build_backbone("tiny", pretrained=True)


def test_checkpoint_round_trip_and_key_report(tmp_path):
    torch.manual_seed(0)
    source = build_backbone("tiny")
    state = {k: v for k, v in source.state_dict().items()}
    state["extra.weight"] = torch.zeros(2)
    path = tmp_path / "tiny.pth"
    torch.save({"state_dict": state}, path)
    torch.manual_seed(1)
    loaded = build_backbone("tiny", checkpoint=path)
    for name, value in source.state_dict().items():
        torch.testing.assert_close(loaded.state_dict()[name], value)
    # report on a fresh model, with patch_embed still present
    import timm

    kwargs = BACKBONES["tiny"].kwargs
    model = timm.create_model("vit_base_patch32_clip_224", num_classes=0, **kwargs)
    missing, unexpected = load_backbone_weights(model, path)
    assert unexpected == ["extra.weight"]
    assert missing == []  # the checkpoint lacks patch_embed (never run, not saved): no report
    del state["norm.weight"]
    torch.save(state, path)
    missing, _ = load_backbone_weights(model, path)
    assert missing == ["norm.weight"]


def test_checkpoint_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="policy.encoder.checkpoint"):
        build_backbone("tiny", checkpoint=tmp_path / "nope.pth")
    path = tmp_path / "other.pth"
    torch.save({"fc.weight": torch.zeros(3)}, path)
    with pytest.raises(ValueError, match="shares no key"):
        build_backbone("tiny", checkpoint=path)


def test_positional_grid_is_the_pos_embed_rows_in_row_major_order():
    vit = build_backbone("tiny")
    grid = positional_grid(vit)
    assert grid.shape == (128, 7, 7)
    torch.testing.assert_close(grid[:, 2, 5], vit.pos_embed[0, 1 + 2 * 7 + 5])


def _encode(name: str, batch: int = 2) -> tuple[torch.Tensor, object]:
    torch.manual_seed(0)
    cfg = EncoderConfig(backbone=name, num_tokens=32, knn=16, update="frozen")
    enc = build_encoder(cfg, EnvConfig(num_points=256)).eval()
    with torch.no_grad():
        out = enc(torch.rand(batch, 256, 3))
    return out, enc


@pytest.mark.parametrize(
    ("name", "dim", "grid"),
    [("tiny", 128, (7, 7)), ("small", 384, (7, 7)), ("clip_vit_b32", 768, (7, 7))],
)
def test_encoder_shapes(name, dim, grid):
    out, enc = _encode(name)
    assert out.shape == (2, dim) and enc.embed_dim == dim
    assert enc.backbone.grid_size == grid and torch.isfinite(out).all()


def test_dinov2_base_shapes():
    out, enc = _encode("dinov2_vit_b14", batch=1)
    assert out.shape == (1, 768) and enc.backbone.grid_size == (37, 37)


@pytest.mark.slow
@pytest.mark.parametrize(("name", "dim"), [("dinov2_vit_l14", 1024), ("dinov2_vit_g14", 1536)])
def test_large_dinov2_shapes(name, dim):
    out, enc = _encode(name, batch=1)
    assert out.shape == (1, dim) and enc.backbone.grid_size == (37, 37)
