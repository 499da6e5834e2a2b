"""Stage 1 of Lift3D: task-aware masked-autoencoder pretraining of the 2D backbone.

    python recipes/pretrain_mae.py                       # CPU quick run (tiny ViT, ~6 min)
    python recipes/pretrain_mae.py --config-name pretrain_paper    # CLIP ViT-B/32 (GPU)
    python recipes/pretrain_mae.py affordance.source=random        # plain MAE (Table 2)
    python recipes/pretrain_mae.py mae.target=rgb mae.distill=false
    python recipes/pretrain_mae.py frames.source=lerobot frames.path=/data/my_lerobot_set \
        frames.depth_key=observation.images.depth frames.depth_scale=0.001 \
        affordance.source=clip
    python recipes/pretrain_mae.py resume=runs/mae/<date>

Then hand the encoder to stage 2:

    python recipes/bc_metaworld.py policy.encoder.checkpoint=<run>/checkpoints/encoder.pt

The frames are rendered (MetaWorld, scripted experts) or converted (LeRobot) on first use
and cached under ``frames.root``. Each run writes ``config.yaml``,
``checkpoints/{last,best,encoder}.pt``, ``metrics.csv``, ``reconstructions.png`` (updated
at every evaluation) and ``summary.json``. The loop is the generic
:func:`lift3d_rl.training.loop.fit` with :class:`lift3d_rl.training.mae.MAEObjective`.
"""

from __future__ import annotations

import json
import os
from typing import Any

import hydra
from omegaconf import DictConfig

from lift3d_rl.config import PretrainConfig, register_configs
from lift3d_rl.training.mae import pretrain
from lift3d_rl.training.recipe import run_recipe

register_configs()  # every schema, and the resolver that puts hydra's run dir at run_dir=


def main(cfg: PretrainConfig | DictConfig) -> dict[str, Any]:
    """Run stage-1 pretraining for ``cfg``; returns the run summary (also ``summary.json``)."""
    return pretrain(cfg)


@hydra.main(config_path="conf", config_name="pretrain_mae", version_base="1.3")
def hydra_main(cfg: DictConfig) -> None:
    summary = main(cfg)
    if int(os.environ.get("RANK", "0")) == 0:
        keys = ("best_val_loss", "best_epoch", "last_val_loss", "encoder", "wall_time_s",
                "run_dir")
        print(json.dumps({k: summary.get(k) for k in keys}, indent=2))


if __name__ == "__main__":
    run_recipe(hydra_main)  # Ctrl-C: the resume line, exit 130, no traceback
