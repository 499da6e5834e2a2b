"""LoRA layouts, scaling, dropout, extra trainable tensors, and the paper preset's set.

The official stage-2 trainable set (PKU-HMI-Lab/LIFT3D, ``model_loader.lift3d_clip_base``:
``apply_lora`` -> load -> ``merge_lora`` -> ``apply_lora`` -> ``set_trainable_params``) was
counted by running the official ``clip_loralib.py`` and ``networks.py`` unchanged, with
the official ``set_trainable_params`` rule, on a stand-in ``Lift3dCLIP`` of ViT-B/32 shape
(same attribute names; pytorch3d stubbed, it is only called in forward): 147 trainable
tensors, 417,984 parameters = Point-PN tokenizer 276,672 + LoRA A/B 110,592
(12 blocks x {q, k, v} x (2 x 768 + 768 x 2)) + q/k/v biases 27,648 (36 x 768) +
``cls_token`` and ``cls_pos`` 1,536 + final ``norm`` 1,536. Our tokenizer is a different
module, so the comparison is the 112 tensors / 141,312 parameters outside it.
"""

from __future__ import annotations

import math
from pathlib import Path

import pytest
import torch
from torch import nn

from lift3d_rl.config import EncoderConfig, EnvConfig, LoRAConfig, PolicyConfig
from lift3d_rl.envs import resolve_env_config
from lift3d_rl.models.backbones import build_backbone
from lift3d_rl.models.encoders.lift3d import build as build_lift3d
from lift3d_rl.models.lora import (
    SplitQKV,
    apply_update_strategy,
    has_lora,
    inject_lora,
    lora_scale,
    merge_lora,
    restart_lora,
)

ROOT = Path(__file__).resolve().parents[1]
OFFICIAL = LoRAConfig(rank=2, alpha=1.0, rslora=True, dropout=0.25, targets="qkv_separate",
                      train_extra=["qkv_bias", "cls_token", "cls_pos", "norm"])
OFFICIAL_NON_TOKENIZER = 417_984 - 276_672  # see the module docstring


class _Attn(nn.Module):
    """The part of a timm attention block LoRA touches: a fused ``qkv`` Linear."""

    def __init__(self, d: int, seed: int = 0) -> None:
        super().__init__()
        torch.manual_seed(seed)
        self.qkv = nn.Linear(d, 3 * d)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.qkv(x)


def _randomise_adapters(module: nn.Module, seed: int = 1, std: float = 1.0) -> None:
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for n, p in module.named_parameters():
            if "lora_" in n:
                p.copy_(std * torch.randn(p.shape, generator=g))


def _adapters(layer: nn.Module) -> tuple[torch.Tensor, torch.Tensor]:
    return layer.lora_A["default"].weight, layer.lora_B["default"].weight


def test_separate_adapters_equal_three_lora_linear_layers():
    d, r, alpha = 8, 2, 1.0
    attn = _Attn(d)
    w, b = attn.qkv.weight.detach().clone(), attn.qkv.bias.detach().clone()
    inject_lora(attn, LoRAConfig(rank=r, alpha=alpha, rslora=True, targets="qkv_separate"))
    _randomise_adapters(attn)
    attn.eval()
    x = torch.randn(5, d)
    # three independent LoRA Linear layers, the official LinearLoRA formula
    expected = []
    for j, name in enumerate("qkv"):
        a_j, b_j = _adapters(getattr(attn.qkv, name))
        assert a_j.shape == (r, d) and b_j.shape == (d, r)
        w_j, bias_j = w[j * d:(j + 1) * d], b[j * d:(j + 1) * d]
        expected.append(x @ w_j.T + bias_j + alpha / math.sqrt(r) * x @ (b_j @ a_j).T)
    with torch.no_grad():
        torch.testing.assert_close(attn(x), torch.cat(expected, dim=-1))
    # the same thing as a fused rank-3r adapter with a *block-diagonal* B under stacked A
    a_stack = torch.cat([_adapters(getattr(attn.qkv, n))[0] for n in "qkv"])  # (3r, d)
    b_diag = torch.block_diag(*[_adapters(getattr(attn.qkv, n))[1] for n in "qkv"])  # (3d, 3r)
    with torch.no_grad():
        fused = x @ w.T + b + alpha / math.sqrt(r) * x @ (b_diag @ a_stack).T
        torch.testing.assert_close(attn(x), fused)


