"""Tiny MetaWorld checkpoints (random init) and a recorder of what collector evaluation does.

Shared by the deploy and serve tests and the deploy benchmark.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import torch
from torchrl.envs.transforms import Transform

import lift3d_rl.envs  # noqa: F401  (picks MuJoCo's GL back-end before torchrl.envs)
from lift3d_rl import keys
from lift3d_rl.config import BCConfig, EnvConfig, EvalConfig

IMAGE, POINTS, HORIZON = 64, 128, 12


def tiny_config(kind: str, run_dir: Path, **env: Any) -> BCConfig:
    """A CPU-sized run config: ``kind`` = ``lift3d`` | ``pointnet`` | ``dp3``."""
    cfg = BCConfig(env=EnvConfig(task="button-press", camera="corner", image_size=IMAGE,
                                 num_points=POINTS, max_episode_steps=HORIZON, **env),
                   eval=EvalConfig(episodes=1, num_envs=1, videos=0, seed_start=100_000),
                   run_dir=str(run_dir))
    cfg.logger.backend = "none"
    p = cfg.policy
    p.head.hidden = [32]
    if kind == "lift3d":
        e = p.encoder
        e.name, e.backbone, e.num_tokens, e.knn, e.tokenizer_stages = "lift3d", "tiny", 16, 8, 1
    elif kind == "pointnet":
        p.encoder.name = "pointnet"
    elif kind == "dp3":
        p.name, p.encoder.name = "diffusion", "dp3_encoder"
        d = p.diffusion
        d.down_dims, d.step_embed_dim, d.kernel_size, d.groups = [16, 32], 16, 3, 4
        d.horizon, d.action_steps, d.inference_steps = 8, 4, 3
    else:
        raise ValueError(kind)
    return cfg


def write_checkpoint(kind: str, run_dir: Path, seed: int = 0, **env: Any) -> Path:
    """A random-init checkpoint of ``kind`` at ``run_dir/checkpoints/best.pt``; returns run_dir."""
    from lift3d_rl.runs import checkpoint as ckpt
    from lift3d_rl.runs.policy import make_policy_default
    from lift3d_rl.training.run import as_bc_config

    cfg = as_bc_config(tiny_config(kind, run_dir, **env))
    torch.manual_seed(seed)
    policy = make_policy_default(cfg)
    with torch.no_grad():  # larger output weights: actions that move the arm visibly
        for name, p in policy.named_parameters():
            if p.dim() == 2 and name.endswith("weight"):
                p.mul_(2.0)
    ckpt.save_checkpoint(Path(run_dir) / "checkpoints" / "best.pt", model=policy,
                         optimizer=torch.optim.Adam(policy.parameters()), scheduler=None,
                         config=dataclasses.asdict(cfg), counters={"epoch": 1, "step": 1})
    return Path(run_dir)


class StepRecorder(Transform):
    """Records, per step, the depth frame, robot state and camera the policy's step saw,
    and the action the env received (the last transform of an evaluation env)."""

    def __init__(self, log: list, camera: str, size: int) -> None:
        super().__init__(in_keys=[], out_keys=[])
        self.log, self.camera, self.size = log, camera, size

    def _frame(self, td) -> dict:
        from lift3d_rl.envs import camera_from_mujoco
        from lift3d_rl.envs.stack import task_gym

        raw = task_gym(self.parent).unwrapped
        return {"depth": td.get(keys.DEPTH).numpy().copy(),
                "robot_state": td.get(keys.ROBOT_STATE).numpy().copy(),
                "camera": camera_from_mujoco(raw.model, raw.data, self.camera, self.size,
                                             self.size),
                "point_cloud": td.get(keys.POINT_CLOUD).numpy().copy()}

    def _reset(self, tensordict, tensordict_reset):
        self.log.append({"reset": True, **self._frame(tensordict_reset)})
        return tensordict_reset

    def _step(self, tensordict, next_tensordict):
        self.log[-1]["action"] = tensordict.get(keys.ACTION).numpy().copy()
        self.log.append({"reset": False, **self._frame(next_tensordict)})
        return next_tensordict


def recording_factory(log: list):
    """``make_env`` that keeps depth and appends a :class:`StepRecorder`."""
    from lift3d_rl.envs import make_env

    def factory(cfg: EnvConfig, **kw):
        env = make_env(dataclasses.replace(cfg, keep_depth=True), **kw)
        env.append_transform(StepRecorder(log, cfg.camera, cfg.image_size))
        return env

    return factory


def evaluate_recorded(run_dir: Path, seed: int = 100_000, dp3_seed: int | None = None):
    """Collector evaluation of the run's checkpoint on one seed; returns (result, log)."""
    from lift3d_rl.deploy import load_policy
    from lift3d_rl.training.evaluate import evaluate

    policy = load_policy(run_dir, seed=dp3_seed)  # the same rebuild as evaluate_checkpoint
    log: list = []
    cfg = dataclasses.replace(policy.config.eval, episodes=1, seed_start=seed, num_envs=1)
    result = evaluate(policy.module, policy.env_cfg, cfg, env_factory=recording_factory(log))
    return result, log
