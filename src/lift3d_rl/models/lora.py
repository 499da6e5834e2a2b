"""Parameter-update strategies for a ViT backbone, LoRA through peft.

* ``"lora"`` (paper default): LoRA adapters on each block's attention input projection
  (q, k and v, not the output projection, like the official code); the adapters train,
  plus the backbone tensors named in :attr:`LoRAConfig.train_extra`.
* ``"frozen"``: no backbone parameter trains (class token, positional grid and norms
  included).
* ``"full"``: every backbone parameter trains.

In every strategy the tokenizer, the positional-embedding MLP of the ``"learned"``
ablation and the policy head train; this module only touches the backbone.

**Adapter layouts** (:attr:`LoRAConfig.targets`). timm fuses q, k and v into one
``attn.qkv`` Linear ``(3d, d)``.

* ``"qkv_fused"``: one peft adapter on the fused layer, ``ΔW = B A`` with ``A (r, d)`` and
  ``B (3d, r)``: one rank-r update shared by q, k and v.
* ``"qkv_separate"``: the official layout, three rank-r adapters, one per projection. The fused
  layer is split into three Linear layers (:class:`SplitQKV`, outputs concatenated, so
  timm's attention is untouched) and peft adapts each one: ``ΔW = [B_q A_q; B_k A_k;
  B_v A_v]``, i.e. a block-diagonal ``B`` under a stacked ``A``. Each projection has its own
  dropout mask, as the official three ``LinearLoRA`` layers do. This is *not* peft at rank
  ``3r`` on the fused layer: that has a dense ``B (3d, 3r)`` (q's output mixes all 3r
  directions; twice the parameters), one dropout mask, and scale ``alpha / sqrt(3r)``.
  :func:`merge_lora` folds the adapters in and fuses q, k, v back into timm's ``qkv``.

Scaling is ``alpha / r`` (peft's default) or ``alpha / sqrt(r)`` with
``LoRAConfig.rslora`` (the official code's). Dropout (on the adapter input) acts in train
mode only.
"""

from __future__ import annotations

import re

import torch
from torch import nn

from lift3d_rl.config import LoRAConfig

UPDATE_STRATEGIES = ("lora", "frozen", "full")
LORA_TARGETS = ("qkv_fused", "qkv_separate")
# Backbone tensors that may train next to the adapters. "cls_pos" is not a backbone
# tensor of its own (the class position is row 0 of the PE grid): the lifted encoder
# trains its own copy (policy.encoder.class_token=copy|new).
TRAIN_EXTRA = ("qkv_bias", "cls_token", "cls_pos", "norm")
_LORA_MARK = "lora_"
_QKV_BIAS = re.compile(r"(^|\.)qkv(\.[qkv])?(\.base_layer)?\.bias$")
_SPLIT_TARGETS = r"(.*\.)?qkv\.[qkv]"  # peft full-matches a string target on module names


def lora_config_problems(cfg: LoRAConfig, prefix: str) -> list[str]:
    """Problems of a :class:`~lift3d_rl.config.LoRAConfig`, each naming its option."""
    out = []
    if not isinstance(cfg.rank, int) or cfg.rank < 1:
        out.append(f"{prefix}.rank={cfg.rank!r}: must be an integer >= 1")
    if not cfg.alpha > 0:
        out.append(f"{prefix}.alpha={cfg.alpha!r}: must be > 0")
    if not 0 <= cfg.dropout < 1:
        out.append(f"{prefix}.dropout={cfg.dropout!r}: must be in [0, 1)")
    if cfg.targets not in LORA_TARGETS:
        out.append(f"{prefix}.targets={cfg.targets!r}: unknown; expected one of "
                   f"{list(LORA_TARGETS)}")
    bad = [e for e in cfg.train_extra if e not in TRAIN_EXTRA]
    if bad:
        out.append(f"{prefix}.train_extra={list(cfg.train_extra)!r}: unknown {bad}; "
                   f"expected a subset of {list(TRAIN_EXTRA)}")
    elif len(set(cfg.train_extra)) != len(cfg.train_extra):
        out.append(f"{prefix}.train_extra={list(cfg.train_extra)!r}: repeated entries")
    return out


