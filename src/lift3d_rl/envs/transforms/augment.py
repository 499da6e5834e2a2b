"""Point-cloud augmentation of sampled training batches, as TorchRL transforms.

Each transform works on a batch TensorDict (a replay-buffer sample: ``rb.append_transform``,
or the batches of :class:`~lift3d_rl.training.bc.BCObjective` with ``augment.*`` set), keeps
every shape, and draws from its own ``torch.Generator`` (:meth:`AugmentTransform.reseed`:
the same seed gives the same augmentation). The first dimension of the batch is the
sample dimension: one draw per sample, shared by its other leading dimensions (an
observation history, an action chunk).

* :class:`RandomFPS` -- re-pick ``k`` points by farthest point sampling from a random
  start, and fill the cloud back up by repeating them (as the env pads short clouds);
* :class:`PointJitter` -- clipped Gaussian noise per point;
* :class:`PointDropout` -- a random fraction of points replaced by copies of the others;
* :class:`RandomRigid` -- a small rotation about the world ``z`` axis, translation and
  scaling about a centre. It moves the frame, so the world-frame entries of the robot
  state (MetaWorld's end-effector xyz) move with the cloud, and the world-frame action
  deltas (MetaWorld's xyz action) are rotated and scaled the same way: the demonstrated
  motion stays the same motion in the moved scene.
"""

from __future__ import annotations

import abc
import math
from collections.abc import Sequence
from typing import Any

import torch
from tensordict import TensorDictBase
from torchrl.envs.transforms import Compose, Transform

from lift3d_rl import geometry, keys

__all__ = [
    "AugmentTransform",
    "Augmentation",
    "PointDropout",
    "PointJitter",
    "RandomFPS",
    "RandomRigid",
    "make_augmentation",
]


class AugmentTransform(Transform, abc.ABC):
    """Base: a seeded generator and the point-cloud key; subclasses implement ``augment``."""

    def __init__(self, *, cloud_key: Any = keys.POINT_CLOUD, seed: int = 0,
                 extra_keys: Sequence[Any] = ()) -> None:
        super().__init__(in_keys=[cloud_key, *extra_keys], out_keys=[cloud_key, *extra_keys])
        self.cloud_key = cloud_key
        self.generator = torch.Generator().manual_seed(int(seed))

    def reseed(self, seed: int) -> None:
        """Restart the generator at ``seed``."""
        self.generator.manual_seed(int(seed) % 2**63)

    def _rand(self, *shape: int) -> torch.Tensor:
        return torch.rand(shape, generator=self.generator)

    def _randn(self, *shape: int) -> torch.Tensor:
        return torch.randn(shape, generator=self.generator)

    def _cloud(self, td: TensorDictBase) -> torch.Tensor:
        cloud = td.get(self.cloud_key, None)
        if cloud is None:
            raise KeyError(f"{type(self).__name__}: {self.cloud_key!r} not in the batch")
        if cloud.dim() < 3 or cloud.shape[-1] != 3:
            raise ValueError(f"{type(self).__name__} needs a batched cloud (B, ..., N, 3); got "
                             f"{tuple(cloud.shape)}")
        return cloud

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        return self.augment(tensordict)

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        return self.augment(next_tensordict)

    @abc.abstractmethod
    def augment(self, td: TensorDictBase) -> TensorDictBase:
        """Transform the batch ``td`` in place (its cloud, and the keys that move with it)."""


def _per_sample(values: torch.Tensor, lead: int, like: torch.Tensor) -> torch.Tensor:
    """``values`` ``(B, *rest)`` as ``(B, 1, ..., 1, *rest)`` with ``lead`` leading
    dimensions in all (to broadcast over a sample's history / chunk / points)."""
    b = values.shape[0]
    return values.reshape(b, *([1] * (lead - 1)), *values.shape[1:]).to(like.device, like.dtype)


class PointJitter(AugmentTransform):
    """Add ``N(0, std^2)`` noise, clipped to ``[-clip, clip]``, to every coordinate.

    Examples:
        >>> t = PointJitter(0.01, seed=0)
        >>> t(TensorDict({"point_cloud": torch.zeros(2, 5, 3)}, [2]))["point_cloud"].shape
        torch.Size([2, 5, 3])
    """

    def __init__(self, std: float, clip: float = 0.02, **kwargs: Any) -> None:
        if std < 0 or clip <= 0:
            raise ValueError(f"jitter needs std >= 0 and clip > 0; got {std}, {clip}")
        super().__init__(**kwargs)
        self.std, self.clip = float(std), float(clip)

    def augment(self, td: TensorDictBase) -> TensorDictBase:
        cloud = self._cloud(td)
        noise = (self._randn(*cloud.shape) * self.std).clamp(-self.clip, self.clip)
        td.set(self.cloud_key, cloud + noise.to(cloud.device, cloud.dtype))
        return td


