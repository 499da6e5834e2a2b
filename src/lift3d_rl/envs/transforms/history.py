"""Observation history for policies that condition on the last few steps (DP3).

:class:`ObservationHistory` stacks the last ``steps`` observations of each key under a
new key with a leading time axis (oldest first), as TorchRL's ``UnsqueezeTransform`` +
``CatFrames`` (``padding="same"``): right after a reset, the history repeats the first
observation, so an episode never sees the previous one. This is the online twin of
:func:`lift3d_rl.data.sequences.sequence_samples`, which builds the same histories from
demonstration episodes for training.
"""

from __future__ import annotations

from collections.abc import Sequence

from tensordict.utils import NestedKey
from torchrl.envs.transforms import CatFrames, Compose, UnsqueezeTransform

from lift3d_rl import keys

__all__ = ["ObservationHistory"]


class ObservationHistory(Compose):
    """Stack the last ``steps`` observations: ``(*shape) -> (steps, *shape)`` per key.

    Args:
        steps: history length (``>= 1``; 1 adds only the time axis).
        in_keys: per-step observations.
        out_keys: where the histories go (new keys; the inputs are kept).
        event_dims: number of per-step dimensions of each input (2 for a ``(N, 3)`` cloud,
            1 for a ``(D,)`` state): the time axis goes right before them.

    Examples:
        >>> import torch
        >>> from torchrl.envs import TransformedEnv
        >>> from torchrl.testing.mocking_classes import CountingEnv
        >>> env = TransformedEnv(CountingEnv(max_steps=5),
        ...     ObservationHistory(3, in_keys=["observation"], out_keys=["history"],
        ...                        event_dims=[1]))
        >>> td = env.rollout(3, lambda td: td.set("action", torch.ones(1)))
        >>> td["history"][..., 0].tolist()
        [[0, 0, 0], [0, 0, 1], [0, 1, 2]]
    """

    def __init__(self, steps: int,
                 in_keys: Sequence[NestedKey] = (keys.POINT_CLOUD, keys.ROBOT_STATE),
                 out_keys: Sequence[NestedKey] = (keys.HISTORY_POINT_CLOUD,
                                                  keys.HISTORY_ROBOT_STATE),
                 event_dims: Sequence[int] = (2, 1)) -> None:
        if steps < 1:
            raise ValueError(f"the history needs at least one step; got {steps}")
        if not len(in_keys) == len(out_keys) == len(event_dims):
            raise ValueError("in_keys, out_keys and event_dims must have the same length")
        parts = []
        for src, dst, ndim in zip(in_keys, out_keys, event_dims, strict=True):
            dim = -(int(ndim) + 1)
            parts += [UnsqueezeTransform(dim, in_keys=[src], out_keys=[dst]),
                      CatFrames(N=steps, dim=dim, in_keys=[dst], out_keys=[dst])]
        super().__init__(*parts)
        self.steps = steps
