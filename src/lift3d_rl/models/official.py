"""The official Lift3D stage-1 encoder checkpoint, converted to timm's ViT-B/32 layout.

The official code (PKU-HMI-Lab/LIFT3D, ``lift3d/models/lift3d``) builds its point encoder
from two files of the Hugging Face repo ``jiayueru/Lift3d``:

* ``lift3d_clip_base.pth`` -- a flat state dict in the layout of ``Lift3dCLIP`` after
  ``apply_lora``: per block ``resblocks.i.attn.{q,k,v}_proj.{weight,bias,w_lora_A,w_lora_B}``
  (LoRA r = 2, alpha = 1, on q/k/v only), ``attn.proj``, ``ln_1``/``ln_2``,
  ``mlp.c_fc``/``mlp.c_proj``; its own ``cls_token`` and ``cls_pos`` (1, 1, 768); a final
  ``norm``; the Point-PN tokenizer ``patch_embed.EncP.*``; and CLIP's image stem
  (``conv1``, ``class_embedding``, ``positional_embedding``, ``ln_pre``, ``ln_post``),
  which the official forward never runs.
* ``ViT-B-32.pt`` -- OpenAI's CLIP TorchScript archive, of which only
  ``visual.positional_embedding`` (50, 768) is used: its 7 x 7 grid rows are the 2D
  positional embedding that the official encoder interpolates at projected point
  positions.

:func:`convert_official_checkpoint` merges the stage-1 LoRA into the q/k/v weights exactly
as the official ``merge_lora`` does (``W + alpha / sqrt(r) * B @ A``: the official scale is
``1/sqrt(2)``, not ``alpha/r``), concatenates q, k, v into timm's fused ``qkv`` and renames
the rest. The result has timm key names and means what it meant in the official model
provided the timm ViT is built with ``pre_norm=False`` (the official encoder applies no
``ln_pre``) and the Lift3D forward uses the backbone's class token + ``pos_embed[:, 0]``
(= ``cls_token + cls_pos``), ``pos_embed[:, 1:]`` as the lifted grid, the blocks, and
``norm`` on the output (no ``ln_post``, no projection), which is what
:class:`lift3d_rl.models.LiftedViT` does.

Not used: the Point-PN tokenizer (ours is a different module), ``class_embedding``, the
``.pth``'s own ``positional_embedding`` (the official forward reads ViT-B-32.pt's),
``ln_pre``, ``ln_post``. ``conv1`` becomes ``patch_embed.proj.weight`` for completeness
(never run on points).

Open question (cannot be settled without the real file): whether the released
``*_proj.weight`` already contain the LoRA delta (the official ``LinearLoRA`` merges in
place whenever the module is in ``eval()``; a file saved in eval mode would hold merged
weights, and the official loader would add the delta a second time). The converter
reproduces the official loader (delta added once to what the file holds).
``python -m lift3d_rl.models.check_official`` (:func:`check_lora_delta`) compares the stored
q/k/v with OpenAI's CLIP weights in ViT-B-32.pt and says which case the file is.
"""

from __future__ import annotations

import logging
import math
import re
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import torch

from lift3d_rl.models.hub import hub_file
from lift3d_rl.weights import read_state_dict

logger = logging.getLogger(__name__)

OFFICIAL_REPO = "jiayueru/Lift3d"
OFFICIAL_CHECKPOINT = "lift3d_clip_base.pth"
OFFICIAL_CLIP = "ViT-B-32.pt"
OFFICIAL_LORA_ALPHA = 1.0  # clip_loralib: lora_alpha=1, r=2, scaling = alpha / sqrt(r)
_PREFIXES = ("point_cloud_encoder.", "module.")  # official policy checkpoints, DDP saves
_RENAMES = (
    ("ln_1", "norm1"), ("ln_2", "norm2"), ("mlp.c_fc", "mlp.fc1"), ("mlp.c_proj", "mlp.fc2")
)
_BLOCK = re.compile(r"^resblocks\.(\d+)\.")


