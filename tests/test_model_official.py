"""The official Lift3D stage-1 checkpoint: conversion, numerics, hub and local loading.

The served files are built at the official key layout and shapes
(:mod:`lift3d_rl.testing.weights`; notes: official-checkpoint-layout.md, Appendix A; random
values, LoRA B != 0): a flat ``lift3d_clip_base.pth`` (stored as float16: the file's dtype
is unknown, so the cast path is exercised) and ``ViT-B-32.pt`` as a TorchScript archive
holding CLIP's visual positional embedding and q/k/v weights.
"""

from __future__ import annotations

import doctest
import math
import shutil
from pathlib import Path

import pytest
import torch
import torch.nn.functional as F
from torch import nn

from lift3d_rl.config import EncoderConfig, EnvConfig
from lift3d_rl.models import convert_official_checkpoint, official
from lift3d_rl.models.backbones import build_backbone, class_position
from lift3d_rl.models.encoders import build_encoder
from lift3d_rl.models.encoders.lift3d import LiftedViT
from lift3d_rl.models.hub import WeightsUnavailableError
from lift3d_rl.testing.hub import reload_hub_settings
from lift3d_rl.testing.weights import official_stage1_state, write_clip_archive

REPO = official.OFFICIAL_REPO
WIDTH, DEPTH, HEADS, GRID = 768, 12, 12, 7
SCALE = 1 / math.sqrt(2)  # lora_alpha / sqrt(r) with alpha 1, r 2


def official_state(width: int = WIDTH, depth: int = DEPTH, seed: int = 0):
    return official_stage1_state(width=width, depth=depth, seed=seed)


@pytest.fixture(scope="module")
def official_files(tmp_path_factory):
    """``(folder, state as stored, CLIP positional embedding)`` at full ViT-B/32 size."""
    folder = tmp_path_factory.mktemp("official")
    state = {k: (v.half() if v.is_floating_point() else v) for k, v in official_state().items()}
    torch.save(state, folder / official.OFFICIAL_CHECKPOINT)
    pos = write_clip_archive(folder / official.OFFICIAL_CLIP, state)
    return folder, state, pos


def reference_official_encoder(
    state: dict, seq: torch.Tensor, scale: float = SCALE, depth: int = DEPTH
):
    """The official encoder's blocks + norm on ``seq (B, L, D)``, written from the paper code.

    Separate q/k/v projections with their LoRA merged as ``W + scale * B @ A``, 12 heads,
    pre-LN residual blocks with QuickGELU, final LayerNorm; float64.
    """
    def f(key):
        return state[key].double()

    def lin(h, p):
        return h @ f(p + ".weight").T + f(p + ".bias")

    def norm(h, p):
        return F.layer_norm(h, (h.shape[-1],), f(p + ".weight"), f(p + ".bias"), 1e-5)

    x = seq.double()
    b, length, dim = x.shape
    hd = dim // HEADS
    for i in range(depth):
        p = f"resblocks.{i}."
        h = norm(x, p + "ln_1")
        heads = []
        for n in "qkv":
            w = f(p + f"attn.{n}_proj.weight") + scale * f(p + f"attn.{n}_proj.w_lora_B") @ f(
                p + f"attn.{n}_proj.w_lora_A")
            out = h @ w.T + f(p + f"attn.{n}_proj.bias")
            heads.append(out.view(b, length, HEADS, hd).transpose(1, 2))
        q, k, v = heads
        att = torch.softmax(q @ k.transpose(-1, -2) / math.sqrt(hd), dim=-1) @ v
        x = x + lin(att.transpose(1, 2).reshape(b, length, dim), p + "attn.proj")
        m = lin(norm(x, p + "ln_2"), p + "mlp.c_fc")
        x = x + lin(m * torch.sigmoid(1.702 * m), p + "mlp.c_proj")
    return norm(x, "norm")


@pytest.fixture(scope="module")
def official_vit(official_files):
    """``lift3d_official_clip`` from the local ``.pth`` (its ``ViT-B-32.pt`` beside it)."""
    folder = official_files[0]
    return build_backbone("lift3d_official_clip", checkpoint=folder / official.OFFICIAL_CHECKPOINT)


def test_converted_blocks_match_the_official_attention_with_merged_lora(
    official_files, official_vit
):
    _, state, _ = official_files
    vit = official_vit
    assert isinstance(vit.norm_pre, nn.Identity)  # the official encoder runs no ln_pre
    seq = 0.5 * torch.randn(2, 129, WIDTH, generator=torch.Generator().manual_seed(5))
    with torch.no_grad():
        ours = vit.norm(vit.blocks(seq)).double()
    expected = reference_official_encoder(state, seq)
    err = (ours - expected).abs().max().item()
    print(f"converted vs reference official encoder: max |err| = {err:.2e}")
    assert err < 1e-5
    # the check can fail: the reference with alpha / r (0.5) instead of alpha / sqrt(r)
    # disagrees with the converted weights far beyond the tolerance
    one_block = {k: v for k, v in state.items() if not k.startswith("resblocks.")
                 or k.startswith("resblocks.0.")}
    with torch.no_grad():
        ours_1 = vit.norm(vit.blocks[0](seq)).double()
    half = reference_official_encoder(one_block, seq, scale=0.5, depth=1)
    torch.testing.assert_close(reference_official_encoder(one_block, seq, depth=1), ours_1,
                               atol=1e-5, rtol=0)
    assert (ours_1 - half).abs().max() > 1e-4


