"""The environment section (``env.*``): one point-cloud env of a benchmark suite, and
the same config with the suite's per-task defaults filled in."""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import Any


@dataclass
class EnvConfig:
    """One point-cloud environment of a benchmark suite (``envs/<suite>.yaml``).

    Fields left ``None`` take the suite's default for the task, from its benchmark
    definition (:func:`lift3d_rl.envs.resolve_env_config` fills them in, returning a
    :class:`ResolvedEnvConfig`): MetaWorld has one workspace box, robot state and horizon
    for every task; Adroit has them per task.
    """

    suite: str = "metaworld"  # benchmark suite: a key of lift3d_rl.envs.SUITES
    # One task name, or a list of names of the suite: one policy on all of them
    # (lift3d_rl.envs.task_list; ``'env.task=[reach,assembly]'`` on the command line). ``Any``
    # because structured configs cannot type ``str | list[str]``: read it as ``.tasks``
    # (a tuple); envs/task_list.py checks it.
    task: Any = "button-press"
    # None: the suite's (MetaWorld "corner", Adroit "vil_camera"); a list of names
    # ('env.camera=[corner,corner2]') fuses their clouds into one (``Any``: see ``task``)
    camera: Any = None
    image_size: int = 224
    num_points: int = 1024
    max_episode_steps: int | None = None  # horizon; None: the suite's for the task
    # World-frame crop box (metres); None: the suite's box for the task.
    crop_low: list[float] | None = None
    crop_high: list[float] | None = None
    point_rgb: bool = False  # also emit per-point colour (needs a lit RGB render)
    render_rgb: bool = False  # also emit ``pixels`` (video, 2D baselines)
    fast_rgb: bool = True  # shadows/reflections/skybox/MSAA off for RGB renders
    keep_depth: bool = False  # keep the ``depth`` map in the TensorDict (demos with store_depth)
    # Entries of the raw observation that form ``robot_state``; None: the suite's for the
    # task (MetaWorld: EE xyz + gripper; Adroit: the arm + hand joint angles).
    robot_state_indices: list[int] | None = None
    terminate_on_success: bool = False
    device: str = "cpu"

    @property
    def tasks(self) -> tuple[str, ...]:
        """The task names, in order: ``(task,)`` for one name, the list as a tuple.

        The one reading of the name-or-list ``task`` field: code past the config boundary
        (where :func:`lift3d_rl.envs.task_list.normalize_tasks` turns a one-element list
        into its name and :func:`~lift3d_rl.envs.task_list.task_problems` rejects bad lists)
        takes these and branches on ``len(tasks) > 1`` (one policy on several tasks).

        Examples:
            >>> EnvConfig(task="reach").tasks, EnvConfig(task=["reach", "assembly"]).tasks
            (('reach',), ('reach', 'assembly'))
        """
        if isinstance(self.task, str):
            return (self.task,)
        try:
            return tuple(str(t) for t in self.task)  # list, tuple, an OmegaConf ListConfig
        except TypeError:  # not a sequence: task_problems names it
            return (self.task,)


@dataclass(eq=False)
class ResolvedEnvConfig(EnvConfig):
    """An :class:`EnvConfig` whose suite defaults are filled in: what
    :func:`lift3d_rl.envs.resolve_env_config` returns and the env stack requires.

    The same fields in the same order (``dataclasses.asdict`` is that of the
    ``EnvConfig``), with the resolved ones (:data:`lift3d_rl.envs.registry.RESOLVED_FIELDS`)
    typed as set and keyword-only without a default, so a resolved config cannot be built
    with one of them missing. Equal to an ``EnvConfig`` with the same values. Never a
    hydra schema: configs are composed as ``EnvConfig`` and resolved afterwards.
    """

    camera: Any = field(kw_only=True)  # a camera name or a list of names (``Any``: see EnvConfig)
    max_episode_steps: int = field(kw_only=True)
    crop_low: list[float] = field(kw_only=True)
    crop_high: list[float] = field(kw_only=True)
    robot_state_indices: list[int] = field(kw_only=True)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, EnvConfig):
            return NotImplemented
        return all(getattr(self, f.name) == getattr(other, f.name) for f in fields(EnvConfig))

    @classmethod
    def of(cls, cfg: EnvConfig, **changes: Any) -> ResolvedEnvConfig:
        """``cfg`` with ``changes`` as a resolved config (``cfg`` itself if it is one and
        nothing changes).

        Raises:
            ValueError: a resolved field is still ``None`` (names them and the fix).
        """
        values = {f.name: getattr(cfg, f.name) for f in fields(EnvConfig)} | changes
        unset = [f.name for f in fields(cls) if f.kw_only and values[f.name] is None]
        if unset:
            raise ValueError(f"resolve the env config first (resolve_env_config): {unset}")
        if isinstance(cfg, ResolvedEnvConfig) and not changes:
            return cfg
        return cls(**values)
