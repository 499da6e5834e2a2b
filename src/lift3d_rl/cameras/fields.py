"""A camera's mapping (either layout of :mod:`lift3d_rl.cameras.calibration`) -> fields.

One parser for every calibration a user writes: a rig file's entries, a run's or a
robot's one camera, a request on the policy server's wire. Aliases are resolved here
(``K`` or ``intrinsics``, ``image_size`` or ``width``/``height``, ``max_depth`` or
``depth_range``, ``ros``/``mujoco``/... conventions); the constructor then checks the values.

Examples:
    >>> missing_fields({"image_size": [4, 4]})
    ['depth_scale', 'camera_to_world', 'intrinsics']
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from lift3d_rl.cameras.checks import (
    image_size_from,
    intrinsics_from_fields,
    k_matrix,
    matrix_field,
    number,
)
from lift3d_rl.cameras.conventions import CONVENTION_ALIASES, CONVENTIONS, convention_name

__all__ = ["FIELDS", "missing_fields", "parse_fields"]

FIELDS = frozenset({"name", "width", "height", "image_size", "intrinsics", "K", "fx", "fy",
                    "cx", "cy", "camera_to_world", "convention", "depth_scale", "depth_range",
                    "max_depth", "key", "rgb_key"})
"""What a camera's mapping may hold (both layouts)."""


def missing_fields(d: Mapping[str, Any], *, require_pose: bool = True) -> list[str]:
    """The required fields ``d`` lacks, in the order a user would add them."""
    out = []
    if "image_size" not in d and not ("width" in d and "height" in d):
        out.append("image_size")
    if "depth_scale" not in d:
        out.append("depth_scale")
    if require_pose and "camera_to_world" not in d:
        out.append("camera_to_world")
    if "intrinsics" not in d and "K" not in d and not all(n in d for n in ("fx", "fy", "cx",
                                                                            "cy")):
        out.append("intrinsics")
    return out


def parse_fields(d: Mapping[str, Any]) -> dict[str, Any]:
    """The constructor's arguments from a mapping ``missing_fields`` found complete.

    Raises:
        ValueError: a malformed field (named).
    """
    size = d["image_size"] if "image_size" in d else [d["height"], d["width"]]
    height, width = image_size_from(size)
    k = d.get("intrinsics")
    if k is not None and not isinstance(k, Mapping):  # the 3x3 K of the one-camera layout
        km = k_matrix(k)
        fx, fy, cx, cy = float(km[0, 0]), float(km[1, 1]), float(km[0, 2]), float(km[1, 2])
    elif "intrinsics" in d or "K" in d:
        fx, fy, cx, cy = intrinsics_from_fields(d)
    else:
        fx, fy, cx, cy = (number(d[n], n) for n in ("fx", "fy", "cx", "cy"))
    rng = d.get("depth_range", [0.0, None])
    if not isinstance(rng, Sequence) or isinstance(rng, str) or len(rng) != 2:
        raise ValueError(f"depth_range must be [min, max] metres; got {rng!r}")
    lo = number(rng[0] or 0.0, "depth_range[0]")
    hi = math.inf if rng[1] is None else number(rng[1], "depth_range[1]")
    if d.get("max_depth") is not None:
        hi = number(d["max_depth"], "max_depth")
    conv = convention_name(d.get("convention", "opencv"))
    if conv is None:
        aliases = sorted(set(CONVENTION_ALIASES) - set(CONVENTIONS))
        raise ValueError(f"unknown convention {d.get('convention')!r}; expected one of "
                         f"{list(CONVENTIONS)} (or an alias: {aliases})")
    for k_name in ("key", "rgb_key"):
        if d.get(k_name) is not None and not isinstance(d[k_name], str):
            raise ValueError(f"{k_name} must be a dataset feature name (a string); got "
                             f"{d[k_name]!r}")
    c2w = matrix_field(d.get("camera_to_world", np.eye(4)), "camera_to_world",
                       ((4, 4), (3, 4)))
    return {"height": height, "width": width, "fx": fx, "fy": fy, "cx": cx, "cy": cy,
            "camera_to_world": c2w, "convention": conv,
            "depth_scale": number(d["depth_scale"], "depth_scale"), "depth_range": (lo, hi),
            "key": d.get("key"), "rgb_key": d.get("rgb_key")}
