"""Stage 1 of Lift3D: the task-aware masked autoencoder (paper Sec. 3.2, Table 2).

* :mod:`~lift3d_rl.models.mae.masking` -- affordance-guided masking at ratio r;
* :mod:`~lift3d_rl.models.mae.targets` -- depth / RGB targets and the two L1 losses;
* :mod:`~lift3d_rl.models.mae.model` -- encoder on visible patches, decoder, the loss;
* :mod:`~lift3d_rl.models.mae.affordance` -- where affordance patches come from
  (``sim``, ``clip``, ``random``); :mod:`~lift3d_rl.models.mae.clip` -- CLIP attention;
* :mod:`~lift3d_rl.models.mae.build` -- build from config; export the merged encoder.
"""

from __future__ import annotations

from lift3d_rl.models.mae.build import ENCODER_FORMAT, build_mae, export_encoder
from lift3d_rl.models.mae.masking import affordance_mask, mask_count, patch_scores, split_indices
from lift3d_rl.models.mae.model import MAEDecoder, MAEEncoder, TaskAwareMAE, adapters_disabled
from lift3d_rl.models.mae.targets import depth_target, l1_distillation, masked_l1, patchify

__all__ = [
    "ENCODER_FORMAT",
    "MAEDecoder",
    "MAEEncoder",
    "TaskAwareMAE",
    "adapters_disabled",
    "affordance_mask",
    "build_mae",
    "depth_target",
    "export_encoder",
    "l1_distillation",
    "mask_count",
    "masked_l1",
    "patch_scores",
    "patchify",
    "split_indices",
]
