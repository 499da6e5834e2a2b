"""Parameter-update strategies for the lifted backbone, LoRA through peft.

* ``"lora"`` (paper default): LoRA adapters on each block's fused ``attn.qkv`` projection
  (the official code adapts q, k and v, not the output projection); only the adapters
  train in the backbone.
* ``"frozen"``: no backbone parameter trains (class token, positional grid and norms
  included).
* ``"full"``: every backbone parameter trains.

In every strategy the tokenizer, the positional-embedding MLP of the ``"learned"``
ablation and the policy head train; this module only touches the backbone. Scaling is
peft's ``alpha / r`` (the official code used ``alpha / sqrt(r)``; set
``use_rslora=True`` to match it).
"""

from __future__ import annotations

from torch import nn

UPDATE_STRATEGIES = ("lora", "frozen", "full")
LORA_TARGETS = ("qkv",)
_LORA_MARK = "lora_"


def inject_lora(
    backbone: nn.Module,
    *,
    rank: int,
    alpha: float,
    dropout: float = 0.0,
    targets: tuple[str, ...] = LORA_TARGETS,
    use_rslora: bool = False,
) -> nn.Module:
    """Inject fresh LoRA adapters (B = 0, so outputs are unchanged) in place.

    Args:
        backbone: a timm ViT.
        rank: LoRA rank ``r`` (>= 1).
        alpha: LoRA alpha.
        dropout: dropout on the adapter input.
        targets: module-name suffixes to adapt.
        use_rslora: scale by ``alpha / sqrt(r)`` instead of ``alpha / r``.

    Returns:
        The same module, with ``peft`` LoRA layers in place of the targets.
    """
    import peft

    if rank < 1:
        raise ValueError(f"lora_rank must be >= 1; got {rank}")
    if has_lora(backbone):
        raise ValueError("the backbone already has LoRA adapters; merge_lora() them first")
    config = peft.LoraConfig(
        r=rank,
        lora_alpha=alpha,
        lora_dropout=dropout,
        target_modules=list(targets),
        use_rslora=use_rslora,
    )
    return peft.inject_adapter_in_model(config, backbone)


def has_lora(module: nn.Module) -> bool:
    """Whether ``module`` contains peft LoRA layers."""
    from peft.tuners.lora import LoraLayer

    return any(isinstance(m, LoraLayer) for m in module.modules())


def merge_lora(module: nn.Module) -> int:
    """Merge every LoRA adapter into its base weight and remove the adapter, in place.

    The merged model computes the same function. The merged base weights keep their
    ``requires_grad`` flags (frozen under ``"lora"``), so a fresh adapter can be injected
    next (the paper's stage-1 -> stage-2 hand-over).

    Returns:
        The number of merged layers.
    """
    from peft.tuners.lora import LoraLayer

    merged = 0
    for parent in list(module.modules()):
        for name, child in list(parent.named_children()):
            if isinstance(child, LoraLayer):
                child.merge()
                setattr(parent, name, child.get_base_layer())
                merged += 1
    for sub in module.modules():  # peft's bookkeeping, stale once every adapter is merged
        if "peft_config" in sub.__dict__:
            del sub.peft_config
    return merged


def apply_update_strategy(
    backbone: nn.Module,
    update: str,
    *,
    rank: int = 4,
    alpha: float = 8.0,
    dropout: float = 0.0,
) -> nn.Module:
    """Set which backbone parameters train (injecting LoRA for ``"lora"``).

    Args:
        backbone: a timm ViT (modified in place).
        update: one of :data:`UPDATE_STRATEGIES`.
        rank, alpha, dropout: LoRA settings (``"lora"`` only).

    Returns:
        The backbone.
    """
    if update not in UPDATE_STRATEGIES:
        raise ValueError(
            f"unknown update strategy {update!r}; expected one of {list(UPDATE_STRATEGIES)} "
            "(set policy.encoder.update=...)"
        )
    if update == "lora":
        inject_lora(backbone, rank=rank, alpha=alpha, dropout=dropout)
    for name, param in backbone.named_parameters():
        param.requires_grad_(update == "full" or (update == "lora" and _LORA_MARK in name))
    return backbone


def restart_lora(
    backbone: nn.Module, *, rank: int = 4, alpha: float = 8.0, dropout: float = 0.0
) -> nn.Module:
    """Merge the current adapters into the backbone, then start fresh trainable ones.

    The paper's hand-over from the pretraining stage (its LoRA merged into the ViT) to
    imitation learning (a new LoRA). Outputs are unchanged by the call.
    """
    merge_lora(backbone)
    return apply_update_strategy(backbone, "lora", rank=rank, alpha=alpha, dropout=dropout)
