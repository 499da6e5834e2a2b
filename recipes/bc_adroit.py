"""Behaviour cloning on Adroit (hammer, door, pen, relocate) with the paper's protocol.

    minari download D4RL/door/expert-v2                  # once (or data.download=true)
    python recipes/bc_adroit.py env.task=door
    python recipes/bc_adroit.py env.task=pen +method=lift3d_tiny env.image_size=128 \\
        env.num_points=512 optim.epochs=10                # CPU-sized

The BC recipe ``recipes/bc_metaworld.py`` (same loop, outputs and options) with the
preset ``recipes/conf/adroit.yaml`` (env group ``env=adroit``); it is the same as
``python recipes/bc_metaworld.py --config-name adroit``. Missing demos are imported from
Minari on first use (``lift3d_rl.data.demos.minari``).
"""

from __future__ import annotations

import hydra
from omegaconf import DictConfig

from lift3d_rl.config import register_configs
from lift3d_rl.launchers import quiet_schema_matching_warning
from lift3d_rl.training.recipe import report, run_recipe
from lift3d_rl.training.recipe import run_bc as main  # the BC recipe's main

register_configs()  # every schema, and the resolver that puts hydra's run dir at run_dir=
quiet_schema_matching_warning()


@hydra.main(config_path="conf", config_name="adroit", version_base="1.3")
def hydra_main(cfg: DictConfig) -> None:
    report(main(cfg))


if __name__ == "__main__":
    run_recipe(hydra_main)  # Ctrl-C: the resume line, exit 130, no traceback