def test_conversion_layout_and_what_it_means(official_files, official_vit):
    _, state, pos = official_files
    out = convert_official_checkpoint(state, pos)
    assert len(out) == 4 + 1 + DEPTH * 12 and all(v.dtype == torch.float32 for v in out.values())
    assert not any("EncP" in k or "ln_pre" in k or "ln_post" in k for k in out)
    torch.testing.assert_close(out["pos_embed"][0, 0], state["cls_pos"][0, 0].float())
    torch.testing.assert_close(out["pos_embed"][0, 1:], pos[1:])  # ViT-B-32.pt's grid
    torch.testing.assert_close(out["cls_token"], state["cls_token"].float())
    w = out["blocks.3.attn.qkv.weight"][WIDTH : 2 * WIDTH]  # k
    k = "resblocks.3.attn.k_proj."
    merged = state[k + "weight"].float() + SCALE * state[k + "w_lora_B"].float() @ state[
        k + "w_lora_A"].float()
    torch.testing.assert_close(w, merged)
    import timm

    with torch.device("meta"):  # timm's layout, shapes only
        model = timm.create_model("vit_base_patch32_clip_quickgelu_224", pre_norm=False,
                                  num_classes=0).state_dict()
    assert set(model) - set(out) == {"patch_embed.proj.bias"} and set(out) <= set(model)
    assert all(out[k].shape == model[k].shape for k in out)
    # what the lifted encoder adds to its class token: the official cls_token + cls_pos
    vit = official_vit
    torch.testing.assert_close(vit.cls_token + class_position(vit),
                               state["cls_token"].float() + state["cls_pos"].float())


def _serve(hub, folder: Path) -> None:
    hub.add_file(REPO, official.OFFICIAL_CHECKPOINT, folder / official.OFFICIAL_CHECKPOINT)
    hub.add_file(REPO, official.OFFICIAL_CLIP, folder / official.OFFICIAL_CLIP)


def _encoder(update: str):
    cfg = EncoderConfig(backbone="lift3d_official_clip", pretrained=True, update=update,
                        num_tokens=16, knn=8)
    return build_encoder(cfg, EnvConfig(num_points=64)).eval()


def test_official_backbone_downloads_converts_and_takes_fresh_lora(
    official_files, official_vit, stand_in_hub, monkeypatch
):
    folder, state, pos = official_files
    _serve(stand_in_hub, folder)
    torch.manual_seed(0)
    lora = _encoder("lora")
    got = [r.path for r in stand_in_hub.requests if "/resolve/" in r.path]
    assert got == [f"/{REPO}/resolve/main/{official.OFFICIAL_CHECKPOINT}",
                   f"/{REPO}/resolve/main/{official.OFFICIAL_CLIP}"]  # HEAD each, then GET
    assert sum(r.method == "GET" and "_lfs" in r.path for r in stand_in_hub.requests) == 2
    points = torch.rand(2, 64, 3) * 0.4 + torch.tensor([-0.2, 0.5, 0.1])
    with torch.no_grad():
        out = lora(points)
    assert out.shape == (2, WIDTH) and torch.isfinite(out).all()
    trainable = [n for n, p in lora.lifted_vit.backbone.named_parameters() if p.requires_grad]
    assert trainable and all("lora" in n for n in trainable)

    # Fresh LoRA on top of the merged stage-1 weights starts as a no-op: the LoRA encoder
    # equals the plain backbone loaded from the local file.
    plain = LiftedViT(official_vit, lora.lifted_vit.positional, pooling="cls").eval()
    tokens, centres = torch.randn(2, 16, WIDTH), torch.rand(2, 16, 3) * 2 - 1
    with torch.no_grad():
        torch.testing.assert_close(lora.lifted_vit(tokens, centres), plain(tokens, centres))

    stand_in_hub.stop()  # a second build: from the cache
    again = build_backbone("lift3d_official_clip", pretrained=True)
    torch.testing.assert_close(again.pos_embed, official_vit.pos_embed)
    qkv = official_vit.blocks[7].attn.qkv.weight
    torch.testing.assert_close(again.blocks[7].attn.qkv.weight, qkv)
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    reload_hub_settings()
    n = len(stand_in_hub.requests)
    assert official.official_checkpoint_file() and official.official_clip_file()
    assert len(stand_in_hub.requests) == n


