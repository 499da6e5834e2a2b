"""Hydra entry point of the sweep tests: the BC recipe's presets and launchers on the toy env.

    LIFT3D_RECIPES_CONF=recipes/conf python tests/toy_sweep_app.py -m hydra.sweep.dir=<dir>

Composes ``tests/conf/toy_sweep.yaml`` (``sweep_quick`` sized for the toy env) and calls
:func:`lift3d_rl.training.train` with the toy env, policy and demos, exactly as
``recipes/bc_metaworld.py`` calls it with the real ones. ``TOY_KILL=<camera>:<marker>``
SIGKILLs the job of that camera at its second evaluation (after epoch 1's ``last.pt``),
once: the marker file records that it happened.
"""

from __future__ import annotations

import os
import signal
from pathlib import Path

import hydra
from omegaconf import DictConfig
from test_training_toys import make_toy_env, toy_data_factory, toy_policy_factory

from lift3d_rl.config import register_configs
from lift3d_rl.launchers import quiet_schema_matching_warning

register_configs()
quiet_schema_matching_warning()
_calls: dict[str, int] = {}  # env builds per camera (one per evaluation)


def env_factory(cfg, **kwargs):
    kill = os.environ.get("TOY_KILL")
    if kill:
        camera, marker = kill.split(":", 1)
        _calls[cfg.camera] = _calls.get(cfg.camera, 0) + 1
        if cfg.camera == camera and _calls[camera] == 2 and not Path(marker).exists():
            Path(marker).write_text(str(os.getpid()))
            os.kill(os.getpid(), signal.SIGKILL)
    return make_toy_env(cfg, **kwargs)


@hydra.main(config_path="conf", config_name="toy_sweep", version_base="1.3")
def main(cfg: DictConfig) -> None:
    from lift3d_rl.training import train

    summary = train(cfg, env_factory=env_factory, policy_factory=toy_policy_factory,
                    data_factory=toy_data_factory)
    print(f"toy job {cfg.env.camera}: best {summary['best_success_rate']}")


if __name__ == "__main__":
    main()
