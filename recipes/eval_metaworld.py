"""Evaluate a saved checkpoint on fixed evaluation layouts.

    python recipes/eval_metaworld.py checkpoint=runs/quickstart/<time>/checkpoints/best.pt
    python recipes/eval_metaworld.py checkpoint=runs/quickstart/<time>   # its best.pt
    python recipes/eval_metaworld.py checkpoint=... eval.episodes=50 eval.num_envs=2
    python recipes/eval_metaworld.py checkpoint=... env.camera=corner2 env.task=reach

The env and policy are rebuilt from the config stored in the checkpoint (weights from the
checkpoint only: no download, ``policy.encoder.pretrained`` is ignored). ``env.*`` moves
the evaluation to another task, camera, crop box or horizon; a change of the observation
shapes the policy reads (``env.num_points``, ``env.image_size`` for image encoders, the
robot-state or action size) is refused. ``eval.*`` sets the protocol (default: 25
episodes on seeds 100000..., stop at first success). Results, with ``trained_on`` and
``evaluated_on`` (suite, task, camera), go to
``<run dir>/eval/<checkpoint>_<task>_<camera>_<time>.json`` (or ``output=...``).
"""

from __future__ import annotations

import json

import hydra
from omegaconf import DictConfig, OmegaConf

from lift3d_rl.config import EvalRunConfig, register_configs
from lift3d_rl.training.evaluate_checkpoint import evaluate_checkpoint
from lift3d_rl.training.recipe import run_recipe

register_configs()  # every schema, and the resolver that puts hydra's run dir at run_dir=


@hydra.main(config_path="conf", config_name="eval", version_base="1.3")
def hydra_main(cfg: DictConfig) -> None:
    run_cfg: EvalRunConfig = OmegaConf.to_object(cfg)
    result = evaluate_checkpoint(run_cfg)
    print(json.dumps({k: v for k, v in result.items() if k != "episodes"}, indent=2))


if __name__ == "__main__":
    run_recipe(hydra_main)  # Ctrl-C: exit 130 without a traceback
