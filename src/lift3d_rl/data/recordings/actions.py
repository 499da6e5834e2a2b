"""End-effector actions of real robots: one training representation and per-dimension stats.

A recorded 7-DoF action is a position, a rotation and a gripper command, absolute (target
pose) or delta (relative motion), with the rotation stored however the recording stack
liked: quaternion (``xyzw`` or ``wxyz``), Euler angles (any axis sequence, radians or
degrees), axis-angle, a 3x3 matrix or the continuous 6-D form. :class:`ActionLayout`
describes the recorded columns and converts them to the one representation policies train
on::

    [x, y, z (metres), r6 (6-D rotation: the first two columns of R), gripper]   # 10 dims

The 6-D form (Zhou et al., CVPR 2019) is continuous, unlike quaternions (double cover)
and Euler angles (gimbal lock), so a regressed value is always a valid rotation after
Gram-Schmidt (:func:`rot6d_to_matrix`). ``rotation="none"`` keeps the recorded columns as
they are (MetaWorld's 4-D actions, joint-space actions).

:class:`ActionStats` holds per-dimension statistics of the training split; policies train
on normalised actions and :meth:`ActionStats.denormalize` gives physical units back. The
stats travel with the dataset (``metadata.json``: ``actions``) and with checkpoints (an
:class:`ActionNormalizer` submodule of the policy, see :func:`attach_action_stats`), so
code that loads a run (deployment) outputs metres, a rotation and the gripper command.
The 6-D rotation columns are unit vectors already: their stats are the identity, so the
rotation-aware loss (:func:`rotation_loss`) sees true rotations.

Examples:
    >>> layout = ActionLayout(rotation="quat_xyzw")
    >>> a = np.array([[0.4, 0.0, 0.3, 0.0, 0.0, 0.0, 1.0, 0.08]])
    >>> layout.to_training(a).astype(np.float64).round(3).tolist()
    [[0.4, 0.0, 0.3, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.08]]
    >>> layout.from_training(layout.to_training(a)).astype(np.float64).round(3).tolist()
    [[0.4, 0.0, 0.3, 0.0, 0.0, 0.0, 1.0, 0.08]]
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import torch
from torch import nn

__all__ = [
    "ACTION_MODES",
    "EULER_ORDERS",
    "NORMALIZATIONS",
    "ROTATIONS",
    "ActionLayout",
    "ActionNormalizer",
    "ActionStats",
    "action_errors",
    "action_stats_from_state_dict",
    "attach_action_stats",
    "matrix_to_rot6d",
    "rot6d_to_matrix",
    "rotation_loss",
]

ROTATIONS = ("none", "quat_xyzw", "quat_wxyz", "euler", "rotvec", "matrix", "rot6d")
"""Recorded rotation formats; ``euler`` uses :attr:`ActionLayout.euler_order`."""
_ROT_WIDTH = {"quat_xyzw": 4, "quat_wxyz": 4, "euler": 3, "rotvec": 3, "matrix": 9, "rot6d": 6}
EULER_ORDERS = tuple(a + b + c for a in "xyz" for b in "xyz" for c in "xyz" if a != b != c)
"""scipy axis sequences: lower case extrinsic (``xyz``), upper case intrinsic (``XYZ``);
neighbouring axes differ (``xyx`` is valid, ``xxy`` is not)."""
EULER_ORDERS = EULER_ORDERS + tuple(o.upper() for o in EULER_ORDERS)
MIN_QUAT_NORM = 1e-3
"""Below this norm a quaternion is no rotation: normalising it gives an arbitrary one."""
QUAT_NORM_TOLERANCE = 0.05
"""Recorded quaternions are unit quaternions up to rounding: a norm further from 1 than
this is warned about (the recording stored something else, or scaled them)."""
ACTION_MODES = ("absolute", "delta")
NORMALIZATIONS = ("zscore", "minmax", "none")
"""``zscore``: (a - mean) / std; ``minmax``: [min, max] -> [-1, 1]; ``none``: as recorded."""
STATS_BUFFER = "action_normalizer"


def rot6d_to_matrix(r6: torch.Tensor) -> torch.Tensor:
    """``(..., 6)`` -> ``(..., 3, 3)`` rotation by Gram-Schmidt (columns a, b, a x b)."""
    a, b = r6[..., 0:3], r6[..., 3:6]
    x = nn.functional.normalize(a, dim=-1, eps=1e-8)
    b = b - (x * b).sum(-1, keepdim=True) * x
    y = nn.functional.normalize(b, dim=-1, eps=1e-8)
    z = torch.linalg.cross(x, y, dim=-1)
    return torch.stack([x, y, z], dim=-1)


def matrix_to_rot6d(m: np.ndarray | torch.Tensor) -> Any:
    """``(..., 3, 3)`` -> ``(..., 6)``: the first column, then the second."""
    if isinstance(m, torch.Tensor):
        return torch.cat([m[..., :, 0], m[..., :, 1]], -1)
    return np.concatenate([m[..., :, 0], m[..., :, 1]], -1)


@dataclass(frozen=True)
class ActionLayout:
    """How a dataset's recorded action columns are laid out.

    Columns are ``position (3) | rotation (width of the format) | gripper (1)``, in that
    order; ``rotation="none"`` means no pose at all: the columns are used as recorded.

    Attributes:
        rotation: one of :data:`ROTATIONS`.
        euler_order: scipy axis sequence for ``euler`` (``"xyz"`` extrinsic, ``"XYZ"``
            intrinsic).
        degrees: Euler angles / rotation vectors in degrees instead of radians.
        gripper: a gripper column follows the rotation.
        mode: ``"absolute"`` (target poses) or ``"delta"`` (relative motions); recorded
            and kept (a delta stays a delta: its rotation part is the relative rotation).
        position_scale: metres per recorded position unit (0.001 for millimetres).
    """

    rotation: str = "none"
    euler_order: str = "xyz"
    degrees: bool = False
    gripper: bool = True
    mode: str = "absolute"
    position_scale: float = 1.0

    def __post_init__(self) -> None:
        if self.rotation not in ROTATIONS:
            raise ValueError(f"unknown action rotation {self.rotation!r}; expected one of "
                             f"{list(ROTATIONS)} (--action-rotation)")
        if self.mode not in ACTION_MODES:
            raise ValueError(f"unknown action mode {self.mode!r}; expected one of "
                             f"{list(ACTION_MODES)}")
        if self.rotation == "euler" and self.euler_order not in EULER_ORDERS:
            raise ValueError(f"unknown Euler axis sequence {self.euler_order!r} "
                             f"(--euler-order); expected one of {list(EULER_ORDERS)} (lower "
                             "case: extrinsic, about the fixed axes; upper case: intrinsic, "
                             "about the rotating axes)")
        scale = self.position_scale
        if isinstance(scale, bool) or not isinstance(scale, int | float) \
                or not (np.isfinite(scale) and scale > 0):
            raise ValueError(f"position_scale (--position-scale) must be a positive number of "
                             f"metres per recorded unit (1 for metres, 0.001 for millimetres); "
                             f"got {scale!r}")

    @property
    def is_pose(self) -> bool:
        return self.rotation != "none"

    def source_dim(self) -> int | None:
        """Recorded columns (None: any, for ``rotation="none"``)."""
        return 3 + _ROT_WIDTH[self.rotation] + int(self.gripper) if self.is_pose else None

    def training_dim(self, source_dim: int) -> int:
        return 9 + int(self.gripper) if self.is_pose else source_dim

    def dim_names(self, source_dim: int) -> list[str]:
        """Names of the training dimensions (``x, y, z, r6_0..r6_5, gripper``)."""
        if not self.is_pose:
            return [f"a{i}" for i in range(source_dim)]
        return ["x", "y", "z", *[f"r6_{i}" for i in range(6)]] + (["gripper"] * self.gripper)

    def check(self, actions: np.ndarray, *, source: str) -> None:
        """Raise a ValueError naming ``source`` when the columns do not fit this layout or a
        rotation is degenerate (naming the frames); warn on implausible rotations.

        Warned (:class:`UserWarning`), not refused, because they can be legitimate:
        quaternions whose norm is far from 1 (they are normalised), and Euler angles or
        rotation vectors beyond 2 pi radians without ``degrees`` (unwrapped angles, or
        degrees read as radians).
        """
        self._check_columns(actions, source)
        if self.is_pose:
            for doubt in self._rotation_problems(np.asarray(actions, np.float64), source):
                warnings.warn(doubt, stacklevel=2)

    def _check_columns(self, actions: np.ndarray, source: str) -> None:
        want = self.source_dim()
        if want is not None and actions.ndim != 2:
            raise ValueError(f"{source}: actions must be (T, {want}); got shape {actions.shape}")
        if want is not None and actions.shape[-1] != want:
            raise ValueError(
                f"{source}: actions have {actions.shape[-1]} columns, but the layout "
                f"(rotation={self.rotation}, gripper={self.gripper}) needs {want} (position 3 "
                f"+ rotation {_ROT_WIDTH[self.rotation]} + gripper {int(self.gripper)}); set "
                "--action-rotation / --no-gripper to what the recording holds")

    def _rotation_problems(self, a: np.ndarray, source: str) -> list[str]:
        """Raise on degenerate rotations; return the warnings (one per kind of doubt)."""
        w = _ROT_WIDTH[self.rotation]
        rot = a[:, 3:3 + w]

        def frames(mask: np.ndarray) -> str:
            idx = np.flatnonzero(mask)
            return f"frames {idx[:5].tolist()}{' ...' if idx.size > 5 else ''}"

        doubts = []
        if self.rotation in ("quat_xyzw", "quat_wxyz"):
            norm = np.linalg.norm(rot, axis=1)
            tiny = norm < MIN_QUAT_NORM
            if tiny.any():
                raise ValueError(
                    f"{source}: quaternions of norm {float(norm[tiny].min()):.3g} at "
                    f"{frames(tiny)} (below {MIN_QUAT_NORM}): a zero quaternion is no "
                    "rotation, and normalising one gives an arbitrary turn; repair or drop "
                    "those frames (nothing was written)")
            off = np.abs(norm - 1) > QUAT_NORM_TOLERANCE
            if off.any():
                doubts.append(f"{source}: quaternions of norm {float(norm[off].min()):.3g} to "
                              f"{float(norm[off].max()):.3g} at {frames(off)}, not 1: they are "
                              "normalised, but a recording stores unit quaternions; check "
                              "that these columns are a quaternion (--action-rotation)")
        elif self.rotation in ("euler", "rotvec") and not self.degrees:
            size = np.abs(rot).max(1) if self.rotation == "euler" else np.linalg.norm(rot, axis=1)
            big = size > 2 * np.pi
            if big.any():
                what = "Euler angles" if self.rotation == "euler" else "rotation vectors"
                doubts.append(f"{source}: {what} up to {float(size.max()):.3g} at {frames(big)}"
                              ", beyond 2 pi radians: degrees? pass --degrees "
                              "(ActionLayout(degrees=True)); unwrapped radians are used as "
                              "they are")
        elif self.rotation == "rot6d":
            x, y = rot[:, :3], rot[:, 3:]
            nx, ny = np.linalg.norm(x, axis=1), np.linalg.norm(y, axis=1)
            cross = np.linalg.norm(np.cross(x, y), axis=1)
            bad = (nx < 1e-6) | (ny < 1e-6) | (cross < 1e-3 * nx * ny)
            if bad.any():
                raise ValueError(f"{source}: 6-D rotations with a zero column or parallel "
                                 f"columns at {frames(bad)}: they define no rotation (the "
                                 "two columns must span a plane); repair or drop those frames")
        elif self.rotation == "matrix":
            m = rot.reshape(-1, 3, 3)
            err = np.abs(m @ m.transpose(0, 2, 1) - np.eye(3)).max((1, 2))
            det = np.linalg.det(m)
            bad = (err > 1e-2) | (det < 0)
            if bad.any():
                raise ValueError(
                    f"{source}: rotation matrices that are not rotations at {frames(bad)} "
                    f"(determinant {float(det[bad][0]):.3g}, orthonormality error "
                    f"{float(err[bad][0]):.3g}): a reflection, a scaled matrix or columns "
                    "in another order (the 9 columns are the matrix row by row)")
        return doubts

    def to_training(self, actions: np.ndarray, *, source: str = "actions") -> np.ndarray:
        """``(T, source)`` recorded -> ``(T, training)`` float32 training representation.

        Raises:
            ValueError: columns that do not fit, or degenerate rotations (see
                :meth:`check`, which also warns; this only raises).
        """
        a = np.asarray(actions, dtype=np.float64)
        if not self.is_pose:
            return a.astype(np.float32)
        self._check_columns(a, source)
        self._rotation_problems(a, source)
        pos = a[:, :3] * self.position_scale
        w = _ROT_WIDTH[self.rotation]
        rot = a[:, 3:3 + w]
        out = [pos, matrix_to_rot6d(self._to_matrix(rot))]
        if self.gripper:
            out.append(a[:, 3 + w:4 + w])
        return np.concatenate(out, axis=1).astype(np.float32)

    def from_training(self, actions: np.ndarray | torch.Tensor) -> np.ndarray:
        """``(T, training)`` -> recorded layout (the rotation re-orthonormalised)."""
        a = torch.as_tensor(actions, dtype=torch.float64)
        if not self.is_pose:
            return a.numpy().astype(np.float32)
        mat = rot6d_to_matrix(a[:, 3:9]).numpy()
        out = [a[:, :3].numpy() / self.position_scale, self._from_matrix(mat)]
        if self.gripper:
            out.append(a[:, 9:10].numpy())
        return np.concatenate(out, axis=1).astype(np.float32)

    def _to_matrix(self, rot: np.ndarray) -> np.ndarray:
        from scipy.spatial.transform import Rotation

        r = self.rotation
        if r == "quat_xyzw":
            return Rotation.from_quat(rot).as_matrix()
        if r == "quat_wxyz":
            return Rotation.from_quat(rot[:, [1, 2, 3, 0]]).as_matrix()
        if r == "euler":
            return Rotation.from_euler(self.euler_order, rot, degrees=self.degrees).as_matrix()
        if r == "rotvec":
            return Rotation.from_rotvec(rot, degrees=self.degrees).as_matrix()
        if r == "matrix":
            return Rotation.from_matrix(rot.reshape(-1, 3, 3)).as_matrix()
        return rot6d_to_matrix(torch.as_tensor(rot)).numpy()

    def _from_matrix(self, mat: np.ndarray) -> np.ndarray:
        from scipy.spatial.transform import Rotation

        rot = Rotation.from_matrix(mat)
        r = self.rotation
        if r == "quat_xyzw":
            return rot.as_quat()
        if r == "quat_wxyz":
            return rot.as_quat()[:, [3, 0, 1, 2]]
        if r == "euler":
            return rot.as_euler(self.euler_order, degrees=self.degrees)
        if r == "rotvec":
            return rot.as_rotvec(degrees=self.degrees)
        if r == "matrix":
            return mat.reshape(-1, 9)
        return matrix_to_rot6d(mat)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> ActionLayout:
        return cls(**dict(d))


@dataclass(frozen=True)
class ActionStats:
    """Per-dimension statistics of training actions and the normalisation they define.

    Attributes:
        mean, std, low, high: ``(D,)`` lists over the training split.
        normalization: one of :data:`NORMALIZATIONS`.
        identity_dims: dimensions left as they are (the 6-D rotation columns).
    """

    mean: tuple[float, ...]
    std: tuple[float, ...]
    low: tuple[float, ...]
    high: tuple[float, ...]
    normalization: str = "zscore"
    identity_dims: tuple[int, ...] = ()

    @classmethod
    def fit(cls, actions: np.ndarray | torch.Tensor, *, normalization: str = "zscore",
            identity_dims: Sequence[int] = ()) -> ActionStats:
        """Statistics of ``(T, D)`` actions (raises on NaN/inf, naming the dimensions)."""
        if normalization not in NORMALIZATIONS:
            raise ValueError(f"unknown action normalisation {normalization!r}; expected one "
                             f"of {list(NORMALIZATIONS)}")
        a = torch.as_tensor(actions, dtype=torch.float64)
        bad = (~torch.isfinite(a)).any(0).nonzero().flatten().tolist()
        if bad:
            raise ValueError(f"actions hold NaN/inf in dimensions {bad}; clean the recording")
        as_t = lambda t: tuple(float(v) for v in t)  # noqa: E731
        return cls(as_t(a.mean(0)), as_t(a.std(0, unbiased=False)), as_t(a.amin(0)),
                   as_t(a.amax(0)), normalization, tuple(int(i) for i in identity_dims))

    @property
    def dim(self) -> int:
        return len(self.mean)

    def offset_scale(self) -> tuple[torch.Tensor, torch.Tensor]:
        """``(offset, scale)`` with ``normalised = (a - offset) / scale``; ``(D,)`` float32."""
        d = self.dim
        if self.normalization == "zscore":
            off, sc = torch.tensor(self.mean), torch.tensor(self.std)
        elif self.normalization == "minmax":
            lo, hi = torch.tensor(self.low), torch.tensor(self.high)
            off, sc = (hi + lo) / 2, (hi - lo) / 2
        else:
            off, sc = torch.zeros(d, dtype=torch.float64), torch.ones(d, dtype=torch.float64)
        sc = torch.where(sc < 1e-6, torch.ones_like(sc), sc)  # constant dims: shift only
        for i in self.identity_dims:
            off[i], sc[i] = 0.0, 1.0
        return off.float(), sc.float()

    def normalize(self, actions: torch.Tensor) -> torch.Tensor:
        off, sc = self.offset_scale()
        return (actions - off.to(actions)) / sc.to(actions)

    def denormalize(self, actions: torch.Tensor) -> torch.Tensor:
        off, sc = self.offset_scale()
        return actions * sc.to(actions) + off.to(actions)

    def to_dict(self) -> dict[str, Any]:
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> ActionStats:
        return cls(mean=tuple(d["mean"]), std=tuple(d["std"]), low=tuple(d["low"]),
                   high=tuple(d["high"]), normalization=str(d.get("normalization", "zscore")),
                   identity_dims=tuple(int(i) for i in d.get("identity_dims", ())))


class ActionNormalizer(nn.Module):
    """The stats as buffers (``offset``, ``scale``), so they live in the state dict; from
    :class:`ActionStats`, or the ``(offset, scale)`` of :func:`action_stats_from_state_dict`."""

    offset: torch.Tensor
    scale: torch.Tensor

    def __init__(self, stats: ActionStats | tuple[torch.Tensor, torch.Tensor]) -> None:
        super().__init__()
        if isinstance(stats, ActionStats):
            off, sc = stats.offset_scale()
        else:
            off, sc = (t.detach().clone() for t in stats)
        self.register_buffer("offset", off)
        self.register_buffer("scale", sc)

    def forward(self, normalised: torch.Tensor) -> torch.Tensor:
        """Normalised policy output -> physical units."""
        return normalised * self.scale + self.offset


def attach_action_stats(policy: nn.Module,
                        stats: ActionStats | tuple[torch.Tensor, torch.Tensor]) -> nn.Module:
    """Register ``stats`` on ``policy`` (as ``policy.action_normalizer``) so every checkpoint
    of it carries them; returns ``policy``. The policy still outputs normalised actions."""
    policy.add_module(STATS_BUFFER, ActionNormalizer(stats))
    return policy


def action_stats_from_state_dict(state: Mapping[str, torch.Tensor]
                                 ) -> tuple[torch.Tensor, torch.Tensor] | None:
    """``(offset, scale)`` stored by :func:`attach_action_stats` in a model state dict, or
    None (a policy trained on actions as recorded, e.g. MetaWorld)."""
    off, sc = state.get(f"{STATS_BUFFER}.offset"), state.get(f"{STATS_BUFFER}.scale")
    return None if off is None or sc is None else (off, sc)


def rotation_loss(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Mean squared chordal distance ``||R_pred - R_target||_F^2`` of 6-D rotations ``(B, 6)``.

    The prediction is projected to a rotation first (Gram-Schmidt), so the loss measures
    the rotation the policy will command, not the raw numbers; it equals
    ``8 sin^2(theta / 2)`` for a rotation error ``theta`` (smooth at 0, unlike the angle).
    """
    diff = rot6d_to_matrix(pred) - rot6d_to_matrix(target)
    return diff.square().sum((-2, -1)).mean()


