"""Import recorded Adroit expert demonstrations (Minari) for every (task, camera) asked for.

Usage::

    minari download D4RL/door/expert-v2                # once (or data.download=true)
    python recipes/import_adroit.py task=door
    python recipes/import_adroit.py 'tasks=[hammer,door,pen]' data.download=true

Each episode is replayed in the Adroit env and rendered to point clouds; the replay is
checked against the recorded observations (printed: largest deviation, success-flag
agreement, steps/s). Complete datasets that already exist are skipped (``overwrite=true``
imports again).
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import hydra
from omegaconf import DictConfig, OmegaConf

from lift3d_rl.config import CollectConfig, register_configs
from lift3d_rl.data import dataset_summary, read_metadata
from lift3d_rl.data.demos.sources import collect_each

register_configs()


def run(cfg: CollectConfig) -> list[Path]:
    """Import (or skip) one dataset per task x camera (every option checked first); returns
    their directories."""
    data_cfg = dataclasses.replace(cfg.data, root=hydra.utils.to_absolute_path(cfg.data.root))
    out = []
    for path in collect_each(dataclasses.replace(cfg, data=data_cfg)):  # the suite's source
        meta = read_metadata(path)
        replay = {k: v for k, v in meta["replay"].items() if k != "episodes"}
        print(f"{path}: {dataset_summary(meta)}\n  replay: {json.dumps(replay)}")
        out.append(path)
    return out


@hydra.main(config_path="conf", config_name="import_adroit", version_base="1.3")
def main(cfg: DictConfig) -> None:
    run(OmegaConf.to_object(cfg))


if __name__ == "__main__":
    main()
