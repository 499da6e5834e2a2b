"""Shared plumbing for the observation transforms: reset handling, RB use, sim access."""

from __future__ import annotations

from typing import Any

from tensordict import TensorDictBase
from torchrl.envs.transforms import Transform
from torchrl.envs.transforms.utils import _set_missing_tolerance

__all__ = ["ObservationStepTransform", "find_mujoco_sim"]


class ObservationStepTransform(Transform):
    """A transform whose logic lives in ``_call`` and that runs on reset, step and RB samples.

    TorchRL's default ``_reset`` does nothing, which would leave the first observation of
    every episode untransformed; here it runs ``_call`` on the reset tensordict. ``forward``
    (used by replay buffers and direct calls) also runs ``_call``.
    """

    def _reset(
        self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase
    ) -> TensorDictBase:
        with _set_missing_tolerance(self, True):
            return self._call(tensordict_reset)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        return self._call(tensordict)

    def _input(self, tensordict: TensorDictBase, key: Any) -> Any:
        """``tensordict[key]``; None if it is missing while missing keys are tolerated.

        Raises:
            KeyError: ``key`` is missing and missing keys are not tolerated.
        """
        value = tensordict.get(key, None)
        if value is None and not self.missing_tolerance:
            raise KeyError(f"{type(self).__name__}: {key!r} not found in tensordict")
        return value


def find_mujoco_sim(transform: Transform) -> tuple[Any, Any]:
    """The ``(mujoco.MjModel, mujoco.MjData)`` of the simulator under ``transform``'s env.

    Walks ``transform.parent.base_env`` down through gymnasium wrappers (``_env``,
    ``.unwrapped``) to an object with ``model`` and ``data``.

    Raises:
        RuntimeError: the transform is not inside an env, or the env has no MuJoCo
            simulator (e.g. it is on a replay buffer or outside a batched env).
    """
    parent = transform.parent
    if parent is None:
        raise RuntimeError(
            f"{type(transform).__name__} needs the MuJoCo simulator but is not inside an env "
            "(replay buffers have none). Pass a PinholeCamera for simulator-free use."
        )
    obj = getattr(parent.base_env, "_env", None)
    for _ in range(16):
        if obj is None:
            break
        if hasattr(obj, "model") and hasattr(obj, "data"):
            return obj.model, obj.data
        nxt = getattr(obj, "unwrapped", None)
        obj = nxt if nxt is not obj else getattr(obj, "env", None)
    raise RuntimeError(
        f"{type(transform).__name__} needs a MuJoCo env underneath (GymWrapper over a MuJoCo "
        f"gymnasium env); got {type(parent.base_env).__name__}. Inside SerialEnv/ParallelEnv, "
        "put it in each worker's TransformedEnv, not around the batched env."
    )
