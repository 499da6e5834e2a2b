"""The task-aware MAE: L1 losses by hand, trainable set, frozen teacher, merged export, CLIP."""

from __future__ import annotations

import json

import pytest
import torch

from lift3d_rl.config import LoRAConfig, MAEModelConfig
from lift3d_rl.models.mae import (
    adapters_disabled,
    affordance_mask,
    build_mae,
    depth_target,
    l1_distillation,
    masked_l1,
    patchify,
    split_indices,
)
from lift3d_rl.models.mae.model import MAEEncoder
from lift3d_rl.models.mae.targets import unpatchify

SIZE = 96  # tiny backbone (patch 32): a 3 x 3 grid


def _model(**kw) -> torch.nn.Module:
    torch.manual_seed(0)
    cfg = MAEModelConfig(decoder_dim=32, decoder_depth=1, decoder_heads=2, **kw)
    return build_mae(cfg, SIZE)


def _batch(b: int = 4, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    pixels = torch.randint(0, 256, (b, SIZE, SIZE, 3), dtype=torch.uint8, generator=g)
    depth = 0.5 + torch.rand(b, SIZE, SIZE, generator=g)
    mask = affordance_mask(torch.rand(b, 9, generator=g), 0.75, 0.5, g)
    return pixels, depth, mask, split_indices(mask)[0]


def test_l1_losses_on_hand_computed_examples():
    pred = torch.tensor([[[1.0, 2.0], [3.0, 4.0], [0.0, 0.0]]])
    target = torch.tensor([[[0.0, 0.0], [1.0, 1.0], [9.0, 9.0]]])
    valid = torch.tensor([[[True, False], [True, True], [True, True]]])
    mask = torch.tensor([[True, True, False]])  # the third patch is visible: not counted
    assert masked_l1(pred, target, valid, mask).item() == pytest.approx((1 + 2 + 3) / 3)
    assert masked_l1(pred, target, torch.zeros_like(valid), mask).item() == 0.0
    s, t = torch.tensor([[1.0, 2.0], [3.0, -4.0]]), torch.tensor([[0.0, 2.0], [1.0, 0.0]])
    assert l1_distillation(s, t).item() == pytest.approx((1 + 0 + 2 + 4) / 4)


def test_depth_targets_mark_invalid_and_clamp_far_readings():
    depth = torch.tensor([[[1.0, 2.0], [0.0, 90.0]]])  # 0 = no reading, 90 m = far plane
    t, v = depth_target(depth, 2, norm="metric", max_depth=3.0)
    assert v.tolist() == [[[True, True, False, True]]]
    assert t[0, 0].tolist() == pytest.approx([1 / 3, 2 / 3, 0.0, 1.0])
    t, v = depth_target(depth, 1, norm="image", max_depth=3.0)
    vals = t[v]  # the valid readings (1, 2, 3) standardised
    assert vals.mean().item() == pytest.approx(0.0, abs=1e-6)
    assert vals.std(unbiased=False).item() == pytest.approx(1.0, abs=1e-4)
    t, v = depth_target(torch.arange(16.0).reshape(1, 4, 4) + 1, 2, norm="patch")
    assert torch.allclose(t.mean(-1), torch.zeros(1, 4), atol=1e-6)
    x = torch.rand(2, 3, 8, 8)
    assert torch.equal(unpatchify(patchify(x, 4), 4, 3), x)


def test_gradients_reach_exactly_the_adapters_and_the_decoder():
    model = _model()
    out = model(*_batch())
    out["loss"].backward()
    trainable = {n for n, p in model.named_parameters() if p.requires_grad}
    with_grad = {n for n, p in model.named_parameters() if p.grad is not None}
    assert trainable == with_grad
    assert trainable == {n for n, _ in model.named_parameters()
                         if "lora_" in n or n.startswith("decoder.")}
    assert any(n.startswith("decoder.") for n in trainable)
    assert sum("lora_B" in n for n in trainable) == 2  # tiny ViT: 2 blocks, fused qkv
    lora_b = [p.grad for n, p in model.named_parameters() if "lora_B" in n]
    assert all(g.abs().sum() > 0 for g in lora_b)


def test_the_frozen_teacher_never_changes():
    model = _model(lora=LoRAConfig(rank=2))
    pixels, depth, mask, visible = _batch()
    frozen = {n: p.detach().clone() for n, p in model.encoder.named_parameters()
              if "lora_" not in n}
    with torch.no_grad(), adapters_disabled(model.encoder.vit):
        teacher_before = model.encoder(pixels, visible)
    opt = torch.optim.Adam([p for p in model.parameters() if p.requires_grad], lr=1e-2)
    for _ in range(3):
        opt.zero_grad()
        model(pixels, depth, mask, visible)["loss"].backward()
        opt.step()
    for n, p in model.encoder.named_parameters():
        if "lora_" not in n:
            assert torch.equal(p, frozen[n]), n
    with torch.no_grad(), adapters_disabled(model.encoder.vit):
        teacher_after = model.encoder(pixels, visible)
    assert torch.equal(teacher_before, teacher_after)
    student = model.encoder(pixels, visible).detach()
    assert not torch.allclose(student, teacher_after)  # the adapters did train
    out = model(pixels, depth, mask, visible)
    assert out["loss_distill"] > 0
    assert all(p.requires_grad for n, p in model.named_parameters() if "lora_" in n)


def test_loss_is_the_weighted_sum_and_switches_work():
    args = _batch()
    out = _model(recon_weight=2.0, distill_weight=3.0)(*args)
    assert out["loss"].item() == pytest.approx(
        2 * out["loss_recon"].item() + 3 * out["loss_distill"].item(), rel=1e-5)
    off = _model(distill=False)(*args)
    assert off["loss_distill"].item() == 0.0
    both = _model(target="rgb+depth")
    assert both(*args)["pred"].shape == (4, 9, 32 * 32 * 4)
    with pytest.raises(ValueError, match="mae.target"):
        _model(target="normals")


def test_merged_export_computes_what_the_adapted_encoder_computes(tmp_path):
    from lift3d_rl.models.backbones import load_backbone_weights
    from lift3d_rl.models.mae import export_encoder

    model = _model()
    pixels, depth, mask, visible = _batch()
    opt = torch.optim.Adam([p for p in model.parameters() if p.requires_grad], lr=1e-2)
    for _ in range(2):
        opt.zero_grad()
        model(pixels, depth, mask, visible)["loss"].backward()
        opt.step()
    path = export_encoder(model, tmp_path / "encoder.pt", meta={"epochs": 1})
    payload = torch.load(path, weights_only=True)
    assert payload["meta"]["format"] == "lift3d_rl.mae_encoder"
    assert not any("lora" in k for k in payload["model"])
    torch.manual_seed(1)
    from lift3d_rl.models.backbones import build_backbone

    plain = build_backbone("tiny", keep_patch_embed=True)
    missing, unexpected = load_backbone_weights(plain, path)
    assert not missing and not unexpected
    with torch.no_grad():
        merged = MAEEncoder(plain, SIZE)(pixels, visible)
        adapted = model.encoder(pixels, visible)
    torch.testing.assert_close(merged, adapted, atol=1e-5, rtol=1e-5)


def _tiny_clip(path):
    """A random tiny CLIP (2-layer towers, 64 px, 16 px patches) + a byte-level tokenizer."""
    from transformers import CLIPConfig, CLIPModel, CLIPTokenizer

    bs = [*range(33, 127), *range(161, 173), *range(174, 256)]
    cs, extra = bs[:], 0
    for b in range(256):
        if b not in bs:
            bs.append(b)
            cs.append(256 + extra)
            extra += 1
    chars = [chr(c) for c in cs]
    vocab = {c: i for i, c in enumerate(chars)}
    vocab |= {c + "</w>": len(chars) + i for i, c in enumerate(chars)}
    vocab |= {"<|startoftext|>": len(vocab), "<|endoftext|>": len(vocab) + 1}
    path.mkdir(parents=True, exist_ok=True)
    (path / "vocab.json").write_text(json.dumps(vocab))
    (path / "merges.txt").write_text("#version: 0.2\n")
    tok = CLIPTokenizer(str(path / "vocab.json"), str(path / "merges.txt"))
    n = len(vocab)
    cfg = CLIPConfig(
        text_config=dict(vocab_size=n, hidden_size=32, intermediate_size=64, num_hidden_layers=2,
                         num_attention_heads=2, max_position_embeddings=77, bos_token_id=n - 2,
                         eos_token_id=n - 1, pad_token_id=n - 1),
        vision_config=dict(hidden_size=32, intermediate_size=64, num_hidden_layers=2,
                           num_attention_heads=2, image_size=64, patch_size=16),
        projection_dim=16)
    torch.manual_seed(0)
    CLIPModel(cfg).save_pretrained(path)
    tok.save_pretrained(path)
    return path


@pytest.fixture(scope="module")
def tiny_clip_dir(tmp_path_factory):
    return _tiny_clip(tmp_path_factory.mktemp("clip") / "tiny-clip")


def test_clip_attention_maps_follow_the_text(tiny_clip_dir):
    from lift3d_rl.models.mae.clip import ClipAttention

    clip = ClipAttention.from_pretrained(str(tiny_clip_dir))
    pixels = _batch(2)[0]
    maps = clip(pixels, ["press the red button", "press the red button"])
    assert maps.shape == (2, 4, 4)
    assert maps.amin((1, 2)).tolist() == [0.0, 0.0] and torch.allclose(maps.amax((1, 2)),
                                                                        torch.ones(2))
    other = clip(pixels, ["press the red button", "open the green drawer"])
    assert torch.equal(other[0], maps[0]) and not torch.equal(other[1], maps[1])
    # the value path, by hand: cosine of projected patch values and the text embedding
    emb = clip.patch_embeddings(pixels[:1])
    sim = emb[0] @ clip.text_embeddings(["press the red button"])[0]
    by_hand = (sim - sim.min()) / (sim.max() - sim.min())
    torch.testing.assert_close(maps[0].flatten(), by_hand)


def test_clip_scores_feed_the_masking(tiny_clip_dir):
    from tensordict import TensorDict

    from lift3d_rl import keys
    from lift3d_rl.config import AffordanceConfig
    from lift3d_rl.data.frames.store import FrameSet
    from lift3d_rl.models.mae.affordance import affordance_scores, threshold

    pixels = _batch(3)[0]
    frames = FrameSet(TensorDict({keys.PIXELS: pixels,
                                  keys.TASK_INDEX: torch.zeros(3, 1, dtype=torch.long)}, [3]),
                      ["press the red button"])
    cfg = AffordanceConfig(source="clip", clip_model=str(tiny_clip_dir), batch_size=2)
    scores = affordance_scores(frames, cfg, image_size=SIZE, patch_size=32)
    assert scores.shape == (3, 9) and 0.0 <= scores.min() <= scores.max() <= 1.0
    assert threshold(cfg) == 0.5
    with pytest.raises(ValueError, match="affordance.source=clip"):
        affordance_scores(frames, AffordanceConfig(source="sim"), image_size=SIZE, patch_size=32)


def test_clip_offline_error_names_the_ways_out(monkeypatch, tmp_path):
    import huggingface_hub.constants

    from lift3d_rl.models.mae.clip import ClipAttention, ClipUnavailableError

    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    monkeypatch.setenv("HF_HOME", str(tmp_path / "hf"))
    monkeypatch.setenv("HF_ENDPOINT", "http://127.0.0.1:9")
    monkeypatch.setattr(huggingface_hub.constants, "HF_HUB_OFFLINE", True)
    with pytest.raises(ClipUnavailableError, match="affordance.source=sim"):
        ClipAttention.from_pretrained("lift3d-tests/no-such-clip")
