"""The training-time point-cloud augmentation of a BC run (``augment.*``)."""

from __future__ import annotations

from typing import Any

from tensordict import TensorDictBase

from lift3d_rl import keys
from lift3d_rl.config import BCConfig
from lift3d_rl.envs.suite import get_suite
from lift3d_rl.envs.transforms.augment import Augmentation, make_augmentation

__all__ = ["bc_augmentation"]


def _key(data: TensorDictBase, leaf: str) -> Any:
    for key in data.keys(include_nested=True, leaves_only=True):
        if key == leaf or (isinstance(key, tuple) and key[-1] == leaf):
            return key
    return None


def _frame(cfg: BCConfig) -> tuple[list[int] | None, list[int] | None, list[float]]:
    """``(robot-state position starts, action delta starts, box centre)`` of the run's env."""
    suite = get_suite(cfg.env.suite)
    defaults = suite.definition["env"]
    task = cfg.env.tasks[0]  # a task list shares one frame
    defaults = {**defaults, **suite.task_defaults(task)}
    low = cfg.env.crop_low or defaults["crop_low"]
    high = cfg.env.crop_high or defaults["crop_high"]
    centre = [(a + b) / 2 for a, b in zip(low, high, strict=True)]
    frame = suite.definition.get("world_frame")
    if not frame:
        return None, None, centre
    indices = list(cfg.env.robot_state_indices or defaults["robot_state_indices"])
    starts = [j for j in range(len(indices) - 2) for i in frame["observation_positions"]
              if indices[j : j + 3] == [i, i + 1, i + 2]]
    return starts, list(frame["action_deltas"]), centre


def bc_augmentation(cfg: BCConfig, train_data: TensorDictBase,
                    policy: Any = None) -> Augmentation | None:
    """The :class:`~lift3d_rl.envs.transforms.augment.Augmentation` of ``cfg.augment`` for
    batches of ``train_data`` (None when augmentation is off).

    Raises:
        ValueError: the options cannot apply (no cloud in the data, rigid options on a
            joint-space suite or on a policy that normalises its own action samples).
    """
    a = cfg.augment
    if not a.enabled:
        return None
    cloud_key = _key(train_data, keys.POINT_CLOUD)
    if cloud_key is None:
        raise ValueError("augment.* needs point clouds in the training data (image policies "
                         "have none); switch augmentation off")
    state, action, centre = _frame(cfg)
    if (a.rotate or a.translate or a.scale) and getattr(policy, "training_samples", None):
        raise ValueError("augment.rotate/translate/scale: this policy builds its own (normalised) "
                         "action samples; only jitter, dropout and random_fps apply")
    aug = make_augmentation(a, centre=centre, state_positions=state, action_deltas=action,
                            seed=a.seed * 1_000_003 + cfg.seed, cloud_key=cloud_key)
    state_key = _key(train_data, keys.ROBOT_STATE)
    for t in aug.transforms if aug is not None else ():
        if hasattr(t, "state_key") and state_key is not None:
            t.state_key = state_key
    return aug
