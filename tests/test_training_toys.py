"""A toy point-cloud env, expert, demos and policy for the training tests (plus their tests).

``ToyReachEnv``: a 1-D reach. ``x`` starts at 0 and the goal ``g(seed)`` is uniform in
[-1, 1]; ``action[0]`` moves ``x`` by ``0.1 * clip(a, -1, 1)``; success when
``|x - g| < 0.06``. The point cloud is a fixed blob around ``(g, 0.5, 0.1)`` and the robot
state is ``(x, 0, 0, 1)``. Exposes the same keys and factory signature as
``lift3d_rl.envs.make_env``, so ``train``/``evaluate`` run on it without MuJoCo.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule, TensorDictSequential
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase, StepCounter, TransformedEnv
from torchrl.envs.utils import check_env_specs

from lift3d_rl import keys
from lift3d_rl.config import BCConfig, DataConfig, EnvConfig, EvalConfig, OptimConfig

STEP_SIZE, TOLERANCE = 0.1, 0.06


def goal_of(seed: int) -> float:
    return float(np.random.default_rng(seed).uniform(-1.0, 1.0))


class ToyReachEnv(EnvBase):
    def __init__(self, num_points: int = 16, episode_seeds=None, terminate_on_success=False,
                 render_rgb: bool = False, image_size: int = 16) -> None:
        super().__init__(batch_size=torch.Size([]))
        self.num_points, self.render_rgb, self.image_size = num_points, render_rgb, image_size
        self.terminate_on_success = terminate_on_success
        self._queue = list(episode_seeds or [])
        self._rng = np.random.default_rng(0)
        self._blob = torch.from_numpy(np.random.default_rng(123).normal(
            0, 0.01, (num_points, 3))).float()
        obs = {keys.POINT_CLOUD: Unbounded((num_points, 3)), keys.ROBOT_STATE: Unbounded((4,)),
               keys.SUCCESS: Categorical(2, shape=(1,), dtype=torch.bool),
               keys.SEED: Unbounded((1,), dtype=torch.int64)}
        if render_rgb:
            obs[keys.PIXELS] = Bounded(0, 255, (image_size, image_size, 3), dtype=torch.uint8)
        self.observation_spec = Composite(obs)
        self.action_spec = Bounded(-1.0, 1.0, (4,))
        self.reward_spec = Unbounded((1,))
        self.x, self.goal, self.seed_ = 0.0, 0.0, -1

    def set_episode_seeds(self, seeds) -> None:
        # TaskGym's protocol: play as a freshly built env would (its seeded resets reseed
        # everything; this toy's surplus episodes draw from _rng, so it restarts too)
        self._queue = [int(s) for s in seeds]
        self._rng = np.random.default_rng(0)

    def _obs(self, success: bool) -> TensorDict:
        pc = self._blob + torch.tensor([self.goal, 0.5, 0.1])
        td = TensorDict({
            keys.POINT_CLOUD: pc, keys.ROBOT_STATE: torch.tensor([self.x, 0.0, 0.0, 1.0]),
            keys.SUCCESS: torch.tensor([success]), keys.SEED: torch.tensor([self.seed_])})
        if self.render_rgb:
            img = torch.zeros(self.image_size, self.image_size, 3, dtype=torch.uint8)
            col = int((self.x + 1) / 2 * (self.image_size - 1)) % self.image_size
            img[:, col] = 255
            td[keys.PIXELS] = img
        return td

    def _reset(self, tensordict=None, **kwargs):
        seed = kwargs.get("seed")  # env.reset(seed=s) passes it here (torchrl 0.15)
        if seed is None:
            seed = self._queue.pop(0) if self._queue else int(self._rng.integers(0, 2**31))
        self.seed_, self.goal, self.x = seed, goal_of(seed), 0.0
        return self._obs(False)

    def _step(self, tensordict):
        a = float(tensordict[keys.ACTION][0].clamp(-1, 1))
        self.x += STEP_SIZE * a
        success = abs(self.x - self.goal) < TOLERANCE
        td = self._obs(success)
        done = torch.tensor([success and self.terminate_on_success])
        td.update({"reward": torch.tensor([-abs(self.x - self.goal)]), "done": done,
                   "terminated": done.clone()})
        return td

    def _set_seed(self, seed):
        self._rng = np.random.default_rng(seed)
        if seed is not None:
            self._queue.insert(0, int(seed))  # reset(seed=s) plays layout s next


def make_toy_env(cfg: EnvConfig, *, seed=None, episode_seeds=None) -> TransformedEnv:
    """Same signature as ``lift3d_rl.envs.make_env``."""
    base = ToyReachEnv(cfg.num_points, episode_seeds, cfg.terminate_on_success, cfg.render_rgb)
    env = TransformedEnv(base, StepCounter(cfg.max_episode_steps))
    if seed is not None:
        env.set_seed(seed)
    return env


def expert_action(robot_state: torch.Tensor, goal: float) -> torch.Tensor:
    a = torch.zeros(4)
    a[0] = ((goal - robot_state[0]) * 10).clamp(-1, 1)
    return a


def toy_demos(env_cfg: EnvConfig, seeds) -> TensorDict:
    """Expert rollouts (flat steps) on ``seeds``, keys as in the real datasets."""
    steps = []
    env = make_toy_env(dataclasses.replace(env_cfg, terminate_on_success=False))
    for s in seeds:
        td = env.reset(seed=s)
        for _ in range(env_cfg.max_episode_steps):
            td[keys.ACTION] = expert_action(td[keys.ROBOT_STATE], goal_of(s))
            steps.append(td.select(keys.POINT_CLOUD, keys.ROBOT_STATE, keys.ACTION).clone())
            td = env.step(td)["next"]
    return torch.stack(steps)


def toy_data_factory(env_cfg: EnvConfig, data_cfg: DataConfig):
    tr = range(data_cfg.train_seed_start, data_cfg.train_seed_start + data_cfg.train_episodes)
    va = range(data_cfg.val_seed_start, data_cfg.val_seed_start + data_cfg.val_episodes)
    return toy_demos(env_cfg, tr), toy_demos(env_cfg, va)


class ToyNet(torch.nn.Module):
    def __init__(self, hidden: int = 32, dropout: float = 0.0) -> None:
        super().__init__()
        self.net = torch.nn.Sequential(torch.nn.Linear(7, hidden), torch.nn.ReLU(),
                                       torch.nn.Dropout(dropout), torch.nn.Linear(hidden, 4))

    def forward(self, point_cloud, robot_state):
        return self.net(torch.cat([point_cloud.mean(-2), robot_state], -1))


def toy_policy_factory(cfg: BCConfig, hidden: int | None = None) -> TensorDictSequential:
    h = hidden if hidden is not None else cfg.policy.head.hidden[0]
    net = ToyNet(h, cfg.policy.head.dropout)
    return TensorDictSequential(
        TensorDictModule(net, [keys.POINT_CLOUD, keys.ROBOT_STATE], [keys.ACTION]))


class AlwaysRight(torch.nn.Module):
    """Scripted policy: full speed towards +x. Succeeds exactly on seeds with a reachable g > 0."""

    def forward(self, robot_state):
        a = torch.zeros_like(robot_state)
        a[..., 0] = 1.0
        return a


def always_right_policy() -> TensorDictModule:
    return TensorDictModule(AlwaysRight(), [keys.ROBOT_STATE], [keys.ACTION])


def always_right_succeeds(seed: int, horizon: int) -> bool:
    g = goal_of(seed)
    return any(abs(STEP_SIZE * k - g) < TOLERANCE for k in range(1, horizon + 1))


def tiny_bc_config(tmp_path, **over) -> BCConfig:
    cfg = BCConfig(
        env=EnvConfig(num_points=8, max_episode_steps=20),
        data=DataConfig(train_episodes=3, val_episodes=1),
        optim=OptimConfig(lr=3e-3, batch_size=8, epochs=2),
        eval=EvalConfig(every_epochs=1, episodes=4, num_envs=2, videos=1),
        run_dir=str(tmp_path / "run"),
    )
    cfg.logger.backend = "none"
    cfg.policy.head.hidden = [16]
    for k, v in over.items():
        obj = cfg
        *path, last = k.split(".")
        for p in path:
            obj = getattr(obj, p)
        setattr(obj, last, v)
    return cfg


def test_toy_env_specs_and_success_rule():
    env = make_toy_env(EnvConfig(num_points=8, max_episode_steps=30, terminate_on_success=True))
    check_env_specs(env)
    seed = next(s for s in range(100) if 0.3 < goal_of(s) < 0.9)
    td = env.rollout(30, always_right_policy(), tensordict=env.reset(seed=seed),
                     auto_reset=False)
    success = td["next", keys.SUCCESS].squeeze(-1)
    assert success[-1] and not success[:-1].any()  # terminates at its first success
    assert abs(td["next", keys.ROBOT_STATE][-1, 0].item() - goal_of(seed)) < TOLERANCE


def test_toy_env_episode_seeds_in_order():
    env = make_toy_env(EnvConfig(num_points=8), episode_seeds=[5, 7])
    assert env.reset()[keys.SEED].item() == 5
    assert env.reset()[keys.SEED].item() == 7


@pytest.mark.parametrize("seed", [0, 1])
def test_toy_demos_are_expert_and_reproducible(seed):
    cfg = EnvConfig(num_points=8, max_episode_steps=20)
    a, b = toy_demos(cfg, [seed]), toy_demos(cfg, [seed])
    assert a.batch_size == torch.Size([20])
    torch.testing.assert_close(a.to_dict(), b.to_dict())