def test_local_checkpoint_takes_clip_from_its_folder_or_the_hub(
    official_files, stand_in_hub, tmp_path, no_hub_backoff
):
    folder, state, pos = official_files
    alone = tmp_path / "alone" / official.OFFICIAL_CHECKPOINT
    alone.parent.mkdir()
    alone.symlink_to(folder / official.OFFICIAL_CHECKPOINT)
    stand_in_hub.add_file(REPO, official.OFFICIAL_CLIP, folder / official.OFFICIAL_CLIP)
    converted = official.load_official_stage1(alone)  # what checkpoint= does, minus the ViT
    assert [r.path for r in stand_in_hub.requests if "/resolve/" in r.path] == [
        f"/{REPO}/resolve/main/{official.OFFICIAL_CLIP}"]
    torch.testing.assert_close(converted["pos_embed"][0, 1:], pos[1:])
    stand_in_hub.stop()
    shutil.rmtree(tmp_path / "hf_home")
    with pytest.raises(WeightsUnavailableError, match="put ViT-B-32.pt .* next to"):
        build_backbone("lift3d_official_clip", checkpoint=alone)


def test_official_checkpoint_on_a_plain_clip_backbone_is_refused(tmp_path):
    path = tmp_path / "lift3d_clip_base.pth"
    torch.save(official_state(width=64, depth=1), path)
    with pytest.raises(ValueError, match="backbone=lift3d_official_clip"):
        build_backbone("tiny", checkpoint=path)


def test_converter_accepts_merged_and_policy_layouts_and_rejects_broken_ones(caplog):
    state = official_state(width=64, depth=2, seed=3)
    pos = torch.randn(50, 64)
    direct = convert_official_checkpoint(state, pos)
    merged = {k: v for k, v in state.items() if ".attn." not in k}
    for i in range(2):
        p = f"resblocks.{i}.attn."
        merged[p + "in_proj_weight"] = direct[f"blocks.{i}.attn.qkv.weight"]
        merged[p + "in_proj_bias"] = direct[f"blocks.{i}.attn.qkv.bias"]
        merged[p + "out_proj.weight"] = state[p + "proj.weight"]
        merged[p + "out_proj.bias"] = state[p + "proj.bias"]
    policy = {f"point_cloud_encoder.{k}": v for k, v in merged.items()}
    policy["mlp.0.weight"] = torch.zeros(3)  # the official policy head: ignored
    for variant in (merged, policy):
        out = convert_official_checkpoint(variant, pos)
        assert out.keys() == direct.keys()
        for k in out:
            torch.testing.assert_close(out[k], direct[k])
    assert official.is_official_layout(policy) and not official.is_official_layout(direct)
    with caplog.at_level("WARNING"):
        own = convert_official_checkpoint(state)  # the .pth's own positional_embedding
    assert "ViT-B-32.pt" in caplog.text
    torch.testing.assert_close(own["pos_embed"][0, 1:], state["positional_embedding"][1:])
    with pytest.raises(ValueError, match="lacks .*cls_pos"):
        convert_official_checkpoint({k: v for k, v in state.items() if k != "cls_pos"}, pos)
    with pytest.raises(ValueError, match="resblocks.1.mlp.c_fc.weight"):
        convert_official_checkpoint({k: v for k, v in state.items() if "1.mlp.c_fc.w" not in k},
                                    pos)
    with pytest.raises(ValueError, match="only one of"):
        convert_official_checkpoint(
            {k: v for k, v in state.items() if k != "resblocks.0.attn.v_proj.w_lora_B"}, pos)
    with pytest.raises(ValueError, match="does not fit width"):
        convert_official_checkpoint(state, torch.randn(50, 32))
    failures, _ = doctest.testmod(official)
    assert failures == 0


def test_lora_check_tells_unmerged_from_merged(official_files, capsys):
    state = official_state(width=64, depth=2, seed=4)
    clip = {f"visual.transformer.resblocks.{i}.attn.in_proj_weight":
            torch.cat([state[f"resblocks.{i}.attn.{n}_proj.weight"] for n in "qkv"])
            for i in range(2)}
    assert official.check_lora_delta(state, clip).verdict == "unmerged"
    saved_merged = dict(state)
    for i in range(2):
        for n in "qkv":
            p = f"resblocks.{i}.attn.{n}_proj."
            delta = SCALE * state[p + "w_lora_B"] @ state[p + "w_lora_A"]
            saved_merged[p + "weight"] = state[p + "weight"] + delta
    result = official.check_lora_delta(saved_merged, clip)
    assert result.verdict == "merged" and result.to_clip_plus_delta < 1e-6 < result.delta
    trained = {k: v + 0.5 if k.endswith("q_proj.weight") else v for k, v in state.items()}
    assert official.check_lora_delta(trained, clip).verdict == "differs"
    zero_b = {k: torch.zeros_like(v) if k.endswith("w_lora_B") else v for k, v in state.items()}
    assert official.check_lora_delta(zero_b, clip).verdict == "no-delta"
    folder = official_files[0]  # the one command, on the full-size files (fp16 CLIP copy)
    from lift3d_rl.models.check_official import main

    assert main(["--checkpoint", str(folder / official.OFFICIAL_CHECKPOINT)]) == 0
    assert "verdict: unmerged" in capsys.readouterr().out
    assert main(["--checkpoint", str(folder / "missing.pth")]) == 2  # one line, no traceback
    assert "not found" in capsys.readouterr().err
