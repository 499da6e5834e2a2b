"""Depth-sensor noise as a TorchRL transform on the depth map, before back-projection.

Per pixel, in this order: Gaussian noise with a standard deviation growing with distance,
``sigma + sigma_per_m2 * d**2`` (stereo depth error grows with the square of the range);
random holes; dropout at depth edges (pixels with a neighbour more than
``edge_threshold`` nearer or farther: stereo matching fails at silhouettes); quantisation
to ``quantization`` metres. A pixel without a reading gets depth 0, as RealSense streams
report it, and :func:`~lift3d_rl.cameras.backproject` drops it. Pixels farther
than :data:`MAX_RANGE` (the background at the far plane) are left alone.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import torch
from tensordict import TensorDictBase

from lift3d_rl import keys
from lift3d_rl.config import DepthNoiseConfig
from lift3d_rl.envs.perturb.seeding import episode_rng
from lift3d_rl.envs.transforms._base import ObservationStepTransform

__all__ = ["DEPTH_NOISE_PRESETS", "MAX_RANGE", "DepthNoise", "add_depth_noise",
           "resolve_noise"]

MAX_RANGE = 10.0  # metres; farther pixels are background and keep their depth

DEPTH_NOISE_PRESETS: dict[str, DepthNoiseConfig] = {
    # About an Intel RealSense D435 at 0.5-1.5 m: ~2-5 mm RMS error growing with z**2,
    # 1 mm depth units, missing readings at silhouettes and a few scattered holes.
    "realsense": DepthNoiseConfig(sigma=0.001, sigma_per_m2=0.002, edge_dropout=0.5,
                                  edge_threshold=0.02, holes=0.005, quantization=0.001),
}


def resolve_noise(cfg: DepthNoiseConfig) -> DepthNoiseConfig:
    """``cfg``, or the values of its preset.

    Raises:
        ValueError: unknown preset (lists the presets), or a negative / out-of-range value.
    """
    if cfg.preset is not None:
        if cfg.preset not in DEPTH_NOISE_PRESETS:
            raise ValueError(f"unknown depth-noise preset {cfg.preset!r}; expected one of "
                             f"{sorted(DEPTH_NOISE_PRESETS)} (eval.perturb.noise.preset)")
        cfg = DEPTH_NOISE_PRESETS[cfg.preset]
    for name in ("sigma", "sigma_per_m2", "quantization", "edge_threshold"):
        if getattr(cfg, name) < 0:
            raise ValueError(f"eval.perturb.noise.{name} must be >= 0; got {getattr(cfg, name)}")
    for name in ("edge_dropout", "holes"):
        if not 0 <= getattr(cfg, name) <= 1:
            raise ValueError(f"eval.perturb.noise.{name} is a probability in [0, 1]; got "
                             f"{getattr(cfg, name)}")
    return cfg


def noise_active(cfg: DepthNoiseConfig) -> bool:
    """Whether ``cfg`` changes any depth value."""
    cfg = resolve_noise(cfg)
    return any((cfg.sigma, cfg.sigma_per_m2, cfg.edge_dropout, cfg.holes, cfg.quantization))


def edge_mask(depth: np.ndarray, threshold: float) -> np.ndarray:
    """Pixels with a 4-neighbour whose depth differs by more than ``threshold``."""
    edge = np.zeros(depth.shape, dtype=bool)
    dy = np.abs(np.diff(depth, axis=0)) > threshold
    dx = np.abs(np.diff(depth, axis=1)) > threshold
    edge[1:] |= dy
    edge[:-1] |= dy
    edge[:, 1:] |= dx
    edge[:, :-1] |= dx
    return edge


def add_depth_noise(depth: np.ndarray, cfg: DepthNoiseConfig,
                    rng: np.random.Generator) -> np.ndarray:
    """A noisy copy of one ``(H, W)`` metric depth map (float32; 0 = no reading)."""
    cfg = resolve_noise(cfg)
    d = np.asarray(depth, dtype=np.float32)
    near = (d > 0) & (d < MAX_RANGE)
    out = d.copy()
    if cfg.sigma or cfg.sigma_per_m2:
        std = cfg.sigma + cfg.sigma_per_m2 * d.astype(np.float64) ** 2
        out = np.where(near, d + rng.standard_normal(d.shape) * std, d).astype(np.float32)
    drop = np.zeros(d.shape, dtype=bool)
    if cfg.holes:
        drop |= rng.random(d.shape) < cfg.holes
    if cfg.edge_dropout:
        drop |= edge_mask(d, cfg.edge_threshold) & (rng.random(d.shape) < cfg.edge_dropout)
    if cfg.quantization:
        out = np.where(near, np.round(out / cfg.quantization) * cfg.quantization,
                       out).astype(np.float32)
    out[drop & near] = 0.0
    out[near & (out < 0)] = 0.0
    return out


class DepthNoise(ObservationStepTransform):
    """Sensor noise on ``depth`` (see the module docstring), seeded per episode.

    The generator is re-seeded at every reset from ``(seed, the episode's layout seed)``
    (:func:`~lift3d_rl.envs.perturb.seeding.episode_rng`), so an episode replays the same
    noise whatever worker plays it; it runs on env steps and on direct calls (then from
    the running generator).

    Args:
        cfg: noise parameters (or a preset).
        seed: the perturbation seed.
        depth_key: the depth map ``(..., H, W)``.
        stream: names this transform's random stream (each camera of a rig draws its own).

    Examples:
        >>> t = DepthNoise(DepthNoiseConfig(quantization=0.01))
        >>> t(TensorDict({"depth": torch.full((2, 2), 0.123)}))["depth"]
        tensor([[0.1200, 0.1200],
                [0.1200, 0.1200]])
    """

    def __init__(self, cfg: DepthNoiseConfig, seed: int = 0, *,
                 depth_key: str = keys.DEPTH, stream: str = "noise") -> None:
        super().__init__(in_keys=[depth_key], out_keys=[depth_key])
        self.cfg = resolve_noise(cfg)
        self.seed = int(seed)
        self.depth_key = depth_key
        self.stream = stream
        self.rng = np.random.default_rng([self.seed, 1])

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase):
        self.rng = episode_rng(self, self.seed, self.stream)
        return super()._reset(tensordict, tensordict_reset)

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        depth = self._input(next_tensordict, self.depth_key)
        if depth is None:
            return next_tensordict
        flat = depth.detach().cpu().numpy().reshape(-1, *depth.shape[-2:])
        noisy = np.stack([add_depth_noise(d, self.cfg, self.rng) for d in flat])
        next_tensordict.set(self.depth_key, torch.from_numpy(noisy.reshape(depth.shape)).to(
            depth.device))
        return next_tensordict

    def __repr__(self) -> str:
        return f"{type(self).__name__}({dataclasses.asdict(self.cfg)}, seed={self.seed})"


