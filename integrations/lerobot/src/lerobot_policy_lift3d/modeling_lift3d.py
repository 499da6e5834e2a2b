"""LeRobot policies over lift3d_rl's own models (``lift3d_rl.models.policy.make_policy``).

:class:`Lift3DPolicy` (``lift3d``) and :class:`Lift3DPointNetPolicy` (``lift3d_pointnet``)
wrap the feedforward chain encoder -> head; :class:`Lift3DDP3Policy` (``lift3d_dp3``) the
DP3 diffusion policy. The model lives under ``self.model`` (its state-dict keys are ours
with a ``model.`` prefix, which is all the converter changes). Inputs: the preprocessor's
``observation.pointcloud`` (metres) and the normalised ``observation.state``; the action
is LeRobot-normalised (its postprocessor unnormalises it).

Loading is strict: a ``model.safetensors`` that misses or adds a key raises (LeRobot's
default, ``strict=False``, only logs them), and the backbone is never fetched from the hub
on load (``encoder.pretrained`` is turned off: the checkpoint holds every weight).
"""

from __future__ import annotations

import dataclasses
from collections import deque
from typing import Any

import torch
import torch.nn.functional as F
from lerobot.policies.pretrained import PreTrainedPolicy
from safetensors.torch import load_file
from tensordict import TensorDict
from torch import Tensor

from lerobot_policy_lift3d._lift3d import EnvConfig, keys, make_policy
from lerobot_policy_lift3d.configuration_lift3d import (
    CLOUD_KEY,
    STATE_KEY,
    Lift3DConfig,
    Lift3DDP3Config,
    Lift3DPointNetConfig,
    _PointCloudPolicyConfig,
)

__all__ = ["Lift3DDP3Policy", "Lift3DPointNetPolicy", "Lift3DPolicy", "StrictLoadError",
           "build_model"]


class StrictLoadError(RuntimeError):
    """``model.safetensors`` does not fit the policy its ``config.json`` describes."""


def env_config(config: _PointCloudPolicyConfig) -> Any:
    """The lift3d_rl env config the encoders read: points and workspace box, no simulator."""
    state = config.input_features.get(STATE_KEY) if config.input_features else None
    state_dim = int(state.shape[0]) if state is not None else 0
    box_lo, box_hi = config.workspace_box or ([-1.0, -1.0, -1.0], [1.0, 1.0, 1.0])
    return EnvConfig(suite="metaworld", task="lerobot", camera="lerobot",
                     num_points=config.num_points, crop_low=list(box_lo), crop_high=list(box_hi),
                     max_episode_steps=1, robot_state_indices=list(range(state_dim)))


def build_model(config: _PointCloudPolicyConfig) -> torch.nn.Module:
    """Our policy for ``config``'s features (sizes from the input and output features)."""
    action = config.output_features["action"]
    state = (config.input_features or {}).get(STATE_KEY)
    return make_policy(config.lift3d_policy_config(), env_config(config),
                       action_dim=int(action.shape[0]),
                       state_dim=int(state.shape[0]) if state is not None else 0)


