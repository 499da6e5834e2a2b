"""A run's config -> its policy module: sizes from the env's specs, weights from a checkpoint.

Training builds the policy it trains with :func:`make_policy_default`; checkpoint
evaluation and deployment rebuild it the same way and then :func:`restore_policy` its
weights, so the module a run saved and the one loaded from it are built by one function.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping, Sequence
from typing import Any, cast

import torch
from tensordict.nn import TensorDictModuleBase
from torchrl.envs import EnvBase

from lift3d_rl.config import BCConfig, EnvConfig
from lift3d_rl.envs.suite import env_specs
from lift3d_rl.envs.task_list import task_configs
from lift3d_rl.models import make_policy_for_env
from lift3d_rl.runs.checkpoint import load_model_state

__all__ = ["EnvFactory", "make_policy_default", "one_policy_per_task_hint", "policy_env",
           "restore_policy"]

EnvFactory = Callable[..., EnvBase]  # ``make_env``-like: an env config -> an env


def one_policy_per_task_hint(names: Sequence[str]) -> str:
    """What to do instead when the tasks of ``env.task`` cannot share one policy."""
    return f"train one policy per task with -m env.task={','.join(names)}"


def policy_env(env_cfg: EnvConfig, env_factory: EnvFactory | None = None) -> tuple[EnvConfig, Any]:
    """The env config and :class:`~lift3d_rl.envs.EnvSpecs` the policy is built for.

    One task: ``env_cfg`` and its specs. Several: the first task's config (the settings
    the policy reads, points, image size, crop box, are shared by all) and specs whose
    action bounds cover every task.

    Raises:
        ValueError: the tasks' action or robot-state sizes differ.
    """
    if len(env_cfg.tasks) == 1:
        return env_cfg, env_specs(env_cfg, env_factory)
    cfgs = task_configs(env_cfg)
    specs = [env_specs(c, env_factory) for c in cfgs]
    names = [c.task for c in cfgs]
    for what, attr in (("action", "action_shape"), ("robot-state", "robot_state_shape")):
        shapes = {t: getattr(s, attr) for t, s in zip(names, specs, strict=True)}
        if len(set(shapes.values())) > 1:
            raise ValueError(f"env.task={names}: the tasks' {what} sizes differ {shapes}; one "
                             f"policy needs one size: {one_policy_per_task_hint(names)}")
    merged = dataclasses.replace(specs[0], action_low=min(s.action_low for s in specs),
                                 action_high=max(s.action_high for s in specs))
    return cfgs[0], merged


def make_policy_default(cfg: BCConfig, env_factory: EnvFactory | None = None
                        ) -> TensorDictModuleBase:
    """``make_policy_for_env``: action and robot-state sizes from the env's specs.

    Args:
        cfg: the run config.
        env_factory: ``make_env``-like callable whose env gives the specs (default
            ``lift3d_rl.envs.make_env``, cached per config).
    """
    return make_policy_for_env(cfg.policy, *policy_env(cfg.env, env_factory),
                               tasks=cfg.env.tasks)


def restore_policy(module: torch.nn.Module, state: Mapping[str, torch.Tensor],
                   device: torch.device, seed: int | None = None) -> torch.nn.Module:
    """``module`` on ``device`` with a checkpoint's weights ``state``, in eval mode.

    ``seed`` seeds the sampling noise of a diffusion policy (DP3); None: torch's global RNG.

    Raises:
        CheckpointMismatchError: ``state`` was made for another architecture (every
            differing key is named).
    """
    module = module.to(device)
    load_model_state(module, state)
    module.eval()
    if seed is not None and hasattr(module, "diffusion"):
        cast(Any, module).diffusion.generator = torch.Generator(device).manual_seed(int(seed))
    return module