def _fill(idx: torch.Tensor, n: int) -> torch.Tensor:
    """Index rows ``(B, k)`` cycled up to ``(B, n)``."""
    k = idx.shape[-1]
    return idx[..., torch.arange(n, device=idx.device) % k]


class PointDropout(AugmentTransform):
    """Replace a random ``fraction`` of each cloud's points by copies of its other points
    (the shape stays ``(..., N, 3)``; no zeros, as the env never pads with zeros)."""

    def __init__(self, fraction: float, **kwargs: Any) -> None:
        if not 0 <= fraction < 1:
            raise ValueError(f"dropout fraction must be in [0, 1); got {fraction}")
        super().__init__(**kwargs)
        self.fraction = float(fraction)

    def augment(self, td: TensorDictBase) -> TensorDictBase:
        cloud = self._cloud(td)
        flat = cloud.reshape(-1, *cloud.shape[-2:])
        n = flat.shape[1]
        keep = max(1, n - int(round(self.fraction * n)))
        order = torch.argsort(self._rand(flat.shape[0], n), dim=-1)[:, :keep]
        fill = order[:, torch.randint(keep, (n - keep,), generator=self.generator)]
        idx = torch.cat([order, fill], dim=-1).to(flat.device)
        td.set(self.cloud_key, geometry.gather(flat, idx).reshape(cloud.shape))
        return td


class RandomFPS(AugmentTransform):
    """Farthest point sampling of ``num_points`` points from a random start (a random
    permutation, then FPS), then cycled back up to the cloud's size."""

    def __init__(self, num_points: int, **kwargs: Any) -> None:
        if num_points < 1:
            raise ValueError(f"random_fps needs num_points >= 1; got {num_points}")
        super().__init__(**kwargs)
        self.num_points = int(num_points)

    def augment(self, td: TensorDictBase) -> TensorDictBase:
        cloud = self._cloud(td)
        flat = cloud.reshape(-1, *cloud.shape[-2:])
        n = flat.shape[1]
        if self.num_points > n:
            raise ValueError(f"random_fps={self.num_points} is more than the {n} points per "
                             "cloud; use at most env.num_points")
        perm = torch.argsort(self._rand(flat.shape[0], n), dim=-1).to(flat.device)
        shuffled = geometry.gather(flat, perm)
        picked = geometry.farthest_point_sample(shuffled.detach(), self.num_points, start=0,
                                                backend="auto")
        td.set(self.cloud_key, geometry.gather(shuffled, _fill(picked, n)).reshape(cloud.shape))
        return td