class _PointCloudPolicy(PreTrainedPolicy):
    config_class = _PointCloudPolicyConfig
    name = "lift3d_base"

    def __init__(self, config: _PointCloudPolicyConfig, dataset_stats: Any = None,
                 dataset_meta: Any = None, **kwargs: Any) -> None:
        super().__init__(config)
        if dataset_meta is not None:
            config.calibration_or_dataset(getattr(dataset_meta, "root", None))
        config.validate_features()
        self.config: _PointCloudPolicyConfig = config
        self.model = build_model(config)
        self.reset()

    # -- loading --------------------------------------------------------------------------
    @classmethod
    def from_pretrained(cls, pretrained_name_or_path: Any, *, config: Any = None,
                        strict: bool = True, **kwargs: Any) -> Any:
        """LeRobot's ``from_pretrained``, always strict, without any backbone download."""
        if config is None:
            from lerobot.configs.policies import PreTrainedConfig

            hub = {k: kwargs[k] for k in ("force_download", "resume_download", "proxies",
                                          "token", "cache_dir", "local_files_only", "revision")
                   if k in kwargs}
            config = PreTrainedConfig.from_pretrained(pretrained_name_or_path, **hub)
        if config.encoder.pretrained or config.encoder.checkpoint:  # weights come from the file
            config.encoder = dataclasses.replace(config.encoder, pretrained=False, checkpoint=None)
        return super().from_pretrained(pretrained_name_or_path, config=config, strict=True,
                                       **kwargs)

    @classmethod
    def _load_as_safetensor(cls, model: Any, model_file: str, map_location: str,
                            strict: bool) -> Any:
        state = load_file(model_file, device="cpu")
        own = model.state_dict()
        missing = sorted(set(own) - set(state))
        unexpected = sorted(set(state) - set(own))
        shapes = sorted(k for k in set(own) & set(state) if own[k].shape != state[k].shape)
        if missing or unexpected or shapes:
            def few(names: list[str]) -> str:
                return f"{names[:6]}{' ...' if len(names) > 6 else ''} ({len(names)})"
            raise StrictLoadError(
                f"{model_file} does not fit this {cls.name} policy (config.json beside it): "
                + "; ".join(p for p in (
                    f"missing {few(missing)}" if missing else "",
                    f"unexpected {few(unexpected)}" if unexpected else "",
                    f"other shapes {few(shapes)}" if shapes else "") if p)
                + ". A partial load is refused: re-export the checkpoint with this plugin "
                "(lerobot_policy_lift3d.convert), or pass the config it was saved with")
        model.load_state_dict(state, strict=True)
        return model.to(map_location) if map_location else model

    # -- LeRobot's policy API -----------------------------------------------------------
    def get_optim_params(self) -> Any:
        return [p for p in self.parameters() if p.requires_grad]

    def _td(self, batch: dict[str, Tensor]) -> TensorDict:
        if CLOUD_KEY not in batch:
            raise KeyError(f"the batch has no {CLOUD_KEY!r}: run the policy's preprocessor "
                           "(its depth -> cloud step) first; batch keys: "
                           f"{sorted(batch)}")
        cloud = batch[CLOUD_KEY].float()
        if cloud.shape[-2] != self.config.num_points:  # a simulator's ready clouds
            raise ValueError(
                f"{CLOUD_KEY} has {cloud.shape[-2]} points; this policy was trained on "
                f"{self.config.num_points} (for --env.type=lift3d_metaworld pass "
                f"--env.num_points={self.config.num_points} and the run's other env.* values)")
        td = TensorDict({keys.POINT_CLOUD: cloud}, batch_size=cloud.shape[:1])
        if self.config.use_robot_state:
            td.set(keys.ROBOT_STATE, batch[STATE_KEY].float())
        return td


class Lift3DPolicy(_PointCloudPolicy):
    """Lift3D (and any feedforward encoder -> head of lift3d_rl) in LeRobot."""

    config_class = Lift3DConfig
    name = "lift3d"

    def reset(self) -> None:
        self._queue: deque[Tensor] = deque(maxlen=self.config.n_action_steps)

    def _predict(self, batch: dict[str, Tensor]) -> Tensor:
        return self.model(self._td(batch)).get(keys.ACTION)  # (B, A)

    def forward(self, batch: dict[str, Tensor], reduction: str = "mean"
                ) -> tuple[Tensor, dict[str, Any]]:
        """MSE on the normalised action; padded targets (``action_is_pad``) are masked."""
        pred = self._predict(batch)
        target = batch["action"].float()
        pad = batch.get("action_is_pad")
        if target.dim() == 3:  # (B, T, A) with action_delta_indices: the current step's
            target = target[:, 0]
            pad = None if pad is None else pad[:, 0]
        per_sample = F.mse_loss(pred, target, reduction="none").mean(-1)
        keep = (torch.ones_like(per_sample, dtype=torch.bool) if pad is None else ~pad.bool())
        per_sample = per_sample * keep
        if reduction == "none":
            return per_sample, {"l2": float(per_sample.mean().detach())}
        loss = per_sample.sum() / keep.sum().clamp_min(1)
        return loss, {"l2": float(loss.detach())}

    @torch.no_grad()
    def predict_action_chunk(self, batch: dict[str, Tensor], **kwargs: Any) -> Tensor:
        return self._predict(batch).unsqueeze(1)  # (B, 1, A)

    @torch.no_grad()
    def select_action(self, batch: dict[str, Tensor], **kwargs: Any) -> Tensor:
        self.eval()
        return self._predict(batch)