def test_peft_rank_3r_on_the_fused_layer_is_a_different_adapter():
    d, r = 16, 2
    separate, dense = _Attn(d), _Attn(d)
    inject_lora(separate, LoRAConfig(rank=r, alpha=1.0, rslora=True, targets="qkv_separate"))
    inject_lora(dense, LoRAConfig(rank=3 * r, alpha=1.0, rslora=True, targets="qkv_fused"))
    count = {name: sum(p.numel() for n, p in m.named_parameters() if "lora_" in n)
             for name, m in (("separate", separate), ("dense", dense))}
    assert count == {"separate": 3 * 2 * r * d, "dense": 3 * r * d + 3 * d * 3 * r}  # 2x
    a, b = _adapters(dense.qkv)
    assert a.shape == (3 * r, d) and b.shape == (3 * d, 3 * r)  # B dense: no zero blocks
    assert dense.qkv.scaling["default"] == pytest.approx(1 / math.sqrt(3 * r))
    assert separate.qkv.q.scaling["default"] == pytest.approx(1 / math.sqrt(r))
    # a trained dense B mixes every direction into q's rows: rank 3r, beyond separate's r
    _randomise_adapters(dense)
    _randomise_adapters(separate)
    q_dense = _adapters(dense.qkv)[1][:d] @ _adapters(dense.qkv)[0]
    b_q, a_q = _adapters(separate.qkv.q)[1], _adapters(separate.qkv.q)[0]
    assert torch.linalg.matrix_rank(q_dense) == 3 * r
    assert torch.linalg.matrix_rank(b_q @ a_q) == r


@pytest.mark.parametrize("rslora, expected", [(True, 3.0 / math.sqrt(4)), (False, 3.0 / 4)])
@pytest.mark.parametrize("targets", ["qkv_fused", "qkv_separate"])
def test_scaling_is_alpha_over_sqrt_r_with_rslora(rslora, expected, targets):
    d, r = 6, 4
    cfg = LoRAConfig(rank=r, alpha=3.0, rslora=rslora, targets=targets)
    assert lora_scale(cfg) == pytest.approx(expected)
    attn = _Attn(d)
    with torch.no_grad():
        base = attn(torch.eye(d))
    inject_lora(attn, cfg)
    with torch.no_grad():
        for n, p in attn.named_parameters():
            if "lora_A" in n:
                p.fill_(1.0)
            elif "lora_B" in n:
                p.fill_(1.0)
        delta = attn.eval()(torch.eye(d)) - base  # B A = r everywhere
    torch.testing.assert_close(delta, torch.full_like(delta, expected * r))


def test_dropout_acts_on_the_adapter_input_in_train_mode_only():
    d = 64
    attn = _Attn(d)
    inject_lora(attn, LoRAConfig(rank=2, alpha=1.0, dropout=0.5, targets="qkv_separate"))
    x = torch.randn(3, d)
    with torch.no_grad():
        base = attn.qkv.q.base_layer(x)
        zero_b = attn.train()(x)  # B = 0: dropout must not touch the base path
        torch.testing.assert_close(zero_b[:, :d], base)
        _randomise_adapters(attn)
        for name in "kv":  # identical adapters on q, k and v
            getattr(attn.qkv, name).lora_A["default"].weight.copy_(_adapters(attn.qkv.q)[0])
            getattr(attn.qkv, name).lora_B["default"].weight.copy_(_adapters(attn.qkv.q)[1])
        attn.eval()
        first, second = attn(x), attn(x)
        torch.testing.assert_close(first, second)
        a, b = _adapters(attn.qkv.q)
        torch.testing.assert_close(first[:, :d], base + 0.5 * x @ (b @ a).T)  # alpha / r
        attn.train()
        torch.manual_seed(0)
        train = attn(x)
        assert not torch.allclose(train, first)
        # each projection draws its own mask (the official q/k/v LinearLoRA layers do too)
        assert not torch.allclose(train[:, :d] - base, train[:, d:2 * d] - attn.qkv.k.base_layer(x))


def _tiny_backbone(lora: LoRAConfig) -> nn.Module:
    torch.manual_seed(0)
    return apply_update_strategy(build_backbone("tiny"), "lora", lora)


def test_merge_of_separate_adapters_keeps_outputs_and_restores_the_timm_layout():
    vit = _tiny_backbone(LoRAConfig(rank=2, alpha=1.0, rslora=True, targets="qkv_separate"))
    plain = {k for k in build_backbone("tiny").state_dict()}
    assert isinstance(vit.blocks[0].attn.qkv, SplitQKV)
    _randomise_adapters(vit, std=0.2)
    x = torch.randn(2, 5, vit.embed_dim)
    vit.eval()
    with torch.no_grad():
        before = vit.blocks(x)
        assert merge_lora(vit) == 3 * len(vit.blocks)
        after = vit.blocks(x)
    torch.testing.assert_close(after, before, rtol=1e-4, atol=1e-5)
    assert not has_lora(vit) and type(vit.blocks[0].attn.qkv) is nn.Linear
    assert set(vit.state_dict()) == plain
    assert not vit.blocks[0].attn.qkv.weight.requires_grad
    restart_lora(vit, LoRAConfig(rank=3, targets="qkv_separate"))  # fresh adapters, B = 0
    with torch.no_grad():
        torch.testing.assert_close(vit.blocks(x), before, rtol=1e-5, atol=1e-5)
    assert vit.blocks[0].attn.qkv.q.lora_A["default"].weight.shape == (3, vit.embed_dim)


