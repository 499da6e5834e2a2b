"""Imitation losses on raw action predictions.

* :class:`ActionMSELoss` -- MetaWorld's 4-D delta actions (xyz delta + gripper effort):
  mean squared error over all entries (what the official MetaWorld config trains).
* :class:`PoseActionLoss` -- pose-action benchmarks (the paper's Eq. 3): ``MSE(translation)
  + (1 - cos(rotation_pred, rotation_gt)) + BCE(gripper)``, with the gripper predicted as a
  logit and the target in {0, 1}.

Both take ``pred`` and ``target`` of shape ``(*B, A)`` and return a scalar; each term can be
weighted (the official RLBench code used 10, 0.1, 0.01 with an MSE gripper term).
"""

from __future__ import annotations

from typing import Any

import torch
import torch.nn.functional as F
from torch import nn


class ActionMSELoss(nn.Module):
    """Mean squared error between predicted and demonstrated actions."""

    def forward(self, pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        """``(*B, A)``, ``(*B, A)`` -> scalar."""
        if pred.shape != target.shape:
            raise ValueError(f"pred {tuple(pred.shape)} and target {tuple(target.shape)} differ")
        return F.mse_loss(pred, target.to(pred.dtype))


class PoseActionLoss(nn.Module):
    """Translation MSE + rotation (1 - cosine) + gripper BCE-with-logits.

    The action layout is ``[translation (t), rotation (r), gripper (1)]``, e.g. ``t = 3``
    and ``r = 4`` (quaternion) for an 8-D action.

    Args:
        translation_dim: size of the translation block.
        rotation_dim: size of the rotation block (4 for quaternions).
        weights: ``(translation, rotation, gripper)`` term weights.
        sign_invariant: use ``1 - |cos|`` so that ``q`` and ``-q`` (the same rotation) cost
            nothing; the paper's loss is the plain cosine (False).
    """

    def __init__(
        self,
        translation_dim: int = 3,
        rotation_dim: int = 4,
        *,
        weights: tuple[float, float, float] = (1.0, 1.0, 1.0),
        sign_invariant: bool = False,
    ) -> None:
        super().__init__()
        if translation_dim < 1 or rotation_dim < 2:
            raise ValueError(
                f"need translation_dim >= 1 and rotation_dim >= 2; got "
                f"{translation_dim}, {rotation_dim}"
            )
        self.translation_dim = translation_dim
        self.rotation_dim = rotation_dim
        self.action_dim = translation_dim + rotation_dim + 1
        self.weights = tuple(float(w) for w in weights)
        self.sign_invariant = sign_invariant

    def components(self, pred: torch.Tensor, target: torch.Tensor) -> dict[str, torch.Tensor]:
        """The three unweighted terms: ``translation``, ``rotation``, ``gripper``."""
        if pred.shape != target.shape or pred.shape[-1] != self.action_dim:
            raise ValueError(
                f"pred {tuple(pred.shape)} and target {tuple(target.shape)} must both end in "
                f"{self.action_dim} = {self.translation_dim} + {self.rotation_dim} + 1"
            )
        target = target.to(pred.dtype)
        t, r = self.translation_dim, self.translation_dim + self.rotation_dim
        cos = F.cosine_similarity(pred[..., t:r], target[..., t:r], dim=-1, eps=1e-8)
        if self.sign_invariant:
            cos = cos.abs()
        return {
            "translation": F.mse_loss(pred[..., :t], target[..., :t]),
            "rotation": (1.0 - cos).mean(),
            "gripper": F.binary_cross_entropy_with_logits(pred[..., r], target[..., r]),
        }

    def forward(self, pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        """``(*B, A)``, ``(*B, A)`` -> weighted scalar sum of :meth:`components`."""
        parts = self.components(pred, target)
        w_t, w_r, w_g = self.weights
        return w_t * parts["translation"] + w_r * parts["rotation"] + w_g * parts["gripper"]


LOSSES: dict[str, type[nn.Module]] = {"mse": ActionMSELoss, "pose": PoseActionLoss}


def build_loss(name: str, **kwargs: Any) -> nn.Module:
    """Build the loss named ``name`` (``"mse"`` or ``"pose"``) with ``kwargs``."""
    if name not in LOSSES:
        raise ValueError(f"unknown loss {name!r}; expected one of {sorted(LOSSES)}")
    return LOSSES[name](**kwargs)
