"""3D Diffusion Policy (DP3, Ze et al., RSS 2024) as a TorchRL policy over action chunks.

Source layout and settings (DP3's ``policy/dp3.py`` with ``config/dp3.yaml``):

* observation encoder: a point encoder (DP3's ``dp3_encoder``: LayerNorm MLP, max-pool,
  projection to 64) and the robot state through its own MLP (``state_mlp`` 64-64), both on
  each of the last ``obs_steps`` (2) steps, concatenated into one global condition;
* a 1-D conditional U-Net (:class:`~lift3d_rl.models.unet1d.ConditionalUnet1D`, FiLM)
  that denoises a ``horizon``-step (16) action sequence normalised to [-1, 1] with the
  training data's per-dimension limits (robot states too);
* noise schedules from ``diffusers``: DDIM, 100 training steps, ``squaredcos_cap_v2``
  betas, clipped samples, the clean sequence as the training target; 10 inference steps;
* actions ``obs_steps - 1 .. obs_steps - 2 + action_steps`` of a prediction (8: the
  current step's and the next 7) are executed before the next prediction;
* an exponential moving average of the weights (DP3's ``EMAModel``: decay
  ``1 - step ** -0.75``, at most 0.9999) is what evaluation runs.

The TorchRL side: :class:`ActionChunkPolicy` is TorchRL's ``MultiStepActorWrapper`` around
the sampler (one prediction per ``action_steps`` env steps, a new one at every episode
start); the env gets :class:`~lift3d_rl.envs.transforms.ObservationHistory` and an
``InitTracker`` from :meth:`ActionChunkPolicy.env_transforms`, so the same collector
evaluation runs it. For training, :meth:`ActionChunkPolicy.training_samples` turns
demonstration episodes into (history, action sequence) windows and
:meth:`ActionChunkPolicy.make_loss` gives the diffusion loss as a TensorDict module.
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from typing import Any, Generic, Protocol, TypeVar, runtime_checkable

import torch
import torch.nn.functional as F
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictModuleBase
from torch import nn
from torchrl.modules.tensordict_module.actors import MultiStepActorWrapper

from lift3d_rl import keys
from lift3d_rl.config import DiffusionConfig
from lift3d_rl.data.sequences import sequence_samples
from lift3d_rl.envs.transforms.history import ObservationHistory
from lift3d_rl.models.unet1d import ConditionalUnet1D

SCHEDULERS = ("ddim", "ddpm")
PREDICTION_TYPES = ("sample", "epsilon")
LOSS_KEY = "loss_bc"  # DP3 calls its denoising loss "bc_loss" too


def make_noise_scheduler(cfg: DiffusionConfig) -> Any:
    """The ``diffusers`` scheduler of ``cfg`` (DDIM: DP3's; DDPM: Diffusion Policy's)."""
    if cfg.scheduler not in SCHEDULERS:
        raise ValueError(f"unknown policy.diffusion.scheduler {cfg.scheduler!r}; "
                         f"expected one of {SCHEDULERS}")
    if cfg.prediction_type not in PREDICTION_TYPES:
        raise ValueError(f"unknown policy.diffusion.prediction_type {cfg.prediction_type!r}; "
                         f"expected one of {PREDICTION_TYPES}")
    try:
        from diffusers import DDIMScheduler, DDPMScheduler
    except ImportError as err:
        raise ImportError("the diffusion policy needs diffusers: pip install diffusers") from err
    common = dict(num_train_timesteps=cfg.train_timesteps, beta_start=cfg.beta_start,
                  beta_end=cfg.beta_end, beta_schedule=cfg.beta_schedule,
                  clip_sample=cfg.clip_sample, prediction_type=cfg.prediction_type)
    if cfg.scheduler == "ddim":
        return DDIMScheduler(**common, set_alpha_to_one=True, steps_offset=0)
    return DDPMScheduler(**common, variance_type="fixed_small")


class LimitsNormalizer(nn.Module):
    """Per-dimension affine map of the fitted data's ``[min, max]`` to ``[-1, 1]``.

    DP3's ``LinearNormalizer(mode="limits")``: a dimension whose range is below
    ``range_eps`` is only shifted (its value maps to 0). Until :meth:`fit` runs the map is
    the identity. The statistics are buffers, so they live in the checkpoint.

    Args:
        dim: number of dimensions (the last axis).
        range_eps: smallest range that is scaled.
    """

    scale: torch.Tensor  # buffers
    offset: torch.Tensor

    def __init__(self, dim: int, range_eps: float = 1e-4) -> None:
        super().__init__()
        self.range_eps = range_eps
        self.register_buffer("scale", torch.ones(dim))
        self.register_buffer("offset", torch.zeros(dim))

    @torch.no_grad()
    def fit(self, data: torch.Tensor) -> LimitsNormalizer:
        """Fit to ``(..., dim)`` samples; returns ``self``."""
        if data.shape[-1] != self.scale.numel() or data.numel() == 0:
            raise ValueError(f"need non-empty (..., {self.scale.numel()}) data to fit; got "
                             f"{tuple(data.shape)}")
        flat = data.reshape(-1, data.shape[-1]).float()
        low, high = flat.amin(0), flat.amax(0)
        span = high - low
        flat_dim = span < self.range_eps
        scale = torch.where(flat_dim, torch.ones_like(span), 2.0 / span.clamp_min(self.range_eps))
        offset = torch.where(flat_dim, -low, -1.0 - scale * low)
        self.scale.copy_(scale)
        self.offset.copy_(offset)
        return self

    def normalize(self, x: torch.Tensor) -> torch.Tensor:
        """``(..., dim)`` data -> normalised."""
        return x * self.scale + self.offset

    def unnormalize(self, y: torch.Tensor) -> torch.Tensor:
        """Inverse of :meth:`normalize`."""
        return (y - self.offset) / self.scale


def mlp(in_dim: int, widths: Sequence[int]) -> nn.Sequential:
    """``Linear -> ReLU -> ... -> Linear`` (no activation after the last layer)."""
    layers: list[nn.Module] = []
    for i, width in enumerate(widths):
        layers.append(nn.Linear(in_dim, width))
        if i < len(widths) - 1:
            layers.append(nn.ReLU())
        in_dim = width
    return nn.Sequential(*layers)


_M = TypeVar("_M", bound=nn.Module)


def _as_buffers(module: _M) -> _M:
    """Turn every parameter of ``module`` into a (persistent) buffer of the same name."""
    for sub in module.modules():
        for name, p in list(sub.named_parameters(recurse=False)):
            delattr(sub, name)
            sub.register_buffer(name, p.detach().clone())
    return module


class EMA(nn.Module, Generic[_M]):
    """Exponential moving average of a module's weights (DP3's ``EMAModel``).

    ``averaged`` is a copy of the module whose weights are buffers (it trains nothing and
    adds nothing to parameter counts); :meth:`update` folds the module's current weights
    in with decay ``min(1 - k ** -power, max_decay)`` at the ``k``-th update, counting from
    0, and 0 for the first two (DP3's schedule with ``update_after_step=0``,
    ``inv_gamma=1``), so it starts as a copy. BatchNorm parameters and all buffers are
    copied, as in DP3.

    Args:
        module: the module to average.
        power: decay exponent (0.75).
        max_decay: upper bound of the decay (0.9999).
    """

    updates: torch.Tensor  # buffer: the number of updates so far

    def __init__(self, module: _M, power: float = 0.75, max_decay: float = 0.9999) -> None:
        super().__init__()
        self.power, self.max_decay = power, max_decay
        self.averaged = _as_buffers(copy.deepcopy(module))
        self.register_buffer("updates", torch.zeros((), dtype=torch.int64))

    def decay(self) -> float:
        """The decay of the next :meth:`update`."""
        k = int(self.updates)
        return 0.0 if k <= 1 else min(1.0 - k ** -self.power, self.max_decay)

    @torch.no_grad()
    def update(self, module: nn.Module) -> None:
        """Fold ``module``'s current weights into the average."""
        d = self.decay()
        avg = dict(self.averaged.named_buffers())
        for mod_name, sub in module.named_modules():
            prefix = f"{mod_name}." if mod_name else ""
            copy_params = isinstance(sub, nn.modules.batchnorm._BatchNorm)
            for name, p in sub.named_parameters(recurse=False):
                target = avg[prefix + name]
                if copy_params or not p.requires_grad:
                    target.copy_(p)
                else:
                    target.mul_(d).add_(p.detach(), alpha=1.0 - d)
            for name, b in sub.named_buffers(recurse=False):
                avg[prefix + name].copy_(b)
        self.updates += 1


