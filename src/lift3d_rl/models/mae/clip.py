"""Text-conditioned CLIP attention maps: where in the image is the task's text about?

The paper uses CLIP to turn the task description into an image attention map, without
saying how. Here: **dense CLIP similarity through the value path of the last vision
block** (MaskCLIP, Zhou et al., ECCV 2022; the residual- and FFN-free variant of ClearCLIP,
Lan et al., ECCV 2024). CLIP's pooled image embedding is built by the class token's
attention over the patches; a patch's own *value* vector, taken through the block's
output projection, the final LayerNorm and the visual projection, lands in the joint
image-text space, so its cosine similarity with the text embedding says how much that
patch shows what the text names. No gradients, one forward per image:

1. resize the frame to CLIP's input side and normalise with CLIP's mean/std;
2. run the vision tower up to the last block; there take ``out_proj(v_proj(ln_1(h)))``
   for every patch (the query-key attention, the residual and the MLP are skipped);
3. ``post_layernorm`` + ``visual_projection``, cosine similarity with the projected text
   embedding of the task text;
4. min-max normalise each image's map to [0, 1] (so the paper's threshold 0.5 means
   "in the upper half of this image's similarities").

The map has CLIP's patch grid (7 x 7 for ViT-B/32);
:func:`~lift3d_rl.models.mae.masking.patch_scores` resizes it bilinearly to the image
and averages it per backbone patch, as the paper says.

Weights come from the Hugging Face hub through ``transformers`` (``from_pretrained``:
cache first; ``HF_HOME``, ``HF_HUB_OFFLINE`` and ``HF_ENDPOINT`` respected) or from a
local directory saved with ``save_pretrained``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import torch
import torch.nn.functional as F
from torch import nn

if TYPE_CHECKING:
    from transformers import CLIPModel

__all__ = ["CLIP_MEAN", "CLIP_STD", "ClipAttention", "ClipUnavailableError", "load_clip"]

CLIP_MEAN = (0.48145466, 0.4578275, 0.40821073)
CLIP_STD = (0.26862954, 0.26130258, 0.27577711)


class ClipUnavailableError(RuntimeError):
    """The CLIP weights could not be loaded (offline, unknown id, no local copy)."""


class ClipAttention(nn.Module):
    """Frames + task texts -> ``(B, g, g)`` attention maps in [0, 1].

    Args:
        model: a ``transformers.CLIPModel`` (eval mode, frozen).
        tokenizer: its tokenizer (callable on a list of strings).
    """

    mean: torch.Tensor  # buffers, (1, 3, 1, 1)
    std: torch.Tensor

    def __init__(self, model: CLIPModel, tokenizer: Any) -> None:
        super().__init__()
        self.model = model.eval().requires_grad_(False)
        self.tokenizer = tokenizer
        vision = model.config.vision_config
        self.image_size = int(vision.image_size)
        self.grid = self.image_size // int(vision.patch_size)
        self.register_buffer("mean", torch.tensor(CLIP_MEAN).view(1, 3, 1, 1))
        self.register_buffer("std", torch.tensor(CLIP_STD).view(1, 3, 1, 1))

    @classmethod
    def from_pretrained(cls, name_or_path: str) -> ClipAttention:
        """Load a CLIP model and tokenizer by hub id or local directory.

        Raises:
            ClipUnavailableError: offline without a cached copy, unknown id, or a bad
                directory; the message names the three ways out.
        """
        return load_clip(name_or_path, used_for="affordance.source=clip",
                         local_key="affordance.clip_model",
                         instead="affordance.source=sim (simulator frames) or "
                         "affordance.source=random")

    @torch.no_grad()
    def text_embeddings(self, texts: list[str]) -> torch.Tensor:
        """``(B, E)`` unit-norm projected text embeddings."""
        device = self.mean.device
        tokens = self.tokenizer(texts, padding=True, truncation=True, return_tensors="pt")
        out = self.model.get_text_features(input_ids=tokens["input_ids"].to(device),
                                           attention_mask=tokens["attention_mask"].to(device))
        emb = out if torch.is_tensor(out) else out.pooler_output
        return F.normalize(emb, dim=-1)

    @torch.no_grad()
    def patch_embeddings(self, pixels: torch.Tensor) -> torch.Tensor:
        """``(B, S, S, 3)`` uint8 -> ``(B, g * g, E)`` unit-norm dense patch embeddings."""
        x = pixels.to(self.mean.device).permute(0, 3, 1, 2).float() / 255.0
        x = F.interpolate(x, size=(self.image_size, self.image_size), mode="bilinear",
                          antialias=True, align_corners=False)
        x = (x - self.mean) / self.std
        vision = self.model.vision_model
        h = vision.pre_layrnorm(vision.embeddings(x))
        layers = vision.encoder.layers
        for layer in layers[:-1]:
            h = layer(h, None)
            h = h[0] if isinstance(h, tuple) else h
        last = layers[-1]
        v = last.self_attn.out_proj(last.self_attn.v_proj(last.layer_norm1(h)))[:, 1:]
        return F.normalize(self.model.visual_projection(vision.post_layernorm(v)), dim=-1)

    @torch.no_grad()
    def forward(self, pixels: torch.Tensor, texts: list[str]) -> torch.Tensor:
        """Attention maps of the frames for their texts.

        Args:
            pixels: ``(B, S, S, 3)`` uint8 frames (any side; resized to CLIP's).
            texts: ``B`` task texts.

        Returns:
            ``(B, g, g)`` float in [0, 1] on CLIP's patch grid (CPU).
        """
        if len(texts) != pixels.shape[0]:
            raise ValueError(f"{pixels.shape[0]} frames but {len(texts)} texts")
        sim = torch.einsum("bne,be->bn", self.patch_embeddings(pixels), self.text_embeddings(texts))
        lo, hi = sim.amin(1, keepdim=True), sim.amax(1, keepdim=True)
        maps = (sim - lo) / (hi - lo).clamp(min=1e-8)
        return maps.reshape(-1, self.grid, self.grid).cpu()


def load_clip(name_or_path: str, *, used_for: str, local_key: str,
              instead: str) -> ClipAttention:
    """A CLIP model and tokenizer by hub id or local directory, as :class:`ClipAttention`.

    The one loader of the stage-1 affordance maps and the text conditioning
    (:mod:`lift3d_rl.models.conditioning`); the arguments only word the errors.

    Args:
        name_or_path: a hub id (cache first) or a directory saved with ``save_pretrained``.
        used_for: the setting that needs CLIP (e.g. ``"affordance.source=clip"``).
        local_key: the config key that takes a local directory instead.
        instead: the settings that need no CLIP.

    Raises:
        ImportError: ``transformers`` is not installed (names the extra).
        ClipUnavailableError: offline without a cached copy, unknown id, or a bad
            directory; the message names the three ways out.
    """
    try:
        from transformers import AutoTokenizer, CLIPModel
    except ImportError:
        raise ImportError(f"{used_for} needs transformers: pip install 'lift3d_rl[frames]' "
                          f"(or use {instead})") from None
    try:
        model = CLIPModel.from_pretrained(name_or_path)
        tokenizer = AutoTokenizer.from_pretrained(name_or_path)
    except (OSError, ValueError) as err:
        raise ClipUnavailableError(
            f"could not load CLIP {name_or_path!r} for {used_for} "
            f"({type(err).__name__}: {str(err).splitlines()[0][:200]}). Either go online "
            "once so the hub download fills the cache (HF_HOME), or set "
            f"{local_key}=<local directory saved with save_pretrained>, or use {instead}"
        ) from None
    return ClipAttention(model, tokenizer)