def lora_scale(cfg: LoRAConfig) -> float:
    """The factor on ``B A``: ``alpha / sqrt(r)`` with ``rslora``, else ``alpha / r``."""
    return cfg.alpha / (cfg.rank**0.5 if cfg.rslora else cfg.rank)


class SplitQKV(nn.Module):
    """A fused ``qkv`` Linear as three Linear layers ``q``, ``k``, ``v``, outputs concatenated.

    Computes what the fused layer computes (same weights, row blocks ``[0:d]``, ``[d:2d]``,
    ``[2d:3d]``); it exists so that each projection can carry its own adapter.
    """

    q: nn.Module  # nn.Linear, or peft's LoRA layer around it once adapters are injected
    k: nn.Module
    v: nn.Module

    def __init__(self, fused: nn.Linear) -> None:
        super().__init__()
        if fused.out_features % 3:
            raise ValueError(f"a fused qkv layer has 3 * d outputs; got {fused.out_features}")
        self.in_features, self.out_features = fused.in_features, fused.out_features
        d = fused.out_features // 3
        for i, name in enumerate("qkv"):
            part = nn.Linear(fused.in_features, d, bias=fused.bias is not None,
                             device=fused.weight.device, dtype=fused.weight.dtype)
            with torch.no_grad():
                part.weight.copy_(fused.weight[i * d:(i + 1) * d])
                part.weight.requires_grad_(fused.weight.requires_grad)
                if fused.bias is not None:
                    part.bias.copy_(fused.bias[i * d:(i + 1) * d])
                    part.bias.requires_grad_(fused.bias.requires_grad)
            setattr(self, name, part)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.cat([self.q(x), self.k(x), self.v(x)], dim=-1)

    def fuse(self) -> nn.Linear:
        """The equivalent fused Linear (the parts must be plain Linear layers: merge first)."""
        parts = [p for p in (self.q, self.k, self.v) if type(p) is nn.Linear]
        if len(parts) != 3:
            raise ValueError("SplitQKV.fuse(): merge the LoRA adapters first (merge_lora)")
        q = parts[0]
        fused = nn.Linear(self.in_features, self.out_features, bias=q.bias is not None,
                          device=q.weight.device, dtype=q.weight.dtype)
        with torch.no_grad():
            fused.weight.copy_(torch.cat([p.weight for p in parts]))
            fused.weight.requires_grad_(q.weight.requires_grad)
            if q.bias is not None:
                fused.bias.copy_(torch.cat([p.bias for p in parts]))
                fused.bias.requires_grad_(q.bias.requires_grad)
        return fused


def _fused_qkv_layers(backbone: nn.Module) -> list[tuple[nn.Module, nn.Linear]]:
    """``(attention module, its qkv Linear)`` for every block (timm names it ``qkv``)."""
    return [(m, qkv) for m in backbone.modules()
            if isinstance(qkv := getattr(m, "qkv", None), nn.Linear)]


def inject_lora(backbone: nn.Module, lora: LoRAConfig) -> nn.Module:
    """Inject fresh LoRA adapters (B = 0, so outputs are unchanged) in place.

    Args:
        backbone: a timm ViT.
        lora: rank, alpha, scaling, dropout and layout (``targets``).

    Returns:
        The same module, with peft LoRA layers on the q/k/v projections.

    Raises:
        ValueError: a bad LoRA setting, a backbone that already has adapters, or one with no
            ``qkv`` projection.
    """
    import peft

    problems = lora_config_problems(lora, "lora")
    if problems:
        raise ValueError("; ".join(problems))
    if has_lora(backbone):
        raise ValueError("the backbone already has LoRA adapters; merge_lora() them first")
    layers = _fused_qkv_layers(backbone)
    if not layers:
        raise ValueError(f"{type(backbone).__name__} has no attention 'qkv' Linear to adapt")
    if lora.targets == "qkv_separate":
        for attn, qkv in layers:
            attn.qkv = SplitQKV(qkv)
    config = peft.LoraConfig(
        r=lora.rank,
        lora_alpha=lora.alpha,
        lora_dropout=lora.dropout,
        target_modules=["qkv"] if lora.targets == "qkv_fused" else _SPLIT_TARGETS,
        use_rslora=lora.rslora,
    )
    return peft.inject_adapter_in_model(config, backbone)


