"""What a policy's action means on the robot: per-suite physical units, from the simulator.

The policy outputs the action its env takes (MetaWorld, Adroit: commands in ``[-1, 1]``,
which the env clips). :class:`ActionMeaning` says, per group of dimensions, what the
clipped command does in physical units, read from the simulator itself (MetaWorld's
``action_scale``, Adroit's actuator control ranges), so a robot-side controller can execute
it: ``physical = offset + scale * clip(action, low, high)``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = ["ActionGroup", "ActionMeaning", "action_meaning"]


@dataclass(frozen=True)
class ActionGroup:
    """Dimensions ``[start, stop)`` of the action, in ``unit`` after the affine map."""

    name: str
    start: int
    stop: int
    unit: str
    description: str


@dataclass(frozen=True)
class ActionMeaning:
    """The action's bounds, groups and the map to physical units (per dimension)."""

    dim: int
    low: float
    high: float
    description: str
    groups: tuple[ActionGroup, ...] = ()
    scale: tuple[float, ...] = ()
    offset: tuple[float, ...] = ()
    extra: dict[str, Any] = field(default_factory=dict)

    def physical(self, action: np.ndarray) -> dict[str, np.ndarray]:
        """``{group name: (..., stop - start) float32}`` in physical units (clipped first)."""
        a = np.clip(np.asarray(action, dtype=np.float64), self.low, self.high)
        scale = np.asarray(self.scale or [1.0] * self.dim)
        offset = np.asarray(self.offset or [0.0] * self.dim)
        value = (offset + scale * a).astype(np.float32)
        return {g.name: value[..., g.start:g.stop] for g in self.groups}

    def to_dict(self) -> dict[str, Any]:
        return {"shape": [self.dim], "low": self.low, "high": self.high,
                "description": self.description,
                "groups": [{"name": g.name, "dims": [g.start, g.stop], "unit": g.unit,
                            "description": g.description} for g in self.groups],
                "physical": "offset + scale * clip(action, low, high)",
                "scale": list(self.scale), "offset": list(self.offset), **self.extra}


def _metaworld(raw: Any, dim: int, low: float, high: float) -> ActionMeaning:
    step = float(raw.action_scale)
    return ActionMeaning(
        dim, low, high,
        "MetaWorld Sawyer: [dx, dy, dz, gripper] in [-1, 1]. The end-effector (mocap) target "
        f"moves by action[:3] * {step} m per control step in the world frame (the frame of "
        "the point cloud); action[3] is the gripper effort (-1 opens, +1 closes).",
        (ActionGroup("ee_displacement", 0, 3, "m", "end-effector target displacement this "
                     "step, world frame"),
         ActionGroup("gripper", 3, 4, "effort", "-1 open ... +1 close")),
        (step, step, step, 1.0), (0.0,) * 4)


def _adroit(raw: Any, dim: int, low: float, high: float) -> ActionMeaning:
    mean = np.asarray(raw.act_mean, dtype=np.float64).reshape(-1)
    rng = np.asarray(raw.act_rng, dtype=np.float64).reshape(-1)
    return ActionMeaning(
        dim, low, high,
        f"Adroit ShadowHand: {dim} actuator commands in [-1, 1], mapped to each actuator's "
        "control range (joint position targets in rad, the arm's slide joints in m).",
        (ActionGroup("actuator_targets", 0, dim, "rad or m", "position targets of the "
                     "actuators, in the model's actuator order"),),
        tuple(float(x) for x in rng), tuple(float(x) for x in mean))


_SUITES = {"metaworld": _metaworld, "adroit": _adroit}


def action_meaning(suite: str, raw_env: Any, dim: int, low: float, high: float) -> ActionMeaning:
    """The meaning of a suite's actions, read from its raw simulator env (``env.unwrapped``).

    Suites without an entry get the bounds and an identity map.
    """
    make = _SUITES.get(suite)
    if make is not None and raw_env is not None:
        try:
            return make(raw_env, dim, low, high)
        except AttributeError:  # a suite version without the attribute: bounds only
            pass
    return ActionMeaning(dim, low, high, f"{suite}: {dim}-D action in the env's own units",
                         (ActionGroup("action", 0, dim, "env units", "as the env takes it"),))
