"""Collect scripted-expert MetaWorld demonstrations for every (task, camera) asked for.

Usage::

    python recipes/collect_metaworld.py env.task=button-press env.camera=corner
    python recipes/collect_metaworld.py tasks=[assembly,hammer] cameras=[corner,corner2]
    python recipes/collect_metaworld.py data.train_episodes=10 data.train_seed_start=0

Complete datasets that already exist are skipped (``overwrite=true`` recollects).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import hydra
from omegaconf import DictConfig, OmegaConf

from lift3d_rl.config import CollectConfig, register_configs
from lift3d_rl.data import collect_demos, dataset_summary, read_metadata
from lift3d_rl.data.demos.sources import collect_each

register_configs()


def run(cfg: CollectConfig) -> list[Path]:
    """Collect (or skip) one dataset per task x camera; returns their directories."""
    data_cfg = dataclasses.replace(cfg.data, root=hydra.utils.to_absolute_path(cfg.data.root))
    paths = []
    for path in collect_each(dataclasses.replace(cfg, data=data_cfg), collect=collect_demos):
        print(f"{path}: {dataset_summary(read_metadata(path))}")
        paths.append(path)
    return paths


@hydra.main(config_path="conf", config_name="collect", version_base="1.3")
def main(cfg: DictConfig) -> None:
    run(OmegaConf.to_object(cfg))


if __name__ == "__main__":
    main()