def has_lora(module: nn.Module) -> bool:
    """Whether ``module`` contains peft LoRA layers."""
    from peft.tuners.lora import LoraLayer

    return any(isinstance(m, LoraLayer) for m in module.modules())


def merge_lora(module: nn.Module) -> int:
    """Merge every LoRA adapter into its base weight and remove the adapter, in place.

    The merged model computes the same function, in timm's layout again (split q/k/v
    projections are fused back into ``qkv``). The merged base weights keep their
    ``requires_grad`` flags (frozen under ``"lora"``), so a fresh adapter can be injected
    next (the paper's stage-1 -> stage-2 hand-over).

    Returns:
        The number of merged adapters (3 per block for ``targets="qkv_separate"``).
    """
    from peft.tuners.lora import LoraLayer

    merged = 0
    for parent in list(module.modules()):
        for name, child in list(parent.named_children()):
            if isinstance(child, LoraLayer):
                child.merge()
                setattr(parent, name, child.get_base_layer())
                merged += 1
    for parent in list(module.modules()):
        if isinstance(qkv := getattr(parent, "qkv", None), SplitQKV):
            parent.qkv = qkv.fuse()
    for sub in module.modules():  # peft's bookkeeping, stale once every adapter is merged
        if "peft_config" in sub.__dict__:
            del sub.peft_config
    return merged


def trains_with_lora(name: str, train_extra: list[str] | tuple[str, ...]) -> bool:
    """Whether backbone parameter ``name`` trains under ``"lora"`` with ``train_extra``."""
    if _LORA_MARK in name:
        return True
    return (("qkv_bias" in train_extra and _QKV_BIAS.search(name) is not None)
            or ("cls_token" in train_extra and name == "cls_token")
            or ("norm" in train_extra and name in ("norm.weight", "norm.bias")))


def apply_update_strategy(
    backbone: nn.Module, update: str, lora: LoRAConfig | None = None
) -> nn.Module:
    """Set which backbone parameters train (injecting LoRA for ``"lora"``).

    Args:
        backbone: a timm ViT (modified in place).
        update: one of :data:`UPDATE_STRATEGIES`.
        lora: the LoRA settings (``"lora"`` only; default :class:`LoRAConfig`). Its
            ``"cls_pos"`` extra is left to the caller (the backbone has no separate class
            position tensor).

    Returns:
        The backbone.
    """
    if update not in UPDATE_STRATEGIES:
        raise ValueError(
            f"unknown update strategy {update!r}; expected one of {list(UPDATE_STRATEGIES)} "
            "(set policy.encoder.update=...)"
        )
    lora = lora if lora is not None else LoRAConfig()
    if update == "lora":
        inject_lora(backbone, lora)
    for name, param in backbone.named_parameters():
        param.requires_grad_(
            update == "full" or (update == "lora" and trains_with_lora(name, lora.train_extra))
        )
    return backbone


def restart_lora(backbone: nn.Module, lora: LoRAConfig | None = None) -> nn.Module:
    """Merge the current adapters into the backbone, then start fresh trainable ones.

    The paper's hand-over from the pretraining stage (its LoRA merged into the ViT) to
    imitation learning (a new LoRA). Outputs are unchanged by the call.
    """
    merge_lora(backbone)
    return apply_update_strategy(backbone, "lora", lora)
