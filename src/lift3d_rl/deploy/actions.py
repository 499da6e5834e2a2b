"""What a policy's action means on the robot: per-suite physical units, from the simulator.

The policy outputs the action its env takes (MetaWorld, Adroit: commands in ``[-1, 1]``,
which the env clips). :class:`ActionMeaning` says, per group of dimensions, what the
clipped command does in physical units, read from the simulator itself (MetaWorld's
``action_scale``, Adroit's actuator control ranges), so a robot-side controller can execute
it: ``physical = offset + scale * clip(action, low, high)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch

from lift3d_rl.data.recordings.actions import rot6d_to_matrix

__all__ = ["ActionGroup", "ActionMeaning", "RecordedActionMeaning", "action_meaning",
           "recorded_action_meaning"]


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


@dataclass(frozen=True)
class RecordedActionMeaning(ActionMeaning):
    """The actions of a policy trained on an imported recording.

    The policy outputs the training representation normalised with the dataset's stats;
    :meth:`physical` gives the groups of that representation in physical units
    (``position`` m, ``rotation_6d``, ``gripper``; or ``action`` for layouts without a
    pose) and, under ``"recorded"``, the action in the recording's own columns (the
    rotation in its format, the position in its units): what the robot's controller took
    when the demonstrations were recorded. Pose layouts also give ``rotation_matrix``
    ``(..., 3, 3)``.
    """

    layout: Any = None  # lift3d_rl.data.recordings.actions.ActionLayout

    def physical(self, action: np.ndarray) -> dict[str, np.ndarray]:
        out = super().physical(action)
        value = np.clip(np.asarray(action, dtype=np.float64), self.low, self.high)
        value = np.asarray(self.offset) + np.asarray(self.scale) * value
        flat = value.reshape(-1, self.dim)
        lead = value.shape[:-1]
        recorded = self.layout.from_training(flat)
        out["recorded"] = recorded.reshape(*lead, recorded.shape[-1]).astype(np.float32)
        if self.layout.is_pose:
            mat = rot6d_to_matrix(torch.from_numpy(flat[:, 3:9])).numpy()
            out["rotation_matrix"] = mat.reshape(*lead, 3, 3).astype(np.float32)
        return out


def recorded_action_meaning(layout: Any, names: list[str], offset: Any, scale: Any,
                            frame: str) -> RecordedActionMeaning:
    """The meaning of an offline run's actions: its recorded ``layout``
    (:class:`~lift3d_rl.data.recordings.actions.ActionLayout`), the training dimensions'
    ``names`` and the checkpoint's action stats (``physical = offset + scale * action``)."""
    off = tuple(float(v) for v in np.asarray(offset, dtype=np.float64).reshape(-1))
    sc = tuple(float(v) for v in np.asarray(scale, dtype=np.float64).reshape(-1))
    dim = len(off)
    rec = layout.source_dim() or dim
    units = ("position in metres" if layout.position_scale == 1
             else f"position in units of {layout.position_scale} m")
    if layout.is_pose:
        groups: tuple[ActionGroup, ...] = (
            ActionGroup("position", 0, 3, "m", f"end-effector position ({layout.mode}), "
                        f"the recording's {frame} frame"),
            ActionGroup("rotation_6d", 3, 9, "unitless",
                        "6-D rotation (first two columns of the rotation matrix; "
                        "Gram-Schmidt gives rotation_matrix)"),
            *((ActionGroup("gripper", 9, 10, "recorded units", "the recorded gripper "
                           "command"),) if layout.gripper else ()))
        grip = ", gripper" if layout.gripper else ""
        deg = " (degrees)" if layout.degrees and layout.rotation in ("euler", "rotvec") else ""
        what = (f"position (m), 6-D rotation{grip}; recorded as {rec} columns: position, "
                f"rotation {layout.rotation}{deg}{grip} ({units}), {layout.mode}")
    else:
        groups = (ActionGroup("action", 0, dim, "recorded units",
                              "the recorded action's dimensions"),)
        what = f"{dim} recorded action dimensions, as recorded"
    return RecordedActionMeaning(
        dim, -math.inf, math.inf,
        "the policy outputs its training representation normalised with the dataset's "
        f"per-dimension statistics: physical = offset + scale * action gives {what}; "
        "physical['recorded'] is the action in the recording's own columns",
        groups, sc, off,
        {"names": list(names), "layout": layout.to_dict(),
         "recorded_shape": [rec]},
        layout=layout)
