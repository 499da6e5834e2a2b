"""Policy models: the Lift3D encoder, heads, losses, the diffusion policy (DP3), the builder."""

from __future__ import annotations

from lift3d_rl.models.backbones import (
    BACKBONES,
    build_backbone,
    load_backbone_weights,
)
from lift3d_rl.models.diffusion import ActionChunkPolicy, DiffusionPolicy, make_diffusion_policy
from lift3d_rl.models.encoders.lift3d import Lift3DEncoder, LiftedViT, PointTokenize
from lift3d_rl.models.heads import HEADS, BatchNormMLPHead, MLPHead, build_head
from lift3d_rl.models.lifting import LearnedPositionalEmbedding, MultiPlaneLifting
from lift3d_rl.models.lora import (
    UPDATE_STRATEGIES,
    apply_update_strategy,
    inject_lora,
    merge_lora,
    restart_lora,
)
from lift3d_rl.models.losses import LOSSES, ActionMSELoss, PoseActionLoss, build_loss
from lift3d_rl.models.official import convert_official_checkpoint
from lift3d_rl.models.policy import POLICIES, count_parameters, make_policy, make_policy_for_env
from lift3d_rl.models.tokenizer import PointTokenizer
from lift3d_rl.models.unet1d import ConditionalUnet1D

__all__ = [
    "BACKBONES",
    "HEADS",
    "LOSSES",
    "POLICIES",
    "UPDATE_STRATEGIES",
    "ActionChunkPolicy",
    "ActionMSELoss",
    "BatchNormMLPHead",
    "ConditionalUnet1D",
    "DiffusionPolicy",
    "LearnedPositionalEmbedding",
    "Lift3DEncoder",
    "LiftedViT",
    "MLPHead",
    "MultiPlaneLifting",
    "PointTokenize",
    "PointTokenizer",
    "PoseActionLoss",
    "apply_update_strategy",
    "build_backbone",
    "build_head",
    "build_loss",
    "convert_official_checkpoint",
    "count_parameters",
    "inject_lora",
    "load_backbone_weights",
    "make_diffusion_policy",
    "make_policy",
    "make_policy_for_env",
    "merge_lora",
    "restart_lora",
]
