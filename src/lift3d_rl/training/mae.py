"""Stage 1 (the task-aware MAE) as an objective of the generic loop, and ``pretrain(cfg)``.

:class:`MAEObjective` plugs into :func:`~lift3d_rl.training.loop.fit`: one gradient step
masks each frame (affordance patches first, then random background, seeded by the
training RNG, which checkpoints restore), runs :class:`~lift3d_rl.models.mae.TaskAwareMAE`
and steps Adam over the adapters and the decoder only. Evaluation computes the losses on
the held-out frames with fixed masks (the same every evaluation, so the numbers compare)
and redraws ``reconstructions.png``. ``best.pt`` is the lowest validation loss.

:func:`pretrain` is what ``recipes/pretrain_mae.py`` runs: claim the run directory, render
or convert the frames, compute affordance scores, fit, then write
``checkpoints/encoder.pt`` (adapters merged, timm layout: stage 2 loads it with
``policy.encoder.checkpoint=<run>/checkpoints/encoder.pt``) and ``summary.json``.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase

from lift3d_rl import keys
from lift3d_rl import metrics as M
from lift3d_rl.config import PretrainConfig
from lift3d_rl.data.checks import frames_problems
from lift3d_rl.data.frames.sources import ensure_frames
from lift3d_rl.data.frames.store import load_frames
from lift3d_rl.models.lora import lora_config_problems
from lift3d_rl.models.mae import (
    TaskAwareMAE,
    affordance_mask,
    build_mae,
    export_encoder,
    mask_count,
    split_indices,
)
from lift3d_rl.models.mae.affordance import affordance_scores, threshold
from lift3d_rl.models.policy import count_parameters
from lift3d_rl.runs import checkpoint as ckpt
from lift3d_rl.runs.device import resolve_device
from lift3d_rl.runs.rundir import RunDir, write_json_atomic
from lift3d_rl.training import distributed
from lift3d_rl.training.device import autocast
from lift3d_rl.training.loop import TrainState, fit, start_run
from lift3d_rl.training.mae_grid import plot_reconstructions
from lift3d_rl.training.objective import Objective
from lift3d_rl.training.optim import (
    FINITE_CHECK_EVERY,
    GradientStep,
    make_optimizer,
    make_scheduler,
)
from lift3d_rl.training.resume_checks import say_how_to_resume, verify_finished_run
from lift3d_rl.training.sampler import EpochSampler
from lift3d_rl.weights import atomic_torch_save

__all__ = ["MAEObjective", "encoder_path", "frame_tensors", "pretrain"]


def encoder_path(run: RunDir) -> Path:
    """``<run>/checkpoints/encoder.pt``: the stage-1 encoder for stage 2."""
    return run.checkpoints / "encoder.pt"


def frame_tensors(frames: Any, scores: torch.Tensor) -> TensorDict:
    """The training view of a frame set: ``pixels``, ``depth`` and per-patch scores."""
    data = frames.data
    return TensorDict({keys.PIXELS: data.get(keys.PIXELS), keys.DEPTH: data.get(keys.DEPTH),
                       keys.AFFORDANCE_SCORES: scores.float()}, batch_size=data.batch_size)


class MAEObjective(Objective):
    """Task-aware MAE pretraining, scored by the held-out loss (lower is better).

    Args:
        cfg: the run config (``optim``, ``eval``, ``mae``, ``seed``).
        model: :class:`~lift3d_rl.models.mae.TaskAwareMAE` (adapters + decoder trainable).
        train_data: :func:`frame_tensors` of the training split (any device; batches
            move to ``cfg.device``).
        val_data: the same, of the validation split.
        threshold: patch score above which a patch is an affordance patch.
        val_texts: task text of each validation frame (grid labels).
        grid_path: where the reconstruction grid goes (``None``: no grid).
    """

    model: TaskAwareMAE
    name = "mae"
    score_key = M.VAL_LOSS
    score_mode = "min"
    metric_names = M.MAE_METRICS

    def __init__(self, cfg: PretrainConfig, model: TaskAwareMAE, train_data: TensorDictBase,
                 val_data: TensorDictBase, *, threshold: float,
                 val_texts: list[str] | None = None, grid_path: Path | None = None) -> None:
        self.cfg, self.model = cfg, model
        self.train_data, self.val_data = train_data, val_data
        self.threshold, self.ratio = threshold, cfg.mae.mask_ratio
        self.val_texts, self.grid_path = val_texts or [], grid_path
        self.batch_size = cfg.optim.batch_size
        self.eval_every_epochs = cfg.eval.every_epochs
        self.device = resolve_device(cfg.device)
        self.optimizer = make_optimizer(cfg.optim, model.parameters())
        steps = EpochSampler(train_data.batch_size[0], self.batch_size, cfg.seed,
                             distributed.current()).steps_per_epoch
        self.scheduler = make_scheduler(cfg.optim, self.optimizer, cfg.optim.epochs * steps)
        self.step_fn = GradientStep(self.losses, self.optimizer, self.scheduler,
                                    cfg.optim.grad_clip, name="MAE", precision=cfg.precision,
                                    check_every=FINITE_CHECK_EVERY)

    def masks(self, scores: torch.Tensor, generator: torch.Generator | None = None
              ) -> tuple[torch.Tensor, torch.Tensor]:
        """``(B, N)`` masks (affordance first) and ``(B, V)`` visible indices."""
        mask = affordance_mask(scores, self.ratio, self.threshold, generator)
        return mask, split_indices(mask)[0]

    def forward(self, batch: TensorDictBase, generator: torch.Generator | None = None
                ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """Mask a batch and run the model: ``(mask (B, N), model outputs)``."""
        batch = batch.to(self.device)
        mask, visible = self.masks(batch.get(keys.AFFORDANCE_SCORES), generator)
        return mask, self.model(batch.get(keys.PIXELS), batch.get(keys.DEPTH), mask, visible)

    def losses(self, batch: TensorDictBase,
               generator: torch.Generator | None = None) -> TensorDict:
        """The MAE losses of a batch (``loss``, ``loss_recon``, ``loss_distill``)."""
        _, out = self.forward(batch, generator)
        return TensorDict(loss=out["loss"], loss_recon=out["loss_recon"],
                          loss_distill=out["loss_distill"])

    def update(self, batch: TensorDictBase, step: int) -> TensorDict:
        return self.step_fn(batch, step)

    def _val_generator(self) -> torch.Generator:
        return torch.Generator().manual_seed(self.cfg.seed * 7919 + 17)

    @torch.no_grad()
    def evaluate(self, epoch: int) -> dict[str, Any]:
        """Held-out losses with fixed masks, and the reconstruction grid."""
        data = self.val_data
        n = data.batch_size[0] if self.cfg.eval.max_frames is None else min(
            data.batch_size[0], self.cfg.eval.max_frames)
        was_training = self.model.training
        self.model.eval()
        gen = self._val_generator()
        sums = {"loss": 0.0, "loss_recon": 0.0, "loss_distill": 0.0}
        try:
            with autocast(self.step_fn.device, self.cfg.precision):
                for start in range(0, n, self.batch_size):
                    chunk = data[start : min(start + self.batch_size, n)]
                    out = self.losses(chunk, gen)
                    for k in sums:
                        sums[k] += float(out[k]) * chunk.batch_size[0]
                if self.grid_path is not None and distributed.current().is_main:
                    self._grid(epoch, sums["loss"] / n)
        finally:
            self.model.train(was_training)
        affordance = data[:n].get(keys.AFFORDANCE_SCORES) > self.threshold
        out = {M.VAL_LOSS: sums["loss"] / n, M.VAL_LOSS_RECON: sums["loss_recon"] / n,
               M.VAL_LOSS_DISTILL: sums["loss_distill"] / n,
               M.VAL_AFFORDANCE_FRACTION: float(affordance.float().mean())}
        if self.grid_path is not None:  # the logger (wandb) shows this evaluation's grid
            out[M.MEDIA] = {M.EVAL_RECONSTRUCTIONS: self.grid_path}
        return out

    def _grid(self, epoch: int, val_loss: float) -> None:
        n = self.val_data.batch_size[0]
        k = min(self.cfg.eval.grid_frames, n)
        if k < 1 or self.grid_path is None:
            return
        idx = torch.linspace(0, n - 1, k).round().long()
        batch = self.val_data[idx]
        mask, out = self.forward(batch, self._val_generator())
        scores = batch.get(keys.AFFORDANCE_SCORES)
        target, _ = self.model.targets(batch.get(keys.PIXELS).to(self.device),
                                       batch.get(keys.DEPTH).to(self.device))
        random_mask = affordance_mask(torch.zeros_like(scores), self.ratio, 1.0,
                                      self._val_generator())
        texts = [self.val_texts[int(i)] for i in idx] if self.val_texts else [""] * k
        plot_reconstructions(
            self.grid_path, pixels=batch.get(keys.PIXELS), texts=texts,
            mask=mask.cpu(), random_mask=random_mask,
            affordance=scores > self.threshold, target=target.cpu(),
            pred=out["pred"].cpu(), patch=self.model.encoder.patch_size,
            target_kind=self.model.target,
            title=f"epoch {epoch}  val loss {val_loss:.4f}  ({self.cfg.affordance.source} "
                  f"affordance, mask ratio {self.ratio:.2f})")


def as_pretrain_config(cfg: Any) -> PretrainConfig:
    """A :class:`PretrainConfig` from itself or a hydra ``DictConfig`` of ``pretrain_schema``."""
    if isinstance(cfg, PretrainConfig):
        return cfg
    from omegaconf import OmegaConf

    obj = OmegaConf.to_object(cfg)
    if not isinstance(obj, PretrainConfig):
        raise TypeError(f"expected a PretrainConfig (compose with pretrain_schema); got "
                        f"{type(obj).__name__}")
    return obj


def _frames_and_scores(cfg: PretrainConfig, run: RunDir, patch: int):
    """Frames of both splits and their affordance scores (CLIP scores cached in the run).

    The CLIP cache (``<run>/affordance_clip_<split>.pt``) is keyed by the frames' checksums,
    the CLIP model, the prompt and the patch grid, so a changed setting recomputes it.
    """
    import hashlib
    import json

    if distributed.current().is_main:
        path = ensure_frames(cfg.frames)
    distributed.barrier()
    path = distributed.broadcast_object(str(path) if distributed.current().is_main else "")
    out = []
    for split in ("train", "val"):
        frames = load_frames(path, split)
        size = cfg.frames.image_size
        if list(frames.meta["image_size"]) != [size, size]:
            raise ValueError(f"the frames at {path} are {frames.meta['image_size']} px; set "
                             f"frames.image_size={frames.meta['image_size'][0]}")
        cache = run.root / f"affordance_clip_{split}.pt"
        key = hashlib.sha256(json.dumps([frames.meta["files"], cfg.affordance.clip_model,
                                         cfg.affordance.prompt, size, patch],
                                        sort_keys=True).encode()).hexdigest()
        stored = torch.load(cache, weights_only=True) if cache.is_file() else {}
        if cfg.affordance.source == "clip" and stored.get("key") == key:
            scores = stored["scores"]
        else:
            scores = affordance_scores(frames, cfg.affordance, image_size=size, patch_size=patch)
            if cfg.affordance.source == "clip" and distributed.current().is_main:
                atomic_torch_save({"key": key, "scores": scores}, cache)
        out.append((frames, scores))
    return path, out


def _validate(cfg: PretrainConfig) -> None:
    checks = [
        (cfg.optim.epochs >= 1, f"optim.epochs must be >= 1; got {cfg.optim.epochs}"),
        (cfg.eval.every_epochs >= 1,
         f"eval.every_epochs must be >= 1; got {cfg.eval.every_epochs}"),
        (cfg.eval.grid_frames >= 0, f"eval.grid_frames must be >= 0; got {cfg.eval.grid_frames}"),
        (cfg.eval.max_frames is None or cfg.eval.max_frames >= 1,
         f"eval.max_frames must be >= 1 or null; got {cfg.eval.max_frames}"),
        (cfg.mae.distill or cfg.mae.recon_weight > 0,
         "nothing to train: mae.distill=false and mae.recon_weight=0"),
        (not cfg.compile, "compile=true is not supported by stage-1 pretraining yet (the "
                          "teacher pass toggles the adapters); set compile=false"),
    ]
    problems = [msg for ok, msg in checks if not ok]
    problems += frames_problems(cfg.frames)  # before 30 s of rendering
    problems += lora_config_problems(cfg.mae.lora, "mae.lora")
    if cfg.mae.lora.train_extra:
        problems.append(f"mae.lora.train_extra={list(cfg.mae.lora.train_extra)!r}: must be "
                        "empty in stage 1 (the distillation teacher is the backbone with its "
                        "adapters off); set mae.lora.train_extra=[]")
    if problems:
        raise ValueError("; ".join(problems))


def pretrain(cfg: Any) -> dict[str, Any]:
    """Stage-1 pretraining; returns the run summary (also ``summary.json``).

    Args:
        cfg: a :class:`~lift3d_rl.config.PretrainConfig` (or a hydra ``DictConfig`` of it).

    Returns:
        ``summary.json``'s content: best/last validation loss, the encoder file, frame
        counts, affordance statistics, parameter counts, wall time.
    """
    cfg = as_pretrain_config(cfg)
    _validate(cfg)
    start = time.perf_counter()
    run, mode = start_run(cfg)
    if mode == "finished":  # its own checkpoints verified, run_dir = this directory
        return verify_finished_run(run)
    try:
        model = build_mae(cfg.mae, cfg.frames.image_size).to(resolve_device(cfg.device))
        with ckpt.preserve_rng():  # rendering/loading frames leaves the training RNG alone
            path, ((train, train_scores), (val, val_scores)) = _frames_and_scores(
                cfg, run, model.encoder.patch_size)
        theta = threshold(cfg.affordance)
        objective = MAEObjective(cfg, model, frame_tensors(train, train_scores),
                                 frame_tensors(val, val_scores), threshold=theta,
                                 val_texts=val.texts(), grid_path=run.root / "reconstructions.png")
        with say_how_to_resume(run):  # Ctrl-C: one line naming the resume= to pass
            state = fit(cfg, objective, run, resume=mode == "resume", start_time=start)
        return _finish(cfg, run, state, model, path, train_scores, theta, len(val))
    finally:
        run.release()


def _finish(cfg: PretrainConfig, run: RunDir, state: TrainState, model: TaskAwareMAE,
            frames_path: Path, train_scores: torch.Tensor, theta: float,
            num_val: int) -> dict[str, Any]:
    result: dict[str, Any] = {}
    if distributed.current().is_main:
        encoder = export_encoder(model, encoder_path(run), meta={
            "backbone": cfg.mae.backbone, "epochs": state.epoch, "steps": state.step,
            "target": cfg.mae.target, "affordance": cfg.affordance.source})
        affordance = train_scores > theta
        limit = mask_count(train_scores.shape[1], cfg.mae.mask_ratio)
        trainable, total = count_parameters(model)
        result = {
            "backbone": cfg.mae.backbone, "target": cfg.mae.target,
            "affordance_source": cfg.affordance.source, "threshold": theta,
            "mask_ratio": cfg.mae.mask_ratio, "distill": cfg.mae.distill,
            "best_val_loss": state.best_score, "best_epoch": state.best_epoch,
            "last_val_loss": state.last_score, "last_epoch": state.last_eval_epoch,
            "epochs_completed": state.epoch, "steps": state.step,
            "wall_time_s": state.elapsed_s, "encoder": str(encoder), "frames": str(frames_path),
            "train_frames": int(train_scores.shape[0]), "val_frames": num_val,
            "affordance_patch_fraction": float(affordance.float().mean()),
            "frames_over_mask_ratio": float((affordance.sum(1) > limit).float().mean()),
            "parameters_total": total, "parameters_trainable": trainable,
            "seed": cfg.seed, "run_dir": str(run.root),
        }
        write_json_atomic(result, run.summary)
    result = distributed.broadcast_object(result)
    distributed.barrier()
    return result
