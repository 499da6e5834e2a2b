"""Behaviour cloning of a point-cloud policy on MetaWorld, with periodic evaluation.

    python recipes/bc_metaworld.py                               # quickstart (3-4 min, 2 CPU cores)
    python recipes/bc_metaworld.py --config-name paper env.task=assembly
    python recipes/bc_metaworld.py env.task=drawer-open policy.encoder.name=pointnet
    python recipes/bc_metaworld.py 'env.task=[reach,assembly]'      # one policy, two tasks
    python recipes/bc_metaworld.py resume=runs/quickstart/2026-01-01_12-00-00
    torchrun --nproc_per_node=2 recipes/bc_metaworld.py optim.batch_size=8

Demonstrations are collected on first use (``data.collect_if_missing``). Each run writes
``config.yaml``, ``checkpoints/{last,best}.pt``, ``metrics.csv``, ``success_rate.png``,
``videos/*.mp4`` and ``summary.json`` into ``runs/<logger.exp_name>/<date_time>`` (hydra's
run dir; override with ``run_dir=...``). The loop itself is
:func:`lift3d_rl.training.run.train`: build env/data/policy/loss/optimizer with
``make_*``, then for each epoch train on shuffled mini-batches, every
``eval.every_epochs`` epochs evaluate with a TorchRL collector and log, checkpoint.
"""

from __future__ import annotations

from typing import Any

import hydra
from omegaconf import DictConfig

from lift3d_rl.config import BCConfig, register_configs
from lift3d_rl.launchers import quiet_schema_matching_warning
from lift3d_rl.training.recipe import report, run_bc, run_recipe

register_configs()  # every schema, and the resolver that puts hydra's run dir at run_dir=
quiet_schema_matching_warning()  # hydra/launcher=joblib etc. share the plugins' names


def main(cfg: BCConfig | DictConfig) -> dict[str, Any]:
    """Run behaviour cloning for ``cfg``; returns the run summary (also ``summary.json``)."""
    return run_bc(cfg)


@hydra.main(config_path="conf", config_name="quickstart", version_base="1.3")
def hydra_main(cfg: DictConfig) -> None:
    report(main(cfg))


if __name__ == "__main__":
    run_recipe(hydra_main)  # Ctrl-C: the resume line, exit 130, no traceback