class RandomRigid(AugmentTransform):
    """A random rotation about the vertical axis through ``centre``, a translation and a
    scaling about ``centre``, applied to the cloud and to the state/action entries that
    live in the same frame.

    ``p' = s R (p - c) + c + t`` for the cloud and the state positions; ``a' = s R a``
    for action deltas (three consecutive entries each).

    Args:
        rotate: degrees; the angle is uniform in ``[-rotate, rotate]``.
        translate: metres; each axis uniform in ``[-translate, translate]``.
        scale: the factor is uniform in ``[1 - scale, 1 + scale]``.
        centre: ``(3,)`` rotation / scaling centre (the workspace-box centre).
        state_positions: start indices of world-frame xyz triples in ``robot_state``.
        action_deltas: start indices of world-frame xyz delta triples in ``action``.
        state_key: robot-state key (skipped when the batch has none).
        action_key: action key (skipped when absent).
    """

    def __init__(self, rotate: float = 0.0, translate: float = 0.0, scale: float = 0.0, *,
                 centre: Sequence[float] = (0.0, 0.0, 0.0),
                 state_positions: Sequence[int] = (), action_deltas: Sequence[int] = (),
                 state_key: Any = keys.ROBOT_STATE, action_key: Any = keys.ACTION,
                 **kwargs: Any) -> None:
        if rotate < 0 or translate < 0 or not 0 <= scale < 1:
            raise ValueError(f"rigid augmentation needs rotate >= 0, translate >= 0, "
                             f"0 <= scale < 1; got {rotate}, {translate}, {scale}")
        super().__init__(extra_keys=[state_key, action_key], **kwargs)
        self.rotate, self.translate, self.scale = float(rotate), float(translate), float(scale)
        self.centre = torch.as_tensor(centre, dtype=torch.float32)
        self.state_positions, self.action_deltas = list(state_positions), list(action_deltas)
        self.state_key, self.action_key = state_key, action_key

    def draw(self, batch: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """``(R (B, 3, 3), t (B, 3), s (B,))`` for ``batch`` samples."""
        angle = (self._rand(batch) * 2 - 1) * math.radians(self.rotate)
        c, s_ = torch.cos(angle), torch.sin(angle)
        rot = torch.zeros(batch, 3, 3)
        rot[:, 0, 0], rot[:, 0, 1], rot[:, 1, 0], rot[:, 1, 1] = c, -s_, s_, c
        rot[:, 2, 2] = 1.0
        shift = (self._rand(batch, 3) * 2 - 1) * self.translate
        scale = 1.0 + (self._rand(batch) * 2 - 1) * self.scale
        return rot, shift, scale

    def _move(self, x: torch.Tensor, rot, shift, scale, *, point: bool) -> torch.Tensor:
        """``x`` ``(B, ..., 3)`` moved by each sample's transform."""
        lead = x.dim() - 1
        r = _per_sample(rot, lead, x)  # (B, 1.., 3, 3)
        s = _per_sample(scale, lead, x)[..., None]  # (B, 1.., 1)
        if not point:
            return s * (r @ x.unsqueeze(-1)).squeeze(-1)
        centre = self.centre.to(x.device, x.dtype)
        out = s * (r @ (x - centre).unsqueeze(-1)).squeeze(-1) + centre
        return out + _per_sample(shift, lead, x)

    def augment(self, td: TensorDictBase) -> TensorDictBase:
        cloud = self._cloud(td)
        rot, shift, scale = self.draw(cloud.shape[0])
        td.set(self.cloud_key, self._move(cloud, rot, shift, scale, point=True))
        for key, starts, point in ((self.state_key, self.state_positions, True),
                                   (self.action_key, self.action_deltas, False)):
            value = td.get(key, None)
            if value is None or not starts:
                continue
            value = value.clone()
            for i in starts:
                value[..., i : i + 3] = self._move(value[..., i : i + 3], rot, shift, scale,
                                                   point=point)
            td.set(key, value)
        return td


class Augmentation(Compose):
    """The enabled augmentations in order; :meth:`at_step` reseeds them for one batch."""

    def __init__(self, *transforms: AugmentTransform, seed: int = 0) -> None:
        super().__init__(*transforms)
        self.seed = int(seed)

    def at_step(self, batch: TensorDictBase, step: int) -> TensorDictBase:
        """Augment ``batch``, the ``step``-th training batch (same step -> same draws, so a
        resumed run augments exactly as the uninterrupted one)."""
        for i, t in enumerate(self.transforms):
            t.reseed(hash((self.seed, step, i)))
        return self(batch)


def make_augmentation(cfg: Any, *, centre: Sequence[float] = (0.0, 0.0, 0.0),
                      state_positions: Sequence[int] | None = (),
                      action_deltas: Sequence[int] | None = (), seed: int = 0,
                      cloud_key: Any = keys.POINT_CLOUD) -> Augmentation | None:
    """The :class:`Augmentation` of an :class:`~lift3d_rl.config.AugmentConfig`, or None
    when every option is off. Order: random FPS, dropout, jitter, rigid.

    Args:
        state_positions: see :class:`RandomRigid`; None: the suite's state and action
            cannot follow a moved frame (then rigid options are refused).
        action_deltas: see :class:`RandomRigid`; None as for ``state_positions``.

    Raises:
        ValueError: a rigid option without frame entries, or a bad value (named).
    """
    parts: list[AugmentTransform] = []
    common = {"cloud_key": cloud_key, "seed": seed}
    if cfg.random_fps:
        parts.append(RandomFPS(cfg.random_fps, **common))
    if cfg.dropout:
        parts.append(PointDropout(cfg.dropout, **common))
    if cfg.jitter:
        parts.append(PointJitter(cfg.jitter, cfg.jitter_clip, **common))
    if cfg.rotate or cfg.translate or cfg.scale:
        if state_positions is None or action_deltas is None:
            raise ValueError("augment.rotate/translate/scale move the frame, but this suite's "
                             "robot state and actions are not world-frame positions/deltas "
                             "(joint space); use augment.jitter, dropout or random_fps")
        parts.append(RandomRigid(cfg.rotate, cfg.translate, cfg.scale, centre=centre,
                                 state_positions=state_positions, action_deltas=action_deltas,
                                 **common))
    return Augmentation(*parts, seed=seed) if parts else None
