"""The gymnasium env behind ``--env.type=lift3d_metaworld`` (see :mod:`.env_config`).

:class:`Lift3DGymEnv` steps our TorchRL env (``lift3d_rl.envs.make_env``) one transition at
a time and hands LeRobot numpy observations: nothing is re-implemented, the simulator,
renderer, cloud and robot state are our stack's.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import torch

from lerobot_policy_lift3d import _lift3d as L
from lerobot_policy_lift3d.env_config import CLOUD_OBS, STATE_OBS

__all__ = ["Lift3DGymEnv", "make_vector_env"]


class Lift3DGymEnv(gym.Env):
    """One of our point-cloud envs as a gymnasium env with dict observations.

    ``reset(seed=s)`` plays our layout seed ``s`` (the seed our evaluation gives the same
    episode); ``info["is_success"]`` is the step's success.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 80}

    def __init__(self, **env_fields: Any) -> None:
        super().__init__()
        self.lift3d_config = L.resolve_env_config(L.EnvConfig(**env_fields))
        self._env = L.make_env(self.lift3d_config)
        self._max_episode_steps = int(self.lift3d_config.max_episode_steps)
        self.task = str(self.lift3d_config.task)
        self.task_description = self.task
        n, k = self.lift3d_config.num_points, len(self.lift3d_config.robot_state_indices)
        self.observation_space = gym.spaces.Dict({
            CLOUD_OBS: gym.spaces.Box(-np.inf, np.inf, (n, 3), np.float32),
            STATE_OBS: gym.spaces.Box(-np.inf, np.inf, (k,), np.float32)})
        spec = self._env.action_spec
        self.action_space = gym.spaces.Box(
            spec.space.low.cpu().numpy().astype(np.float32),
            spec.space.high.cpu().numpy().astype(np.float32), dtype=np.float32)
        self._td: Any = None
        self.layout_seed: int | None = None

    def _obs(self, td: Any) -> dict[str, np.ndarray]:
        keys = L.keys
        return {CLOUD_OBS: td.get(keys.POINT_CLOUD).detach().cpu().numpy().astype(np.float32),
                STATE_OBS: td.get(keys.ROBOT_STATE).detach().cpu().numpy().astype(np.float32)}

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        super().reset(seed=seed)
        gym_env = L.task_gym(self._env)
        if seed is not None:  # our layout seed: the next reset plays it
            gym_env.set_episode_seeds([int(seed)])
        self._td = self._env.reset()
        self.layout_seed = gym_env.layout_seed
        return self._obs(self._td), {"is_success": False, "layout_seed": self.layout_seed}

    def step(self, action: np.ndarray) -> tuple[dict[str, np.ndarray], float, bool, bool,
                                                 dict[str, Any]]:
        from torchrl.envs.utils import step_mdp

        keys = L.keys
        if self._td is None:
            raise RuntimeError("reset the env before stepping it")
        td = self._td.clone(recurse=False)
        spec = self._env.action_spec
        td.set("action", torch.as_tensor(np.asarray(action), dtype=spec.dtype).reshape(spec.shape))
        out = self._env.step(td)
        nxt = out.get("next")
        reward = float(nxt.get("reward").reshape(-1)[0])
        terminated = bool(nxt.get("terminated").reshape(-1)[0])
        truncated = bool(nxt.get("truncated", torch.zeros(1, dtype=torch.bool)).reshape(-1)[0])
        success = bool(nxt.get(keys.SUCCESS).reshape(-1)[0])
        self._td = step_mdp(out, keep_other=True)
        return (self._obs(nxt), reward, terminated, truncated,
                {"is_success": success, "layout_seed": self.layout_seed})

    def render(self) -> np.ndarray:
        # lerobot-eval films episodes; the stack renders depth only: a grey image of it
        keys = L.keys
        td = self._td
        if td is not None and "depth" in td.keys():
            d = td.get("depth").detach().cpu().numpy().reshape(
                self.lift3d_config.image_size, self.lift3d_config.image_size)
            d = np.nan_to_num(d / max(float(np.nanmax(d)), 1e-6))
            img = (255 * d).astype(np.uint8)
        else:
            n = self.lift3d_config.image_size
            img = np.zeros((n, n), np.uint8)
            if td is not None:  # the cloud seen from above
                pts = td.get(keys.POINT_CLOUD).detach().cpu().numpy()
                lo = np.asarray(self.lift3d_config.crop_low)
                hi = np.asarray(self.lift3d_config.crop_high)
                uv = ((pts[:, :2] - lo[:2]) / np.maximum(hi[:2] - lo[:2], 1e-6) * (n - 1))
                uv = np.clip(uv, 0, n - 1).astype(int)
                img[n - 1 - uv[:, 1], uv[:, 0]] = 255
        return np.repeat(img[..., None], 3, axis=-1)

    def close(self) -> None:
        if self._env is not None:
            self._env.close(raise_if_closed=False)
            self._env = None


def make_vector_env(env_fields: dict[str, Any], n_envs: int, use_async: bool) -> Any:
    """``n_envs`` :class:`Lift3DGymEnv` in a Sync (or forkserver Async) vector env."""
    def one() -> Lift3DGymEnv:
        return Lift3DGymEnv(**env_fields)

    kwargs: dict[str, Any] = {}
    cls = gym.vector.AsyncVectorEnv if (use_async and n_envs > 1) else gym.vector.SyncVectorEnv
    if cls is gym.vector.AsyncVectorEnv:
        kwargs["context"] = "forkserver"
    try:
        from gymnasium.vector import AutoresetMode

        kwargs["autoreset_mode"] = AutoresetMode.SAME_STEP
    except ImportError:
        pass
    return cls([one for _ in range(n_envs)], **kwargs)