def action_errors(pred: torch.Tensor, target: torch.Tensor, layout: ActionLayout
                  ) -> dict[str, float]:
    """Per-dimension errors in physical units, for ``(T, D)`` training-representation actions.

    Pose layouts: ``pos_mm`` (mean Euclidean), ``x_mm``/``y_mm``/``z_mm`` (mean absolute),
    ``rot_deg`` (mean geodesic angle), ``gripper`` (mean absolute, recorded units). Other
    layouts: mean absolute error ``a<i>`` per dimension.
    """
    pred, target = pred.double(), target.double()
    if not layout.is_pose:
        err = (pred - target).abs().mean(0)
        return {f"a{i}": float(e) for i, e in enumerate(err)}
    out = {"pos_mm": float((pred[:, :3] - target[:, :3]).norm(dim=-1).mean() * 1000)}
    for i, n in enumerate("xyz"):
        out[f"{n}_mm"] = float((pred[:, i] - target[:, i]).abs().mean() * 1000)
    rel = rot6d_to_matrix(pred[:, 3:9]).transpose(-1, -2) @ rot6d_to_matrix(target[:, 3:9])
    cos = ((rel.diagonal(dim1=-2, dim2=-1).sum(-1) - 1) / 2).clamp(-1, 1)
    out["rot_deg"] = float(torch.rad2deg(torch.arccos(cos)).mean())
    if layout.gripper:
        out["gripper"] = float((pred[:, 9] - target[:, 9]).abs().mean())
    return out
