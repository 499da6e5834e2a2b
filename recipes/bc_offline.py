"""Behaviour cloning on an imported real-robot recording, without a simulator.

    python -m lift3d_rl.data.lerobot.recordings /data/franka_pick --calibration cal.yaml \
        --out data/real/franka_pick --action-rotation quat_xyzw
    python recipes/bc_offline.py dataset=data/real/franka_pick
    python recipes/bc_offline.py dataset=data/real/franka_pick +method=pointnet_lite
    python recipes/bc_offline.py dataset=data/real/franka_pick rotation_loss=true

Each run writes ``config.yaml``, ``checkpoints/{last,best}.pt`` (with the action stats),
``metrics.csv`` (validation loss and per-dimension errors in mm / degrees / gripper units
on held-out episodes), ``replay.png`` (open-loop replay: predicted vs recorded actions)
and ``summary.json`` into ``runs/offline/<date_time>`` (or ``run_dir=<dir>``; hydra's
``.hydra/`` and log go there too); ``resume=<run dir>`` continues a run. The loop is
:func:`lift3d_rl.training.offline.train_offline`.
"""

from __future__ import annotations

import json
from typing import Any

import hydra
from omegaconf import DictConfig

from lift3d_rl.config import register_configs
from lift3d_rl.training.recipe import run_recipe

register_configs()  # every schema, and the resolver that puts hydra's run dir at run_dir=


def main(cfg: Any) -> dict[str, Any]:
    """Train on ``cfg.dataset``; returns the run summary (also ``summary.json``)."""
    from lift3d_rl.training.offline import train_offline

    return train_offline(cfg)


@hydra.main(config_path="conf", config_name="offline", version_base="1.3")
def hydra_main(cfg: DictConfig) -> None:
    s = main(cfg)
    print(json.dumps({k: s.get(k) for k in ("best_val_loss", "best_epoch", "val_errors",
                                            "replay_plot", "run_dir")}, indent=2))


if __name__ == "__main__":
    run_recipe(hydra_main)  # Ctrl-C: the resume line, exit 130, no traceback
