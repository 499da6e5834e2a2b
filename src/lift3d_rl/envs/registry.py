"""The suite registry's data: names -> classes, and the fields a benchmark resolves.

The ground floor of :mod:`lift3d_rl.envs`: plain data, no imports, so the benchmark
definitions (:mod:`~lift3d_rl.envs.benchmark`), the shared stack (:mod:`~lift3d_rl.envs.stack`)
and the registry (:mod:`~lift3d_rl.envs.suite`) all read it without importing each other.
"""

from __future__ import annotations

__all__ = ["RESOLVED_FIELDS", "SUITES"]

SUITES: dict[str, str] = {
    "metaworld": "lift3d_rl.envs.metaworld:MetaWorldSuite",
    "adroit": "lift3d_rl.envs.adroit:AdroitSuite",
}
"""Suite name -> ``"module:class"``; the name is also the benchmark YAML's file name.
Imported only when used (no registration by import side effects)."""

RESOLVED_FIELDS: tuple[str, ...] = (
    "camera", "max_episode_steps", "crop_low", "crop_high", "robot_state_indices",
)
"""EnvConfig fields a benchmark definition may set (``env`` and ``task_env`` sections);
:func:`~lift3d_rl.envs.suite.resolve_env_config` fills them, the stack requires them."""
