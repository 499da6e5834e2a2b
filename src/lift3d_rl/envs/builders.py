"""One-call env builders per suite: ``make_metaworld_env("reach")``, ``make_adroit_env("door")``.

Shortcuts over the registry's :func:`~lift3d_rl.envs.suite.make_suite_env` with each suite's
default camera; they live above the registry and the suites' modules so that neither imports
the other.
"""

from __future__ import annotations

from typing import Any

from lift3d_rl.envs.adroit import adroit_task_name
from lift3d_rl.envs.suite import make_suite_env

__all__ = ["make_adroit_env", "make_metaworld_env"]


def make_metaworld_env(task: str, *, camera: str = "corner", **kwargs: Any) -> Any:
    """A MetaWorld v3 task as a TorchRL ``TransformedEnv`` emitting world-frame clouds.

    Args:
        task: task name without ``-v3`` (see :data:`~lift3d_rl.envs.metaworld.METAWORLD_TASKS`).
        camera: a camera of the Sawyer scene (:data:`~lift3d_rl.envs.cameras.CAMERAS`).
        **kwargs: ``seed``, ``episode_seeds`` and any other
            :class:`~lift3d_rl.config.EnvConfig` field (``num_points``, ``image_size``,
            ``max_episode_steps``, ``crop_low``, ``crop_high``, ``point_rgb``, ...), as
            :func:`~lift3d_rl.envs.suite.make_suite_env` takes them.
    """
    return make_suite_env("metaworld", task, camera=camera, **kwargs)



def make_adroit_env(task: str, *, camera: str = "vil_camera", **kwargs: Any) -> Any:
    """An Adroit task as a TorchRL ``TransformedEnv`` emitting world-frame point clouds.

    Args:
        task: one of :data:`~lift3d_rl.envs.adroit.ADROIT_TASKS`.
        camera: a camera of the task's model (``vil_camera``, ``fixed``; pen: ``view_1..5``).
        **kwargs: ``seed``, ``episode_seeds`` and any other
            :class:`~lift3d_rl.config.EnvConfig` field, as
            :func:`~lift3d_rl.envs.suite.make_suite_env` takes them (fewer points than
            ``num_points`` surviving the crop are padded by repetition); the task's
            ``max_episode_steps``, ``crop_low``/``crop_high`` and ``robot_state_indices``
            default to ``envs/adroit.yaml``.

    Raises:
        ValueError: unknown task or camera (the message lists the valid names), bad sizes,
            or only one crop corner.
    """
    task = adroit_task_name(task)
    if (kwargs.get("crop_low") is None) != (kwargs.get("crop_high") is None):
        raise ValueError("give both crop_low and crop_high, or neither (task default)")
    return make_suite_env("adroit", task, camera=camera, **kwargs)