@pytest.mark.parametrize("targets", ["qkv_fused", "qkv_separate"])
def test_train_extra_adds_exactly_the_named_tensors(targets):
    names = {}
    for extra in ([], ["qkv_bias"], ["cls_token"], ["norm"]):
        vit = _tiny_backbone(LoRAConfig(targets=targets, train_extra=extra))
        names[tuple(extra)] = {n for n, p in vit.named_parameters() if p.requires_grad}
    adapters = names[()]
    assert adapters and all("lora_" in n for n in adapters)
    added = {k: v - adapters for k, v in names.items() if k}
    bias = "attn.qkv.base_layer.bias" if targets == "qkv_fused" else "attn.qkv.{}.base_layer.bias"
    assert added[("qkv_bias",)] == {f"blocks.{i}.{bias}".format(n) for i in range(2) for n in "qkv"}
    assert added[("cls_token",)] == {"cls_token"}
    assert added[("norm",)] == {"norm.weight", "norm.bias"}


def _paper_policy_config(*overrides: str) -> PolicyConfig:
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    from lift3d_rl import config

    config.register_configs()
    with initialize_config_dir(config_dir=str(ROOT / "recipes" / "conf"), version_base="1.3"):
        cfg = compose("paper", overrides=["policy.encoder.pretrained=false", *overrides])
    return OmegaConf.to_object(cfg).policy


def test_paper_preset_trains_the_official_stage2_set_on_vit_b32():
    policy_cfg = _paper_policy_config()
    assert policy_cfg.head.name == "bn_mlp"
    enc_cfg = policy_cfg.encoder
    assert enc_cfg.lora == OFFICIAL and enc_cfg.class_token == "new"
    torch.manual_seed(0)
    encoder = build_lift3d(enc_cfg, resolve_env_config(EnvConfig()))  # random init, no download
    vit = encoder.lifted_vit
    trainable = {n: p.numel() for n, p in vit.named_parameters() if p.requires_grad}
    expected = {"cls_token", "cls_pos", "backbone.norm.weight", "backbone.norm.bias"}
    for i in range(12):
        for n in "qkv":
            p = f"backbone.blocks.{i}.attn.qkv.{n}."
            expected |= {p + "base_layer.bias", p + "lora_A.default.weight",
                         p + "lora_B.default.weight"}
    assert set(trainable) == expected and len(expected) == 112  # official: 147 - 35 tokenizer
    assert sum(trainable.values()) == OFFICIAL_NON_TOKENIZER == 141_312
    assert vit.backbone.blocks[0].attn.qkv.q.scaling["default"] == pytest.approx(1 / math.sqrt(2))
    assert vit.backbone.blocks[0].attn.qkv.q.lora_dropout["default"].p == 0.25
    frozen = ("base_layer.weight", "pos_embed", "norm1", "norm2", "mlp.", "proj.")
    for n, p in vit.named_parameters():  # the official weights stay frozen
        if any(k in n for k in frozen):
            assert not p.requires_grad, n
    assert all(p.requires_grad for p in encoder.tokenize.parameters())


def test_class_token_options():
    env = resolve_env_config(EnvConfig(num_points=256))
    base = dict(name="lift3d", backbone="tiny", num_tokens=32, knn=16, update="lora",
                lora=LoRAConfig(train_extra=["cls_token", "cls_pos"]))
    encs = {}
    for option in ("backbone", "copy", "new"):
        torch.manual_seed(0)
        extra = {} if option != "backbone" else {"lora": LoRAConfig(train_extra=["cls_token"])}
        encs[option] = build_lift3d(EncoderConfig(**{**base, **extra}, class_token=option), env)
    vit = encs["copy"].lifted_vit
    torch.testing.assert_close(vit.cls_token, vit.backbone.cls_token)
    torch.testing.assert_close(vit.cls_pos, vit.backbone.pos_embed[:, :1])
    assert vit.cls_pos.requires_grad and not vit.backbone.cls_token.requires_grad
    assert not vit.backbone.pos_embed.requires_grad
    points = torch.rand(2, 256, 3)
    with torch.no_grad():  # a copy computes what the backbone's own token computes
        torch.testing.assert_close(encs["copy"].eval()(points), encs["backbone"].eval()(points))
    assert encs["backbone"].lifted_vit.backbone.cls_token.requires_grad
    new = encs["new"].lifted_vit
    for p in (new.cls_token, new.cls_pos):  # Lift3dCLIP: trunc_normal_(std=0.02)
        assert p.shape == (1, 1, new.embed_dim) and 0.01 < p.std().item() < 0.03
        assert p.abs().max().item() <= 2.0
    assert not torch.allclose(new.cls_token, new.backbone.cls_token)
    with pytest.raises(ValueError, match="class_token=copy"):
        build_lift3d(EncoderConfig(**base, class_token="backbone"), env)


