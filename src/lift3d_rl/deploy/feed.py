"""A TorchRL env whose "simulator" is the stream of observations a robot hands in.

A deployed policy must see exactly what it saw in collector evaluation, including what the
env adds for it (DP3's :class:`~lift3d_rl.envs.transforms.ObservationHistory` and
``InitTracker``, from ``policy.env_transforms()``) and the way a collector carries a
chunked policy's cache from step to step (``step_and_maybe_reset``). Rather than
re-implement either, :class:`ObservationFeed` is an ``EnvBase`` that returns the observation
it was last fed on ``reset`` and ``step``; the policy's own transforms go on top, and
:class:`~lift3d_rl.deploy.policy.DeployedPolicy` drives it as a collector drives an env.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

__all__ = ["ObservationFeed"]


class ObservationFeed(EnvBase):
    """``reset``/``step`` return the fed observation; reward 0; done where a reset is due.

    Args:
        observation_spec: the per-element spec of the fed observations (unbatched).
        action_shape: ``(A,)``.
        action_low: action lower bound.
        action_high: action upper bound.
        batch_size: ``[]`` for one robot, ``[B]`` for several.
    """

    def __init__(self, observation_spec: Composite, action_shape: tuple[int, ...],
                 action_low: float, action_high: float, batch_size: torch.Size) -> None:
        super().__init__(batch_size=batch_size)
        batch = tuple(batch_size)
        self.observation_spec = observation_spec.expand(*batch, *observation_spec.shape)
        self.action_spec = Bounded(action_low, action_high, (*batch, *action_shape))
        self.reward_spec = Unbounded((*batch, 1))
        self.done_spec = Composite(
            done=Categorical(2, (*batch, 1), dtype=torch.bool),
            terminated=Categorical(2, (*batch, 1), dtype=torch.bool),
            shape=batch)
        self.pending: TensorDictBase | None = None
        self.restart = torch.zeros((*batch, 1), dtype=torch.bool)

    def _fed(self) -> TensorDictBase:
        if self.pending is None:
            raise RuntimeError("no observation was fed (call DeployedPolicy.act)")
        return self.pending.clone()

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        out = self._fed()
        zeros = torch.zeros((*self.batch_size, 1), dtype=torch.bool)
        out.set("done", zeros)
        out.set("terminated", zeros.clone())
        return out

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        out = self._fed()
        out.set("reward", torch.zeros((*self.batch_size, 1)))
        out.set("done", self.restart.clone())
        out.set("terminated", self.restart.clone())
        return out

    def _set_seed(self, seed: int | None) -> None:
        return None