# The observation history holds xyz clouds and robot states only, not point colours.
COLOR_HISTORY_PROBLEM = ("policy.encoder.use_color=true is not supported with "
                         "policy.name=diffusion (its observation history carries xyz clouds "
                         "only); set policy.encoder.use_color=false or use policy.name="
                         "feedforward")


@runtime_checkable
class _HasEmbedDim(Protocol):
    """What the diffusion policy reads off its encoder (it feeds the encoder itself)."""

    embed_dim: int


class DiffusionPolicy(nn.Module):
    """DP3: observation features of the last steps condition a denoiser of action sequences.

    Args:
        encoder: a point encoder (``(*B, N, 3) -> (*B, embed_dim)``, ``embed_dim``).
        action_dim: action size.
        state_dim: robot-state size (0: no robot state).
        cfg: the diffusion settings.

    Attributes:
        nets: ``encoder``, ``state_mlp`` (if a state is used) and ``unet``, the trained part.
        ema: the moving average of ``nets`` that evaluation (``eval()`` mode) runs, or None.
        generator: optional ``torch.Generator`` for the sampling noise (default: torch's).
    """

    def __init__(self, encoder: nn.Module, action_dim: int, state_dim: int,
                 cfg: DiffusionConfig) -> None:
        super().__init__()
        if cfg.horizon < cfg.obs_steps - 1 + cfg.action_steps:
            raise ValueError(
                f"policy.diffusion.horizon={cfg.horizon} cannot cover obs_steps - 1 + "
                f"action_steps = {cfg.obs_steps - 1 + cfg.action_steps} actions")
        if not 1 <= cfg.inference_steps <= cfg.train_timesteps:
            raise ValueError("policy.diffusion.inference_steps must be in "
                             f"[1, train_timesteps={cfg.train_timesteps}]")
        if not isinstance(encoder, _HasEmbedDim):
            raise TypeError(f"{type(encoder).__name__} has no embed_dim (the size of its "
                            "embedding; see lift3d_rl.models.encoders)")
        if getattr(encoder, "use_color", False):
            raise ValueError(COLOR_HISTORY_PROBLEM)
        self.cfg, self.action_dim, self.state_dim = cfg, action_dim, state_dim
        nets: dict[str, nn.Module] = {"encoder": encoder}
        feature = encoder.embed_dim
        if state_dim:
            nets["state_mlp"] = mlp(state_dim, cfg.state_mlp)
            feature += cfg.state_mlp[-1]
        nets["unet"] = ConditionalUnet1D(action_dim, cfg.obs_steps * feature, cfg.down_dims,
                                         cfg.step_embed_dim, cfg.kernel_size, cfg.groups)
        self.nets = nn.ModuleDict(nets)
        self.action_norm = LimitsNormalizer(action_dim)
        self.state_norm = LimitsNormalizer(state_dim) if state_dim else None
        self.ema = EMA(self.nets, cfg.ema_power, cfg.ema_max_decay) if cfg.ema else None
        self.scheduler = make_noise_scheduler(cfg)
        self.generator: torch.Generator | None = None

    def _active_nets(self) -> nn.ModuleDict:
        return self.ema.averaged if self.ema is not None and not self.training else self.nets

    def condition(self, nets: nn.ModuleDict, points: torch.Tensor,
                  state: torch.Tensor | None) -> torch.Tensor:
        """``(B, T_o, N, 3)``, ``(B, T_o, S)`` -> the global condition ``(B, T_o * F)``."""
        if points.dim() != 4 or points.shape[1] != self.cfg.obs_steps:
            raise ValueError(f"expected a point-cloud history (B, {self.cfg.obs_steps}, N, 3); "
                             f"got {tuple(points.shape)}")
        feats = [nets["encoder"](points)]
        if self.state_norm is not None:
            if state is None or state.shape[:2] != points.shape[:2]:
                got = None if state is None else tuple(state.shape)
                raise ValueError(f"expected a robot-state history {tuple(points.shape[:2])} + "
                                 f"({self.state_dim},); got {got}")
            feats.append(nets["state_mlp"](self.state_norm.normalize(state.float())))
        return torch.cat(feats, dim=-1).flatten(1)

    def loss(self, points: torch.Tensor, state: torch.Tensor | None,
             actions: torch.Tensor) -> torch.Tensor:
        """DP3's denoising loss on one batch (the online weights).

        Args:
            points: ``(B, T_o, N, 3)`` world-frame cloud history.
            state: ``(B, T_o, S)`` robot-state history, or None without a state.
            actions: ``(B, H, A)`` demonstrated action sequences.

        Returns:
            Scalar MSE between the denoiser's output and its target (the clean normalised
            sequence, or the noise with ``prediction_type="epsilon"``).
        """
        target = self.action_norm.normalize(actions.float())
        if target.shape[1:] != (self.cfg.horizon, self.action_dim):
            raise ValueError(f"expected action sequences (B, {self.cfg.horizon}, "
                             f"{self.action_dim}); got {tuple(actions.shape)}")
        cond = self.condition(self.nets, points, state)
        noise = torch.randn_like(target)
        t = torch.randint(0, self.cfg.train_timesteps, (target.shape[0],), device=target.device)
        pred = self.nets["unet"](self.scheduler.add_noise(target, noise, t), t, cond)
        return F.mse_loss(pred, target if self.cfg.prediction_type == "sample" else noise)

    @torch.no_grad()
    def sample(self, points: torch.Tensor, state: torch.Tensor | None) -> torch.Tensor:
        """Denoise ``(B, H, A)`` action sequences from Gaussian noise (unnormalised).

        Uses the EMA weights in eval mode. The noise comes from :attr:`generator` (or
        torch's global generator), so a seed fixes the result.
        """
        nets = self._active_nets()
        cond = self.condition(nets, points, state)
        x = torch.randn(points.shape[0], self.cfg.horizon, self.action_dim, device=cond.device,
                        dtype=cond.dtype, generator=self.generator)
        self.scheduler.set_timesteps(self.cfg.inference_steps, device=cond.device)
        for t in self.scheduler.timesteps:
            x = self.scheduler.step(nets["unet"](x, t, cond), t, x).prev_sample
        return self.action_norm.unnormalize(x)

    def forward(self, points: torch.Tensor, state: torch.Tensor | None = None) -> torch.Tensor:
        """The actions to execute: ``(*B, T_o, N, 3)`` (+ ``(*B, T_o, S)``) -> ``(*B, T_a, A)``.

        Step ``obs_steps - 1`` of the predicted sequence is the current step's action.
        """
        lead = points.shape[:-3]
        flat_state = None if state is None else state.reshape(-1, *state.shape[-2:])
        seq = self.sample(points.reshape(-1, *points.shape[-3:]), flat_state)
        start = self.cfg.obs_steps - 1
        return seq[:, start : start + self.cfg.action_steps].reshape(
            *lead, self.cfg.action_steps, self.action_dim)

    def after_optimizer_step(self) -> None:
        """Fold the new weights into the EMA (no-op without one)."""
        if self.ema is not None:
            self.ema.update(self.nets)