class Lift3DPointNetPolicy(Lift3DPolicy):
    """The PointNet baseline (same model code, ``encoder.name=pointnet``)."""

    config_class = Lift3DPointNetConfig
    name = "lift3d_pointnet"


class Lift3DDP3Policy(_PointCloudPolicy):
    """DP3: our :class:`~lift3d_rl.models.diffusion.DiffusionPolicy` (encoder, state MLP,
    U-Net, EMA) with LeRobot's observation history and action chunks."""

    config_class = Lift3DDP3Config
    name = "lift3d_dp3"

    @property
    def diffusion(self) -> Any:
        return self.model.diffusion

    def reset(self) -> None:
        n = self.config.n_obs_steps
        self._obs: deque[dict[str, Tensor]] = deque(maxlen=n)
        self._actions: deque[Tensor] = deque(maxlen=self.config.n_action_steps)

    def _history(self, batch: dict[str, Tensor]) -> tuple[Tensor, Tensor | None]:
        cloud = batch[CLOUD_KEY].float()
        state = batch[STATE_KEY].float() if self.config.use_robot_state else None
        return cloud, state

    def forward(self, batch: dict[str, Tensor], reduction: str = "mean"
                ) -> tuple[Tensor, dict[str, Any]]:
        """DP3's denoising loss (``DiffusionPolicy.loss``) with padded steps masked."""
        d = self.diffusion
        points, state = self._history(batch)
        target = d.action_norm.normalize(batch["action"].float())  # identity: LeRobot's MIN_MAX
        cond = d.condition(d.nets, points, state)
        noise = torch.randn_like(target)
        t = torch.randint(0, d.cfg.train_timesteps, (target.shape[0],), device=target.device)
        pred = d.nets["unet"](d.scheduler.add_noise(target, noise, t), t, cond)
        goal = target if d.cfg.prediction_type == "sample" else noise
        err = F.mse_loss(pred, goal, reduction="none")  # (B, H, A)
        pad = batch.get("action_is_pad")
        keep = (torch.ones(err.shape[:2], dtype=torch.bool, device=err.device) if pad is None
                else ~pad.bool())
        err = err * keep.unsqueeze(-1)
        per_sample = err.sum((1, 2)) / (keep.sum(1).clamp_min(1) * err.shape[-1])
        if reduction == "none":
            return per_sample, {"l2": float(per_sample.mean().detach())}
        loss = err.sum() / (keep.sum().clamp_min(1) * err.shape[-1])
        return loss, {"l2": float(loss.detach())}

    def update(self) -> None:
        """Called by lerobot-train after each optimizer step: the EMA of the weights."""
        self.diffusion.after_optimizer_step()

    @torch.no_grad()
    def predict_action_chunk(self, batch: dict[str, Tensor], **kwargs: Any) -> Tensor:
        """``(B, T_o, N, 3)`` (+ state history) -> the ``(B, action_steps, A)`` to execute."""
        points, state = self._history(batch)
        return self.diffusion(points, state)

    @torch.no_grad()
    def select_action(self, batch: dict[str, Tensor], **kwargs: Any) -> Tensor:
        """One observation per call; the history is kept here (the first one repeated at
        an episode start, as our ObservationHistory transform does)."""
        self.eval()
        obs = {k: batch[k] for k in (CLOUD_KEY, STATE_KEY) if k in batch}
        if not self._obs:
            for _ in range(self.config.n_obs_steps):
                self._obs.append(obs)
        else:
            self._obs.append(obs)
        if not self._actions:
            stacked = {k: torch.stack([o[k] for o in self._obs], 1) for k in obs}
            chunk = self.predict_action_chunk(stacked)  # (B, T_a, A)
            self._actions.extend(chunk.transpose(0, 1))
        return self._actions.popleft()

