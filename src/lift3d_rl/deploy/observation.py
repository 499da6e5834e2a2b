"""What :meth:`~lift3d_rl.deploy.policy.DeployedPolicy.act` takes: the robot-side keys and
their checks, before any transform runs.

An observation is a dict of numpy arrays (or tensors): ``depth`` or ``point_cloud``,
``rgb`` when the run used colour, ``robot_state`` when it read one; each may carry one
leading batch axis ``B`` (one entry per robot). :func:`parse_observation` refuses anything
else with an :class:`ObservationError` naming the key, its shape and what the run expects.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import torch

__all__ = ["DEPTH", "OBSERVATION_KEYS", "POINT_CLOUD", "RGB", "ROBOT_STATE", "ObservationError",
           "depth_array", "list_shapes", "parse_observation", "writable"]

# what act() takes (robot-side names; the TensorDict keys are in lift3d_rl.keys)
DEPTH, POINT_CLOUD, RGB, ROBOT_STATE = "depth", "point_cloud", "rgb", "robot_state"
OBSERVATION_KEYS = (DEPTH, POINT_CLOUD, RGB, ROBOT_STATE)


class ObservationError(ValueError):
    """An observation the policy cannot take (missing key, wrong shape, no point left)."""


def list_shapes(value: Any) -> list[Any]:
    """The shapes of a sequence's elements (for messages)."""
    out: list[Any] = []
    for v in list(value)[:8]:
        try:
            out.append(tuple(np.shape(v)))
        except ValueError:  # itself ragged
            out.append("ragged")
    return out


def _array(value: Any, label: str) -> np.ndarray:
    """``value`` as a numeric array; ``label`` names it in messages (``"'rgb'"``)."""
    if torch.is_tensor(value):
        value = value.detach().cpu().numpy()
    try:
        arr = np.asarray(value)
    except ValueError:  # numpy refuses a ragged list
        arr = np.empty(0, dtype=object)
    if arr.dtype == object:
        if isinstance(value, list | tuple):
            shapes = list_shapes(value)
            raise ObservationError(
                f"{label} is a list of {len(value)} arrays of shapes {shapes}: a "
                "batch (a leading B axis) needs one shape for all robots; give one array per "
                "call, resize the frames to the calibration's size, or (runs fusing several "
                "cameras) a dict {camera name: (H, W) array}")
        raise ObservationError(f"{label} is not a numeric array")
    return arr


def depth_array(value: Any, label: str = repr(DEPTH)) -> np.ndarray:
    """A depth observation as an array, refusing a trailing channel axis.

    ``(H, W, 1)`` (how LeRobot and OpenCV store one-channel images) is refused rather than
    squeezed: with a batch, ``(B, H, W)`` and ``(H, W, 1)`` are both three-dimensional, and
    guessing which one was meant would silently act on the wrong image.
    """
    arr = _array(value, label)
    if arr.ndim in (3, 4) and arr.shape[-1] == 1 and arr.shape[-2] > 1:
        lead = "B, " if arr.ndim == 4 else ""
        raise ObservationError(
            f"{label} has shape {arr.shape}: a trailing channel axis (depth stored as an "
            f"image ({lead}H, W, 1), as LeRobot and OpenCV do); depth is ({lead}H, W): pass "
            "depth[..., 0]")
    return arr


def writable(arr: np.ndarray, dtype: Any) -> np.ndarray:
    """``arr`` as a C-contiguous, writable array of ``dtype`` (received buffers are
    read-only), copied only when needed."""
    return np.require(arr, dtype=dtype, requirements=["C", "W"])


def _lead(arr: np.ndarray, event_dims: int, name: str, shape: str) -> tuple[int, ...]:
    """The leading (batch) axes of ``arr`` beyond its ``event_dims`` (one at most)."""
    if arr.ndim not in (event_dims, event_dims + 1):
        raise ObservationError(f"{name!r} must be {shape} (or B x {shape} for a batch); got "
                               f"shape {arr.shape}")
    return tuple(arr.shape[: arr.ndim - event_dims])