class DiffusionLoss(TensorDictModuleBase):
    """The denoising loss as a TensorDict module: training windows -> ``loss_bc``.

    Args:
        policy: the :class:`ActionChunkPolicy` (``actor_network``, like TorchRL's losses).
    """

    def __init__(self, policy: ActionChunkPolicy) -> None:
        super().__init__()
        self.actor_network = policy
        self.in_keys = [*policy.history_keys, keys.ACTION_HORIZON]
        self.out_keys = [LOSS_KEY]

    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        """Batch ``[B]`` of training windows -> TensorDict with the scalar ``loss_bc``."""
        diffusion = self.actor_network.diffusion
        state = (tensordict.get(keys.HISTORY_ROBOT_STATE)
                 if diffusion.state_dim else None)
        loss = diffusion.loss(tensordict.get(keys.HISTORY_POINT_CLOUD), state,
                              tensordict.get(keys.ACTION_HORIZON))
        return TensorDict({LOSS_KEY: loss}, batch_size=[])


class ActionChunkPolicy(MultiStepActorWrapper):
    """TorchRL's ``MultiStepActorWrapper`` around a :class:`DiffusionPolicy`.

    Reads the observation histories (:data:`keys.HISTORY_POINT_CLOUD`,
    :data:`keys.HISTORY_ROBOT_STATE`) and ``is_init``; predicts a chunk of
    ``action_steps`` actions (:data:`keys.ACTION_CHUNK`) at an episode's first step and
    after every ``action_steps`` steps, and writes the chunk's next action to ``action``.
    The hooks the training loop and the evaluation use: :meth:`env_transforms`,
    :meth:`training_samples`, :meth:`make_loss`, :meth:`after_optimizer_step`.

    Args:
        diffusion: the diffusion policy.
    """

    def __init__(self, diffusion: DiffusionPolicy) -> None:
        history = [keys.HISTORY_POINT_CLOUD]
        if diffusion.state_dim:
            history.append(keys.HISTORY_ROBOT_STATE)
        actor = TensorDictModule(diffusion, in_keys=history, out_keys=[keys.ACTION_CHUNK])
        super().__init__(actor, n_steps=diffusion.cfg.action_steps, action_keys=[keys.ACTION],
                         chunk_keys=[keys.ACTION_CHUNK], init_key=keys.IS_INIT)
        # Plain attributes: the diffusion policy is already registered as ``actor.module``.
        object.__setattr__(self, "diffusion", diffusion)
        self.history_keys = history

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """One env step: the chunk's next action (a new chunk when due); any batch size.

        An unbatched step (a plain env, ``batch_size=[]``) runs as a batch of one.
        """
        if tensordict.batch_dims:
            return super().forward(tensordict)
        return super().forward(tensordict.unsqueeze(0)).squeeze(0)

    @property
    def encoder(self) -> nn.Module:
        """The point encoder (online weights)."""
        return self.diffusion.nets["encoder"]

    @property
    def head(self) -> nn.Module:
        """The denoiser U-Net (online weights)."""
        return self.diffusion.nets["unet"]

    def env_transforms(self) -> list:
        """Transforms the env needs for this policy: ``InitTracker`` and the histories."""
        from torchrl.envs.transforms import InitTracker

        obs = [keys.POINT_CLOUD, keys.ROBOT_STATE][: len(self.history_keys)]
        return [InitTracker(init_key=keys.IS_INIT),
                ObservationHistory(self.diffusion.cfg.obs_steps, in_keys=obs,
                                   out_keys=self.history_keys, event_dims=[2, 1][: len(obs)])]

    def training_samples(self, steps: TensorDictBase, *, fit: bool = False) -> TensorDict:
        """Training windows from flat demonstration steps (batch ``[T]``, with ``episode``).

        Args:
            steps: demonstration steps: ``point_cloud``, ``robot_state``, ``action``,
                ``episode``.
            fit: fit the action and robot-state normalisers to ``steps`` first (the
                training split; never the validation split).

        Returns:
            Batch ``[W]``: the histories and :data:`keys.ACTION_HORIZON` ``(W, H, A)``.
        """
        d = self.diffusion
        if fit:
            d.action_norm.fit(steps.get(keys.ACTION))
            if d.state_norm is not None:
                d.state_norm.fit(steps.get(keys.ROBOT_STATE))
        obs = [keys.POINT_CLOUD, keys.ROBOT_STATE][: len(self.history_keys)]
        return sequence_samples(steps, obs, self.history_keys, d.cfg.obs_steps, d.cfg.horizon,
                                d.cfg.action_steps)

    def make_loss(self) -> DiffusionLoss:
        """The training loss (:class:`DiffusionLoss`)."""
        return DiffusionLoss(self)

    def after_optimizer_step(self) -> None:
        """Update the EMA of the weights."""
        self.diffusion.after_optimizer_step()


def make_diffusion_policy(encoder: nn.Module, cfg: DiffusionConfig, *, action_dim: int,
                          state_dim: int) -> ActionChunkPolicy:
    """An :class:`ActionChunkPolicy` over a new :class:`DiffusionPolicy`."""
    return ActionChunkPolicy(DiffusionPolicy(encoder, action_dim, state_dim, cfg))
