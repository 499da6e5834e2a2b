"""Robot proprioception sliced out of the simulator's privileged state vector."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from torchrl.data import Composite, Unbounded

from lift3d_rl import keys
from lift3d_rl.envs.transforms._base import ObservationStepTransform

__all__ = ["RobotState", "METAWORLD_ROBOT_STATE"]

METAWORLD_ROBOT_STATE: tuple[int, ...] = (0, 1, 2, 3)
"""MetaWorld's ``privileged_state[:4]``: end-effector (TCP) xyz in metres + gripper opening
[0, 1]."""


class RobotState(ObservationStepTransform):
    """Write ``robot_state = privileged_state[..., indices]`` (float32); simulator-free.

    Args:
        indices: entries of the state vector to keep (default: EE xyz + gripper).
        in_key: the full state vector (:data:`lift3d_rl.keys.PRIVILEGED_STATE`).
        out_key: robot-state key.

    Examples:
        >>> RobotState()(TensorDict({"privileged_state": torch.arange(39.0)}))["robot_state"]
        tensor([0., 1., 2., 3.])
    """

    def __init__(
        self,
        indices: Sequence[int] = METAWORLD_ROBOT_STATE,
        *,
        in_key: str = keys.PRIVILEGED_STATE,
        out_key: str = keys.ROBOT_STATE,
    ) -> None:
        if len(indices) == 0:
            raise ValueError("indices must select at least one observation entry")
        super().__init__(in_keys=[in_key], out_keys=[out_key])
        self.indices = [int(i) for i in indices]
        self.register_buffer("_index", torch.tensor(self.indices, dtype=torch.long))

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        obs = self._input(next_tensordict, self.in_keys[0])
        if obs is None:
            return next_tensordict
        state = obs.index_select(-1, self._index.to(obs.device)).to(torch.float32)
        next_tensordict.set(self.out_keys[0], state)
        return next_tensordict

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        src = observation_spec[self.in_keys[0]]
        if max(self.indices) >= src.shape[-1]:
            raise ValueError(
                f"robot-state indices {self.indices} exceed the observation size {src.shape[-1]}"
            )
        observation_spec[self.out_keys[0]] = Unbounded(
            (*src.shape[:-1], len(self.indices)), dtype=torch.float32, device=src.device
        )
        return observation_spec
