"""Run a trained policy outside training: load a run, act on a robot's depth frames.

Examples:
    >>> from lift3d_rl.deploy import load_policy  # doctest: +SKIP
    >>> policy = load_policy("runs/quickstart/2026-12-13_13-30-00")  # doctest: +SKIP
    >>> policy.reset()  # doctest: +SKIP
    >>> out = policy.act({"depth": depth, "robot_state": state})  # doctest: +SKIP
    >>> out.action, out.physical["ee_displacement"]  # doctest: +SKIP

See :mod:`lift3d_rl.deploy.policy` (the policy), :mod:`lift3d_rl.deploy.offline` (runs
trained on an imported recording: no simulator, one depth frame per recorded camera) and
:mod:`lift3d_rl.serve` (a policy server for a robot process); cameras and their
calibrations are :mod:`lift3d_rl.cameras`.
"""

from __future__ import annotations

from lift3d_rl.deploy.actions import ActionGroup, ActionMeaning
from lift3d_rl.deploy.load import load_policy
from lift3d_rl.deploy.observation import OBSERVATION_KEYS, ObservationError
from lift3d_rl.deploy.offline import RecordedPolicy
from lift3d_rl.deploy.policy import ActResult, CalibrationMismatchError, DeployedPolicy

__all__ = [
    "OBSERVATION_KEYS",
    "ActResult",
    "ActionGroup",
    "ActionMeaning",
    "CalibrationMismatchError",
    "DeployedPolicy",
    "ObservationError",
    "RecordedPolicy",
    "load_policy",
]