def _strip_prefixes(state: Mapping[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """Keep only the encoder's keys of a wrapped checkpoint and drop the wrapper prefix."""
    for prefix in _PREFIXES:
        if any(k.startswith(prefix) for k in state):
            return {k[len(prefix) :]: v for k, v in state.items() if k.startswith(prefix)}
    return dict(state)


def is_official_layout(state: Mapping[str, object]) -> bool:
    """Whether a state dict has the official ``Lift3dCLIP`` keys (``resblocks.*``, ``cls_pos``)."""
    keys = _strip_prefixes({k: v for k, v in state.items() if isinstance(v, torch.Tensor)})
    return "cls_pos" in keys or any(_BLOCK.match(k) for k in keys)


def _lora_merged(
    state: Mapping[str, torch.Tensor], name: str, alpha: float
) -> torch.Tensor:
    """``W + alpha / sqrt(r) * B @ A`` for the projection ``name`` (float32), or ``W``."""
    weight = state[f"{name}.weight"].float()
    a, b = state.get(f"{name}.w_lora_A"), state.get(f"{name}.w_lora_B")
    if (a is None) != (b is None):
        raise ValueError(f"official checkpoint has only one of {name}.w_lora_A / w_lora_B")
    if a is None or b is None:
        return weight
    rank = a.shape[0]
    if b.shape != (weight.shape[0], rank) or a.shape != (rank, weight.shape[1]):
        raise ValueError(
            f"{name}: LoRA shapes A {tuple(a.shape)}, B {tuple(b.shape)} do not fit the weight "
            f"{tuple(weight.shape)}"
        )
    return weight + (alpha / math.sqrt(rank)) * (b.float() @ a.float())


def _attention(state: Mapping[str, torch.Tensor], p: str, alpha: float) -> dict[str, torch.Tensor]:
    """Block ``p``'s attention in timm keys (``attn.qkv``, ``attn.proj``)."""
    if f"{p}attn.q_proj.weight" in state:  # stage-1 layout: split q/k/v (+ LoRA)
        qkv_w = torch.cat([_lora_merged(state, f"{p}attn.{n}_proj", alpha) for n in "qkv"])
        qkv_b = torch.cat([state[f"{p}attn.{n}_proj.bias"].float() for n in "qkv"])
        proj = "attn.proj"
    elif f"{p}attn.in_proj_weight" in state:  # after merge_lora: plain MultiheadAttention
        qkv_w, qkv_b = state[f"{p}attn.in_proj_weight"], state[f"{p}attn.in_proj_bias"]
        proj = "attn.out_proj"
    else:
        raise ValueError(
            f"official checkpoint lacks {p}attn.q_proj.weight (and {p}attn.in_proj_weight)"
        )
    t = "blocks." + p.split(".")[1] + "."
    return {
        t + "attn.qkv.weight": qkv_w,
        t + "attn.qkv.bias": qkv_b,
        t + "attn.proj.weight": state[f"{p}{proj}.weight"],
        t + "attn.proj.bias": state[f"{p}{proj}.bias"],
    }


def _grid_rows(
    state: Mapping[str, torch.Tensor], positional_embedding: torch.Tensor | None
) -> torch.Tensor:
    """The ``(L - 1, D)`` grid rows of the 2D positional embedding."""
    if positional_embedding is None:
        if "positional_embedding" not in state:
            raise ValueError(
                "no positional embedding: pass positional_embedding= (ViT-B-32.pt's "
                "visual.positional_embedding, see load_clip_positional_embedding)"
            )
        logger.warning(
            "using the checkpoint's own positional_embedding; the official encoder reads "
            "ViT-B-32.pt's visual.positional_embedding instead"
        )
        positional_embedding = state["positional_embedding"]
    return positional_embedding.reshape(-1, positional_embedding.shape[-1])[1:]


def convert_official_checkpoint(
    state_dict: Mapping[str, torch.Tensor],
    positional_embedding: torch.Tensor | None = None,
    *,
    lora_alpha: float = OFFICIAL_LORA_ALPHA,
) -> dict[str, torch.Tensor]:
    """Convert an official Lift3D encoder state dict to timm ViT key names.

    Accepts the stage-1 file ``lift3d_clip_base.pth`` (split q/k/v + LoRA), the merged
    layout (``attn.in_proj_weight``), and official policy checkpoints (keys under
    ``point_cloud_encoder.``; their stage-2 LoRA is merged the same way).

    Args:
        state_dict: the official state dict (any float dtype; CPU tensors).
        positional_embedding: ViT-B-32.pt's ``visual.positional_embedding``, ``(L, D)`` or
            ``(1, L, D)`` with ``L = 1 + G * G`` (``(50, 768)`` for ViT-B/32); row 0 is
            replaced by the checkpoint's ``cls_pos``. ``None`` falls back to the
            checkpoint's own ``positional_embedding`` (with a warning).
        lora_alpha: LoRA alpha; the scale is ``lora_alpha / sqrt(r)`` with ``r`` read from
            the shapes (official: alpha 1, r 2, scale ``1/sqrt(2)``).

    Returns:
        float32 tensors under timm names: ``cls_token`` (1, 1, D), ``pos_embed``
        (1, L, D), ``blocks.i.{norm1, attn.qkv, attn.proj, norm2, mlp.fc1, mlp.fc2}.*``,
        ``norm.*`` and, if present, ``patch_embed.proj.weight``. Load it with
        ``strict=False`` into a timm ``vit_base_patch32_clip_quickgelu_224`` built with
        ``pre_norm=False, num_classes=0``.

    Raises:
        ValueError: a required key is missing, or shapes do not fit.

    Examples:
        >>> import torch
        >>> d, s = 8, {"cls_token": torch.zeros(1, 1, 8), "cls_pos": torch.ones(1, 1, 8),
        ...            "norm.weight": torch.ones(8), "norm.bias": torch.zeros(8)}
        >>> for n in "qkv":
        ...     s[f"resblocks.0.attn.{n}_proj.weight"] = torch.zeros(d, d)
        ...     s[f"resblocks.0.attn.{n}_proj.bias"] = torch.zeros(d)
        ...     s[f"resblocks.0.attn.{n}_proj.w_lora_A"] = torch.ones(2, d)
        ...     s[f"resblocks.0.attn.{n}_proj.w_lora_B"] = torch.ones(d, 2)
        >>> for k in ("attn.proj", "ln_1", "ln_2", "mlp.c_fc", "mlp.c_proj"):
        ...     s[f"resblocks.0.{k}.weight"] = torch.eye(d)
        ...     s[f"resblocks.0.{k}.bias"] = torch.zeros(d)
        >>> out = convert_official_checkpoint(s, torch.zeros(5, d))
        >>> qkv = out["blocks.0.attn.qkv.weight"]  # 0 + (1/sqrt(2)) * (B @ A = 2)
        >>> qkv.shape, round(qkv[0, 0].item(), 4)
        (torch.Size([24, 8]), 1.4142)
        >>> out["pos_embed"].shape, out["pos_embed"][0, 0, 0].item()
        (torch.Size([1, 5, 8]), 1.0)
    """
    state = _strip_prefixes(state_dict)
    blocks = _block_indices(state)
    out = _embeddings(state, positional_embedding)
    for i in blocks:
        out.update(_block_tensors(state, i, lora_alpha))
    used = len([k for k in state if _BLOCK.match(k)]) + 6
    logger.info("converted official Lift3D checkpoint: %d blocks, width %d; %d tensors not "
                "used (Point-PN tokenizer, CLIP image stem)", len(blocks),
                out["cls_token"].shape[-1], max(0, len(state) - used))
    return {k: v.detach().float().contiguous() for k, v in out.items()}


def _block_indices(state: Mapping[str, torch.Tensor]) -> list[int]:
    """The blocks ``0..N-1`` of an official encoder state dict (``ValueError`` if not one)."""
    missing = [k for k in ("cls_token", "cls_pos", "norm.weight", "norm.bias") if k not in state]
    if missing:
        raise ValueError(f"not an official Lift3D encoder checkpoint: lacks {missing}")
    blocks = sorted({int(m.group(1)) for k in state if (m := _BLOCK.match(k))})
    if not blocks or blocks != list(range(len(blocks))):
        raise ValueError(f"official checkpoint blocks must be resblocks.0..N-1; found {blocks}")
    return blocks


def _embeddings(state: Mapping[str, torch.Tensor],
                positional_embedding: torch.Tensor | None) -> dict[str, torch.Tensor]:
    """The tensors outside the blocks in timm keys: ``cls_token``, ``pos_embed`` (the
    checkpoint's ``cls_pos``, then the grid rows), ``norm.*``, ``patch_embed.proj.weight``."""
    cls_pos = state["cls_pos"].float()
    dim = cls_pos.shape[-1]
    rows = _grid_rows(state, positional_embedding).float()
    if rows.shape[-1] != dim or math.isqrt(rows.shape[0]) ** 2 != rows.shape[0]:
        raise ValueError(
            f"positional embedding grid {tuple(rows.shape)} does not fit width {dim} "
            "(expected (1 + G*G, D), e.g. (50, 768))"
        )
    out = {
        "cls_token": state["cls_token"].reshape(1, 1, dim),
        "pos_embed": torch.cat([cls_pos.reshape(1, 1, dim), rows.unsqueeze(0)], dim=1),
        "norm.weight": state["norm.weight"],
        "norm.bias": state["norm.bias"],
    }
    if "conv1.weight" in state:
        out["patch_embed.proj.weight"] = state["conv1.weight"]
    return out


def _block_tensors(state: Mapping[str, torch.Tensor], i: int,
                   lora_alpha: float) -> dict[str, torch.Tensor]:
    """Block ``i`` in timm keys: its attention (LoRA merged), norms and MLP."""
    p = f"resblocks.{i}."
    out = _attention(state, p, lora_alpha)
    for src, dst in _RENAMES:
        for leaf in ("weight", "bias"):
            key = f"{p}{src}.{leaf}"
            if key not in state:
                raise ValueError(f"official checkpoint lacks {key}")
            out[f"blocks.{i}.{dst}.{leaf}"] = state[key]
    return out


def load_clip_positional_embedding(path: str | Path) -> torch.Tensor:
    """``visual.positional_embedding`` ``(L, D)`` float32 from OpenAI's ``ViT-B-32.pt``.

    The file is a TorchScript archive (``torch.jit.load``, which runs the archive's own
    TorchScript code, as OpenAI's ``clip.load`` does); a plain state-dict file with the
    same key is accepted too.
    """
    return clip_state(path, ("visual.positional_embedding",))["visual.positional_embedding"]


def clip_state(path: str | Path, need: Sequence[str] = ()) -> dict[str, torch.Tensor]:
    """The tensors ``need`` (or every ``visual.*`` tensor if ``need`` is empty) of a CLIP file."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"CLIP file {str(path)!r} not found")
    try:
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", "`torch.jit.load` is deprecated", FutureWarning)
            state = torch.jit.load(str(path), map_location="cpu").state_dict()
    except RuntimeError:
        state = torch.load(path, map_location="cpu", weights_only=True)
        if not isinstance(state, dict):
            raise ValueError(f"{path} is neither a TorchScript archive nor a state dict") from None
    absent = [k for k in need if k not in state]
    if absent:
        raise ValueError(f"{path} has no {absent} (is it OpenAI's CLIP ViT-B-32.pt?)")
    keys = need or [k for k in state if k.startswith("visual.")]
    return {k: state[k].detach().float() for k in keys}


def read_official_checkpoint(path: str | Path) -> dict[str, torch.Tensor]:
    """The raw state dict of ``lift3d_clip_base.pth`` (``weights_only``, CPU)."""
    return read_state_dict(path)


_WHAT = f"backbone 'lift3d_official_clip' (the official Lift3D stage-1 encoder, {OFFICIAL_REPO})"


def official_checkpoint_file() -> str:
    """Path of ``lift3d_clip_base.pth`` in the hub cache (downloaded once if missing).

    Raises:
        WeightsUnavailableError: not cached and not obtainable from the hub.
    """
    return hub_file(OFFICIAL_REPO, [OFFICIAL_CHECKPOINT], what=_WHAT)


def official_clip_file(checkpoint: str | Path | None = None) -> str:
    """Path of ``ViT-B-32.pt``: next to ``checkpoint`` if there, else hub cache / hub.

    The official code keeps both files in one folder (``lift3d/models/lift3d/ckpt``), so a
    local ``lift3d_clip_base.pth`` is expected to have its ``ViT-B-32.pt`` beside it.

    Raises:
        WeightsUnavailableError: not local and not obtainable from the hub.
    """
    hints: Sequence[str] = ()
    if checkpoint is not None:
        sibling = Path(checkpoint).with_name(OFFICIAL_CLIP)
        if sibling.is_file():
            return str(sibling)
        hints = (f"put {OFFICIAL_CLIP} (OpenAI CLIP) next to {checkpoint}",)
    what = f"{_WHAT}: its positional embedding ({OFFICIAL_CLIP})"
    return hub_file(OFFICIAL_REPO, [OFFICIAL_CLIP], what=what, hints=hints)


def load_official_stage1(checkpoint: str | Path | None = None) -> dict[str, torch.Tensor]:
    """The official stage-1 encoder in timm layout.

    Args:
        checkpoint: a local ``lift3d_clip_base.pth`` (or official policy checkpoint);
            ``None`` fetches it from ``jiayueru/Lift3d`` (cache first). ``ViT-B-32.pt``
            comes from :func:`official_clip_file`.
    """
    ckpt = str(checkpoint) if checkpoint is not None else official_checkpoint_file()
    state = read_official_checkpoint(ckpt)
    pos = load_clip_positional_embedding(official_clip_file(checkpoint))
    return convert_official_checkpoint(state, pos)


@dataclass(frozen=True)
class LoraCheck:
    """How the stored q/k/v weights relate to OpenAI CLIP's (see :func:`check_lora_delta`).

    Attributes:
        to_clip: max ``|W_file - W_clip|`` over all blocks and q/k/v.
        to_clip_plus_delta: max ``|W_file - (W_clip + s B A)|``.
        delta: max ``|s B A|``.
        verdict: ``"unmerged"`` (the file holds CLIP's weights; the official loader adds
            the LoRA delta once), ``"merged"`` (the file already holds CLIP + delta; the
            official loader adds it twice), ``"no-delta"`` (LoRA B is zero) or
            ``"differs"`` (the base weights are not OpenAI CLIP's).
    """

    to_clip: float
    to_clip_plus_delta: float
    delta: float
    verdict: str


def check_lora_delta(
    state_dict: Mapping[str, torch.Tensor],
    clip_state: Mapping[str, torch.Tensor],
    *,
    lora_alpha: float = OFFICIAL_LORA_ALPHA,
) -> LoraCheck:
    """Compare the stage-1 q/k/v weights with CLIP's ``in_proj_weight`` rows.

    Args:
        state_dict: ``lift3d_clip_base.pth`` (split q/k/v + LoRA layout).
        clip_state: ViT-B-32.pt tensors with
            ``visual.transformer.resblocks.i.attn.in_proj_weight`` ``(3D, D)``.
        lora_alpha: LoRA alpha (official 1).
    """
    state = _strip_prefixes(state_dict)
    to_clip = to_merged = delta = 0.0
    blocks = sorted({int(m.group(1)) for k in state if (m := _BLOCK.match(k))})
    if not blocks or f"resblocks.{blocks[0]}.attn.q_proj.w_lora_A" not in state:
        raise ValueError("the check needs the stage-1 layout (attn.{q,k,v}_proj.w_lora_A/B)")
    for i in blocks:
        clip_w = clip_state[f"visual.transformer.resblocks.{i}.attn.in_proj_weight"].float()
        for j, n in enumerate("qkv"):
            name = f"resblocks.{i}.attn.{n}_proj"
            w = state[f"{name}.weight"].float()
            base = clip_w[j * w.shape[0] : (j + 1) * w.shape[0]]
            d = _lora_merged(state, name, lora_alpha) - w
            to_clip = max(to_clip, (w - base).abs().max().item())
            to_merged = max(to_merged, (w - base - d).abs().max().item())
            delta = max(delta, d.abs().max().item())
    tol = 0.1 * delta
    if delta == 0.0:
        verdict = "no-delta"
    elif to_clip <= tol:
        verdict = "unmerged"
    elif to_merged <= tol:
        verdict = "merged"
    else:
        verdict = "differs"
    return LoraCheck(to_clip, to_merged, delta, verdict)
