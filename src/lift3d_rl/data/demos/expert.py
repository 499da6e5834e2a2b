"""MetaWorld's scripted expert policies as a TorchRL-ready ``TensorDictModule``.

The experts (``metaworld.policies``) read the raw 39-D state and return actions that
can reach about +-2 (xyz gains are proportional controllers) — outside the env's
``Bounded(-1, 1)`` action space. The module clips them, so the action written to the
TensorDict is exactly the action the environment executes and the one stored in demos.
"""

from __future__ import annotations

import warnings

import numpy as np
import torch
from tensordict.nn import TensorDictModule
from torch import nn

from lift3d_rl import keys

__all__ = ["ScriptedExpert", "expert_task_names", "make_expert"]


def expert_task_names() -> list[str]:
    """Task names (without ``-v3``) that have a scripted MetaWorld expert."""
    from metaworld.policies import ENV_POLICY_MAP

    return sorted(name.removesuffix("-v3") for name in ENV_POLICY_MAP)


class ScriptedExpert(nn.Module):
    """Stateless wrapper around ``metaworld.policies.ENV_POLICY_MAP[f"{task}-v3"]``.

    Args:
        task: MetaWorld task name without the ``-v3`` suffix, e.g. ``"button-press"``.
        clip: clip actions to ``[-clip, clip]`` (the env's bounds); ``None`` keeps the
            raw scripted action (only for analysis: the env would clip it anyway).

    Raises:
        ValueError: if ``task`` has no scripted expert (the message lists valid names).
    """

    def __init__(self, task: str, clip: float | None = 1.0) -> None:
        super().__init__()
        from metaworld.policies import ENV_POLICY_MAP

        name = f"{task}-v3"
        if name not in ENV_POLICY_MAP:
            raise ValueError(
                f"no scripted MetaWorld expert for task {task!r}; expected one of "
                f"{expert_task_names()} (names without the '-v3' suffix)"
            )
        self.task = task
        self.clip = clip
        self._policy = ENV_POLICY_MAP[name]()

    def forward(self, observation: torch.Tensor) -> torch.Tensor:
        """Compute the expert action.

        Args:
            observation: ``(*B, 39)`` raw MetaWorld state (any float dtype).

        Returns:
            ``(*B, 4)`` float32 action, clipped to ``[-clip, clip]`` when ``clip`` is set.
        """
        if observation.shape[-1] != 39:
            raise ValueError(
                f"expected MetaWorld's 39-D state under {keys.PRIVILEGED_STATE!r}; "
                f"got shape {tuple(observation.shape)}"
            )
        batch_shape = observation.shape[:-1]
        flat = observation.detach().reshape(-1, 39).cpu().to(torch.float64).numpy()
        with warnings.catch_warnings():
            # The experts warn on every call that their gains exceed [-1, 1]; we clip.
            warnings.filterwarnings("ignore", message="Constant\\(s\\) may be too high")
            actions = np.stack([self._policy.get_action(o) for o in flat]).astype(np.float32)
        action = torch.from_numpy(actions).reshape(*batch_shape, 4).to(observation.device)
        if self.clip is not None:
            action = action.clamp(-self.clip, self.clip)
        return action


def make_expert(task: str, *, clip: float | None = 1.0) -> TensorDictModule:
    """The scripted expert for ``task`` reading ``privileged_state`` and writing ``action``.

    Args:
        task: MetaWorld task name without ``-v3``.
        clip: see :class:`ScriptedExpert`; the default stores the executed action.

    Returns:
        A ``TensorDictModule`` usable as ``env.rollout(T, expert)`` policy.

    Examples:
        >>> expert = make_expert("button-press")
        >>> expert.in_keys, expert.out_keys
        (['privileged_state'], ['action'])
    """
    return TensorDictModule(
        ScriptedExpert(task, clip=clip), in_keys=[keys.PRIVILEGED_STATE], out_keys=[keys.ACTION]
    )
