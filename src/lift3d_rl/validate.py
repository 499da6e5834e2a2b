"""One validation pass over a whole config, before any rollout, collection or training.

Each layer now checks its own sections (:mod:`lift3d_rl.envs.checks`,
:mod:`lift3d_rl.data.checks`, :mod:`lift3d_rl.models.checks`, :mod:`lift3d_rl.training.checks`,
with :class:`~lift3d_rl.checks.ConfigError` on the ground floor); this module re-exports
them under their names of earlier releases, for one release.

Every option a run will read is checked here, up front, and every problem is reported at
once, each naming its option, its value and what is allowed: an ``eval.episodes=0`` or a
misspelt ``optim.schedule`` must not surface after an hour of demo collection or
training. The checks read the registries themselves (encoders, backbones, heads,
schedules, logger back-ends, evaluation modes), so a new entry is valid everywhere at once.

Examples:
    >>> from lift3d_rl.config import BCConfig
    >>> cfg = BCConfig()
    >>> cfg.eval.episodes, cfg.optim.schedule = 0, "cosin"
    >>> check_bc_config(cfg)  # doctest: +SKIP
    Traceback (most recent call last):
    ConfigError: 2 invalid options (nothing was run):
      eval.episodes=0: must be >= 1
      optim.schedule='cosin': unknown; expected one of ['constant', 'cosine']
"""

from __future__ import annotations

from lift3d_rl.checks import ConfigError, writable_problem
from lift3d_rl.data.checks import check_collect_config, data_problems
from lift3d_rl.envs.checks import env_problems
from lift3d_rl.models.checks import diffusion_problems, policy_problems
from lift3d_rl.training.checks import (
    check_bc_config,
    check_eval_config,
    eval_problems,
    logger_problems,
    optim_problems,
    run_problems,
)

__all__ = [
    "ConfigError",
    "check_bc_config",
    "check_collect_config",
    "check_eval_config",
    "data_problems",
    "diffusion_problems",
    "env_problems",
    "eval_problems",
    "logger_problems",
    "optim_problems",
    "policy_problems",
    "run_problems",
    "writable_problem",
]
