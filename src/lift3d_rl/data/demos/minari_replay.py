"""Recorded Adroit episodes and their replay in the simulator (Minari's data, our env).

A :class:`RecordedEpisode` holds one recorded episode as numpy arrays; :class:`ReplayGym`
plays it back on a raw Adroit env in the best mode the recording allows
(:data:`REPLAY_MODES`: per-step ``state``, ``initial_state`` or ``seed``; see
:mod:`lift3d_rl.data.demos.minari`) and measures how far the replay's observations are from the
recorded ones; :class:`RecordedActions` is the policy that feeds the recorded actions.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from torch import nn

from lift3d_rl.data.storage import DatasetError
from lift3d_rl.envs.adroit import adroit_state_dict, set_adroit_state

__all__ = ["REPLAY_MODES", "RecordedActions", "RecordedEpisode", "ReplayGym", "ReplayStats"]

REPLAY_MODES = ("state", "initial_state", "seed")
"""How an episode is replayed, best first (see :mod:`lift3d_rl.data.demos.minari`)."""


@dataclasses.dataclass
class RecordedEpisode:
    """One recorded episode, as numpy arrays.

    Attributes:
        id: episode id in the source dataset.
        seed: the episode's reset seed (None if not recorded).
        actions: ``(T, A)`` float32.
        observations: ``(T + 1, D)``: the reset observation, then one per step.
        rewards: ``(T,)`` float32.
        success: ``(T,)`` bool success after each step, None if not recorded.
        states: per-step simulator states ``{name: (T + 1, ...)}``, None if not recorded.
        initial_state: the ``initial_state_dict`` reset option, None if not recorded.
    """

    id: int
    seed: int | None
    actions: np.ndarray
    observations: np.ndarray
    rewards: np.ndarray
    success: np.ndarray | None
    states: dict[str, np.ndarray] | None
    initial_state: dict[str, np.ndarray] | None

    @property
    def mode(self) -> str:
        """The replay mode this episode allows (one of :data:`REPLAY_MODES`)."""
        if self.states is not None:
            return "state"
        if self.initial_state is not None:
            return "initial_state"
        if self.seed is not None:
            return "seed"
        raise DatasetError(
            f"episode {self.id} records neither simulator states, an initial state nor a "
            "reset seed, so it cannot be replayed"
        )

    def state(self, t: int) -> dict[str, np.ndarray]:
        """The recorded simulator state before step ``t`` (``t = 0``: after the reset)."""
        if self.states is None:
            raise DatasetError(f"episode {self.id} records no per-step simulator states")
        return {k: v[t] for k, v in self.states.items()}

    @classmethod
    def from_minari(cls, episode: Any, metadata: Mapping[str, Any]) -> RecordedEpisode:
        """From a ``minari.EpisodeData`` and its episode metadata (``seed``, ``options``)."""
        steps = len(episode.rewards)
        infos = episode.infos or {}
        success = infos.get("success")
        if success is not None:
            success = np.asarray(success, dtype=bool).reshape(-1)
            success = success[1:] if len(success) == steps + 1 else success  # reset entry
        states = infos.get("state")
        if states is not None:
            states = {k: np.asarray(v) for k, v in states.items()}
        options = metadata.get("options") or {}
        initial = options.get("initial_state_dict")
        initial = None if initial is None else {k: np.asarray(v) for k, v in initial.items()}
        seed = metadata.get("seed")
        return cls(
            id=int(episode.id),
            seed=None if seed is None else int(seed),
            actions=np.asarray(episode.actions, dtype=np.float32),
            observations=np.asarray(episode.observations),
            rewards=np.asarray(episode.rewards, dtype=np.float32),
            success=success,
            states=states,
            initial_state=initial,
        )


@dataclasses.dataclass
class ReplayStats:
    """What one replay measured (observation units: radians and metres)."""

    steps: int = 0
    deviation: float = 0.0  # max |replayed observation - recorded observation|
    success_agreement: int = 0  # steps where the replay's success equals the recorded one


class ReplayGym(gym.Wrapper):
    """Plays back a loaded :class:`RecordedEpisode` on a raw Adroit env.

    ``reset`` restores the episode's initial state (``initial_state_dict``, the env's own
    reset option) or resets to its seed. In ``state`` mode, ``step`` first restores the
    recorded state of that step (the env's ``set_env_state``), so deviations do not
    accumulate; the step itself is the simulator's (its observation and render are what
    an evaluation step would give). The deviation of every observation from the recorded
    one is tracked in :attr:`stats`; the returned reward and ``info["success"]`` are the
    recorded ones when the dataset has them.

    Args:
        env: the gymnasium-robotics env (``make_raw_adroit``).
    """

    def __init__(self, env: Any) -> None:
        super().__init__(env)
        self.episode: RecordedEpisode | None = None
        self.stats = ReplayStats()
        self._t = 0

    def load(self, episode: RecordedEpisode) -> None:
        """Play ``episode`` from the next reset on."""
        episode.mode  # noqa: B018  (raises if it cannot be replayed)
        self.episode = episode

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        ep = self._current()
        initial = ep.state(0) if ep.mode == "state" else ep.initial_state
        options = None
        if initial is not None:
            options = {"initial_state_dict": adroit_state_dict(self.env.unwrapped, initial)}
        obs, info = self.env.reset(seed=ep.seed, options=options)
        self.stats, self._t = ReplayStats(), 0
        self._track(obs, 0)
        return obs, info

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        ep, t = self._current(), self._t
        if ep.mode == "state" and t > 0:
            set_adroit_state(self.env.unwrapped, ep.state(t))
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._t = t + 1
        self.stats.steps += 1
        self._track(obs, t + 1)
        if ep.success is not None:
            self.stats.success_agreement += int(bool(info.get("success")) == ep.success[t])
            info = {**info, "success": bool(ep.success[t])}
        else:
            self.stats.success_agreement += 1  # nothing recorded: the replay's flag is kept
        truncated = truncated or self._t >= len(ep.actions)
        return obs, float(ep.rewards[t]), terminated, truncated, info

    def _current(self) -> RecordedEpisode:
        if self.episode is None:
            raise RuntimeError("ReplayGym: load(episode) before reset()")
        return self.episode

    def _track(self, obs: np.ndarray, t: int) -> None:
        recorded = self._current().observations[t]
        dev = float(np.max(np.abs(np.asarray(obs, np.float64) - recorded)))
        self.stats.deviation = max(self.stats.deviation, dev)


class RecordedActions(nn.Module):
    """The recorded action of step ``step_count``, clipped to the action bounds.

    Args:
        actions: ``(T, A)`` recorded actions.
        low: the env's lower action bound.
        high: the env's upper action bound.
    """

    actions: torch.Tensor  # a buffer (follows the module's device)

    def __init__(self, actions: np.ndarray, low: float, high: float) -> None:
        super().__init__()
        self.register_buffer("actions", torch.as_tensor(actions).clamp(low, high))

    def forward(self, step_count: torch.Tensor) -> torch.Tensor:
        return self.actions[step_count.reshape(-1)[0]]