def test_bad_lora_settings_are_reported_with_their_option():
    from lift3d_rl.models.checks import policy_problems

    cfg = PolicyConfig(encoder=EncoderConfig(update="lora",
        lora=LoRAConfig(rank=0, dropout=1.0, targets="qkvo", train_extra=["bias"])))
    text = "\n".join(policy_problems(cfg))
    for option in ("lora.rank=0", "lora.dropout=1.0", "lora.targets='qkvo'",
                   "lora.train_extra=['bias']"):
        assert f"policy.encoder.{option}" in text
    cfg = PolicyConfig(encoder=EncoderConfig(update="lora",
                                             lora=LoRAConfig(train_extra=["cls_pos"])))
    assert any("class_token=copy" in p for p in policy_problems(cfg))
    cfg.encoder.class_token = "copy"
    assert policy_problems(cfg) == []


def test_stage1_mae_shares_the_lora_config():
    from lift3d_rl.config import MAEModelConfig
    from lift3d_rl.models.mae import build_mae

    cfg = MAEModelConfig(decoder_dim=32, decoder_depth=1, decoder_heads=2,
                         lora=LoRAConfig(rank=2, alpha=1.0, rslora=True, targets="qkv_separate"))
    model = build_mae(cfg, 96)
    backbone = model.encoder.vit
    assert isinstance(backbone.blocks[0].attn.qkv, SplitQKV)
    assert all("lora_" in n for n, p in backbone.named_parameters() if p.requires_grad)
    merged = model.merged_backbone()
    assert type(merged.blocks[0].attn.qkv) is nn.Linear and not has_lora(merged)
    with pytest.raises(ValueError, match="mae.lora.train_extra"):
        build_mae(MAEModelConfig(lora=LoRAConfig(train_extra=["norm"])), 96)


def test_configs_saved_before_lora_had_its_section_still_load():
    from lift3d_rl.config import BCConfig
    from lift3d_rl.runs.config import bc_config_from_dict

    old = {"policy": {"encoder": {"update": "lora", "lora_rank": 8, "lora_alpha": 16.0,
                                  "lora_dropout": 0.1}}}
    cfg = bc_config_from_dict(old)
    assert isinstance(cfg, BCConfig) and "lora_rank" in old["policy"]["encoder"]  # not mutated
    assert cfg.policy.encoder.lora == LoRAConfig(rank=8, alpha=16.0, dropout=0.1)


# policy.encoder as a checkpoint saved it before LoRAConfig, lifting and class_token existed
ENCODER_BEFORE = {"name": "lift3d", "backbone": "tiny", "pretrained": False, "checkpoint": None,
                  "num_tokens": 128, "tokenizer_stages": 3, "knn": 64, "num_planes": 6,
                  "positional_embedding": "lifted", "update": "lora", "lora_rank": 4,
                  "lora_alpha": 8.0, "lora_dropout": 0.0, "pooling": "cls",
                  "normalize": "workspace"}


def test_an_old_checkpoint_config_upgrades_to_the_model_it_trained():
    """Old Lift3D runs lifted with the mirror faces: they must rebuild (and resume) with
    them, not silently with today's position faces; the filled-in fields compare equal to
    a config that sets the same values, so a resume with them is accepted."""
    import dataclasses

    from lift3d_rl.config import BCConfig, upgrade_config_dict
    from lift3d_rl.training.resume_checks import config_differences

    saved = dataclasses.asdict(BCConfig())
    saved["policy"]["encoder"] = dict(ENCODER_BEFORE)
    up = upgrade_config_dict(saved)
    enc = up["policy"]["encoder"]
    assert enc["lifting"] == "mirror" and enc["class_token"] == "backbone"
    assert enc["lora"] == dataclasses.asdict(LoRAConfig(rank=4, alpha=8.0, dropout=0.0))
    current = BCConfig()
    current.policy.encoder.update, current.policy.encoder.lifting = "lora", "mirror"
    assert config_differences(up, dataclasses.asdict(current)) == {}
    current.policy.encoder.lifting = "auto"  # today's default is a different model
    assert set(config_differences(up, dataclasses.asdict(current))) == {"policy.encoder.lifting"}
    saved["policy"]["encoder"]["name"] = "pointnet"  # no lifting: the default is kept
    assert upgrade_config_dict(saved)["policy"]["encoder"]["lifting"] == "auto"