def _arrays(observation: Mapping[str, Any], state_shape: Sequence[int] | None,
            state_doc: str, needs_rgb: bool) -> dict[str, np.ndarray]:
    """The observation's entries as arrays, refusing unknown and missing keys."""
    if not isinstance(observation, Mapping):
        raise ObservationError(f"an observation is a dict of arrays; got "
                               f"{type(observation).__name__}")
    unknown = sorted(set(observation) - set(OBSERVATION_KEYS))
    if unknown:
        raise ObservationError(f"unknown observation keys {unknown}; expected some of "
                               f"{list(OBSERVATION_KEYS)} (see policy.metadata())")
    got = {k: depth_array(v) if k == DEPTH else _array(v, f"observation {k!r}")
           for k, v in observation.items() if v is not None}
    missing = []
    if DEPTH not in got and POINT_CLOUD not in got:
        missing.append(f"{DEPTH!r} (H, W) or {POINT_CLOUD!r} (M, 3)")
    if state_shape is not None and ROBOT_STATE not in got:
        missing.append(f"{ROBOT_STATE!r} {tuple(state_shape)} ({state_doc})")
    if needs_rgb and RGB not in got and DEPTH in got:
        missing.append(f"{RGB!r} (H, W, 3) uint8 (the run used colour)")
    if missing:
        raise ObservationError(f"observation lacks {', '.join(missing)}; got keys "
                               f"{sorted(got)}")
    if DEPTH in got and POINT_CLOUD in got:
        raise ObservationError(f"give {DEPTH!r} or {POINT_CLOUD!r}, not both")
    return got


def parse_observation(observation: Mapping[str, Any], *,
                      robot_state_shape: Sequence[int] | None, robot_state_doc: str,
                      needs_rgb: bool) -> dict[str, Any]:
    """The observation's entries as arrays, checked, plus ``"batch"``: ``B``, or 0 unbatched.

    Args:
        observation: what :meth:`~lift3d_rl.deploy.policy.DeployedPolicy.act` was given.
        robot_state_shape: the run's robot-state shape (None: the run reads none).
        robot_state_doc: its units and order (for messages).
        needs_rgb: whether the run reads colour (a depth observation then needs ``rgb``).

    Raises:
        ObservationError: unknown or missing keys, wrong shapes or dtypes, entries that
            disagree on the batch size.
    """
    got = _arrays(observation, robot_state_shape, robot_state_doc, needs_rgb)
    lead = {}
    if DEPTH in got:
        lead[DEPTH] = _lead(got[DEPTH], 2, DEPTH, "(H, W)")
    else:
        lead[POINT_CLOUD] = _lead(got[POINT_CLOUD], 2, POINT_CLOUD, "(M, 3)")
        if got[POINT_CLOUD].shape[-1] != 3:
            raise ObservationError(f"{POINT_CLOUD!r} must be (M, 3) xyz in metres; got "
                                   f"shape {got[POINT_CLOUD].shape}")
    if RGB in got:
        lead[RGB] = _lead(got[RGB], 3, RGB, "(H, W, 3)")
        if got[RGB].shape[-1] != 3 or got[RGB].dtype != np.uint8:
            raise ObservationError(f"{RGB!r} must be (H, W, 3) uint8; got shape "
                                   f"{got[RGB].shape}, dtype {got[RGB].dtype}")
    if robot_state_shape is not None:
        s, shape = got[ROBOT_STATE], tuple(robot_state_shape)
        lead[ROBOT_STATE] = _lead(s, len(shape), ROBOT_STATE, str(robot_state_shape))
        if tuple(s.shape[s.ndim - len(shape):]) != shape:
            raise ObservationError(
                f"{ROBOT_STATE!r} must have shape {shape} ({robot_state_doc}); got {s.shape}")
        if not np.isfinite(s).all():
            raise ObservationError(f"{ROBOT_STATE!r} holds NaN or inf: {s}")
    leads = set(lead.values())
    if len(leads) > 1:
        raise ObservationError(f"observation entries disagree on the batch size: {lead}")
    (batch_shape,) = leads
    if len(batch_shape) > 1:
        raise ObservationError(f"one leading batch dimension at most; got {batch_shape}")
    if batch_shape == (0,):
        raise ObservationError("an empty batch (B = 0)")
    out: dict[str, Any] = dict(got)
    out["batch"] = batch_shape[0] if batch_shape else 0
    return out
