"""Behaviour cloning on an imported recording, without a simulator (no rollouts possible).

``train_offline(cfg)`` is :func:`lift3d_rl.training.run.train` minus the environment: the
policy's sizes come from the dataset's recorded specs, its encoder settings (points,
workspace box) from the dataset's metadata, and the evaluation is on held-out episodes:

* ``val/loss``: the training loss on the validation split (picks ``best.pt``);
* per-dimension errors in physical units (actions de-normalised with the dataset's stats):
  ``val/pos_mm``, ``val/x_mm``.. (millimetres), ``val/rot_deg`` (geodesic degrees),
  ``val/gripper`` (recorded units); ``val/a<i>`` for layouts without a pose;
* at the end an open-loop replay of held-out episodes: ``replay.png`` plots the predicted
  and the recorded action of every dimension over each episode.

Actions are normalised with the per-dimension stats stored with the dataset
(:mod:`lift3d_rl.data.recordings.actions`); the stats are registered on the policy, so every
checkpoint carries them and a loaded policy's outputs map back to metres, the rotation and
the gripper command (:func:`~lift3d_rl.data.recordings.actions.action_stats_from_state_dict`).
The run directory, checkpoints, resume and logging are the generic loop's
(:func:`~lift3d_rl.training.loop.fit`). Every checkpoint also holds the recording's setup
under :data:`~lift3d_rl.runs.checkpoint.DEPLOYMENT`
(:class:`~lift3d_rl.data.recordings.RecordingSetup`: cameras, crop box, FPS, action layout),
so :func:`lift3d_rl.deploy.load_policy` deploys the run from its ``best.pt`` alone, without a
simulator or the dataset.
"""

from __future__ import annotations

import dataclasses
import math
import time
from typing import Any

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from lift3d_rl import keys
from lift3d_rl import metrics as M
from lift3d_rl.atomic import atomic_path
from lift3d_rl.checks import at_least, raise_problems
from lift3d_rl.config import OfflineBCConfig
from lift3d_rl.data.recordings import load_real_dataset
from lift3d_rl.data.recordings.actions import (
    ActionLayout,
    ActionStats,
    action_errors,
    attach_action_stats,
    rotation_loss,
)
from lift3d_rl.models import make_policy_for_env
from lift3d_rl.models.checks import COLOR_ENCODERS, policy_problems
from lift3d_rl.runs import checkpoint as ckpt
from lift3d_rl.runs.checkpoint import DEPLOYMENT
from lift3d_rl.runs.config import as_offline_config
from lift3d_rl.runs.device import resolve_device
from lift3d_rl.runs.rundir import write_json_atomic
from lift3d_rl.training.bc import LOSS_KEY, BCObjective, BCUpdater, validation_loss
from lift3d_rl.training.checks import logger_problems, optim_problems, run_problems
from lift3d_rl.training.device import autocast
from lift3d_rl.training.logger import close_logger
from lift3d_rl.training.loop import fit, start_run
from lift3d_rl.training.optim import FINITE_CHECK_EVERY
from lift3d_rl.training.resume_checks import say_how_to_resume

__all__ = ["OfflineBCObjective", "RotationAwareLoss",
           "check_offline_config", "train_offline"]

REPLAY_PLOT = "replay.png"


class RotationAwareLoss(torch.nn.Module):
    """MSE on position and gripper, the chordal SO(3) distance on the 6-D rotation.

    The rotation columns are not normalised (their stats are the identity), so the
    prediction is projected to a rotation (Gram-Schmidt) and compared as a rotation:
    ``||R_pred - R||_F^2 = 8 sin^2(theta / 2)``.
    """

    def __init__(self, policy: TensorDictModuleBase, weight: float = 1.0) -> None:
        super().__init__()
        self.actor_network = policy
        self.weight = weight

    def forward(self, batch: TensorDictBase) -> TensorDictBase:
        from tensordict import TensorDict

        target = batch.get(keys.ACTION)
        pred = self.actor_network(batch.exclude(keys.ACTION)).get(keys.ACTION)
        other = [i for i in range(target.shape[-1]) if not 3 <= i < 9]
        mse = torch.nn.functional.mse_loss(pred[..., other], target[..., other])
        rot = rotation_loss(pred[..., 3:9].float(), target[..., 3:9].float())
        return TensorDict({LOSS_KEY: mse + self.weight * rot}, batch_size=[])


def _error_names(layout: ActionLayout, dim: int) -> tuple[str, ...]:
    if layout.is_pose:
        names = ["pos_mm", "x_mm", "y_mm", "z_mm", "rot_deg"] + (["gripper"] * layout.gripper)
    else:
        names = [f"a{i}" for i in range(dim)]
    return tuple(f"val/{n}" for n in names)


@torch.no_grad()
def predict(policy: TensorDictModuleBase, data: TensorDictBase, batch_size: int
            ) -> tuple[torch.Tensor, torch.Tensor]:
    """``(predicted, recorded)`` current-step actions of ``data`` (normalised units).

    Feed-forward policies act on each step; diffusion policies (training windows) on each
    window, whose first predicted action is compared with the window's current action.
    """
    was = policy.training
    policy.eval()
    preds, targets = [], []
    try:
        for s in range(0, data.batch_size[0], batch_size):
            chunk = data[s:s + batch_size]
            diffusion = getattr(policy, "diffusion", None)
            if diffusion is not None:
                state = (chunk.get(keys.HISTORY_ROBOT_STATE) if diffusion.state_dim else None)
                out = diffusion(chunk.get(keys.HISTORY_POINT_CLOUD), state)
                obs = diffusion.cfg.obs_steps
                preds.append(out[:, 0])
                targets.append(chunk.get(keys.ACTION_HORIZON)[:, obs - 1])
            else:
                preds.append(policy(chunk.exclude(keys.ACTION)).get(keys.ACTION))
                targets.append(chunk.get(keys.ACTION))
    finally:
        policy.train(was)
    return torch.cat(preds), torch.cat(targets)


class OfflineBCObjective(BCObjective):
    """Behaviour cloning scored by the validation loss on held-out episodes (lower is better).

    Args:
        cfg: the run config.
        policy: outputs normalised actions (the stats are registered on it).
        train_data: normalised demonstration steps (training split).
        val_data: the same, validation split.
        layout: the dataset's recorded action layout.
        stats: its action stats (de-normalise predictions for the physical errors).
    """

    name = "offline_bc"
    score_key = M.VAL_LOSS
    score_mode = "min"
    # extra checkpoint entries (the fit loop stores them): train_offline sets the recording's
    # setup, so the run deploys without its dataset
    checkpoint_extras: dict[str, Any] | None = None

    def __init__(self, cfg: OfflineBCConfig, policy: TensorDictModuleBase,
                 train_data: TensorDictBase, val_data: TensorDictBase, layout: ActionLayout,
                 stats: ActionStats | None) -> None:
        super().__init__(cfg, policy, train_data, val_data)
        self.layout, self.stats = layout, stats
        dim = int(train_data.get(keys.ACTION).shape[-1]) if keys.ACTION in train_data.keys() \
            else int(train_data.get(keys.ACTION_HORIZON).shape[-1])
        self.metric_names = (M.VAL_LOSS, *_error_names(layout, dim))
        if cfg.rotation_loss:
            if not layout.is_pose or getattr(policy, "make_loss", None) is not None:
                raise ValueError("rotation_loss=true needs a pose action layout (the dataset was "
                                 "imported with --action-rotation ...) and a feed-forward policy")
            self.loss = RotationAwareLoss(policy, cfg.rotation_weight)
            self.step_fn = BCUpdater(self.loss, self.optimizer, self.scheduler,
                                     cfg.optim.grad_clip, precision=cfg.precision,
                                     check_every=FINITE_CHECK_EVERY)

    def physical(self, normalised: torch.Tensor) -> torch.Tensor:
        return self.stats.denormalize(normalised) if self.stats is not None else normalised

    def evaluate(self, epoch: int) -> dict[str, Any]:
        with autocast(self.step_fn.device, self.cfg.precision):
            results: dict[str, Any] = {
                M.VAL_LOSS: validation_loss(self.loss, self.val_data, self.batch_size)}
            pred, target = predict(self.model, self.val_data, self.batch_size)
        errs = action_errors(self.physical(pred.float()), self.physical(target.float()),
                             self.layout)
        results.update({f"val/{k}": v for k, v in errs.items()})
        return results


def replay_plot(objective: OfflineBCObjective, path: Any, episodes: int) -> Any:
    """Open-loop replay of ``episodes`` held-out episodes: predicted vs recorded actions."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    data = objective.val_data
    pred, target = predict(objective.model, data, objective.batch_size)
    pred, target = objective.physical(pred.float()), objective.physical(target.float())
    ep = data.get(keys.EPISODE).reshape(-1)
    ids = ep.unique(sorted=True)[:episodes].tolist()
    names = objective.layout.dim_names(pred.shape[-1])
    fig, axes = plt.subplots(len(names), max(len(ids), 1), squeeze=False,
                             figsize=(4 * max(len(ids), 1), 1.4 * len(names)), sharex="col")
    for c, e in enumerate(ids):
        m = ep == e
        for r, name in enumerate(names):
            ax = axes[r][c]
            ax.plot(target[m, r].numpy(), label="recorded", color="black", lw=1)
            ax.plot(pred[m, r].numpy(), label="predicted", color="tab:orange", lw=1)
            ax.set_ylabel(name, fontsize=7)
            ax.tick_params(labelsize=6)
        axes[0][c].set_title(f"held-out episode {e}", fontsize=8)
        axes[-1][c].set_xlabel("step", fontsize=7)
    axes[0][0].legend(fontsize=6)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=80)
    plt.close(fig)
    return path


def check_offline_config(cfg: OfflineBCConfig) -> None:
    """The checks of the BC recipe that apply without a simulator, before anything is written.

    Raises:
        ConfigError: listing every invalid option (``optim.epochs=0``, ``optim.lr=-1``, an
            unknown ``optim.schedule``, policy names, ``run_dir``, ...), its value and what is
            allowed.
    """
    problems = optim_problems(cfg.optim) + at_least(cfg.eval.every_epochs, 1, "eval.every_epochs")
    problems += logger_problems(cfg.logger) + policy_problems(cfg.policy) + run_problems(cfg)
    problems += at_least(cfg.replay_episodes, 0, "replay_episodes")
    if not (isinstance(cfg.rotation_weight, int | float) and cfg.rotation_weight > 0
            and math.isfinite(cfg.rotation_weight)):
        problems.append(f"rotation_weight={cfg.rotation_weight!r}: must be a finite number > 0")
    raise_problems(problems)


def train_offline(cfg: Any) -> dict[str, Any]:
    """Train ``cfg.policy`` on the imported dataset ``cfg.dataset``; returns the summary.

    Returns:
        The dict written to ``summary.json``: best and last validation loss, the physical
        errors of the last evaluation, the replay plot's path, run facts.
    """
    cfg = as_offline_config(cfg)
    check_offline_config(cfg)  # before the dataset is read or a run directory claimed
    ds = load_real_dataset(cfg.dataset, verify=cfg.verify)
    if ds.val.batch_size[0] == 0:
        raise ValueError(f"{cfg.dataset} holds no held-out episodes; import it again with "
                         "--val-episodes 1 (or more)")
    specs = ds.specs()
    if cfg.policy.use_robot_state and specs.state_dim == 0:
        raise ValueError(f"{cfg.dataset} records no robot state; set policy.use_robot_state=false")
    if (cfg.policy.encoder.use_color and cfg.policy.encoder.name in COLOR_ENCODERS
            and keys.POINT_RGB not in ds.train.keys()):
        raise ValueError(f"{cfg.dataset} has no per-point colour ({keys.POINT_RGB}); set "
                         "policy.encoder.use_color=false, or import clouds that carry it (a "
                         "6-channel DP3 data/point_cloud: xyz + rgb)")
    cfg = dataclasses.replace(cfg, env=ds.env_config())
    start = time.perf_counter()
    run, mode = start_run(cfg)
    if mode == "finished":
        return run.read_summary()
    try:
        device = resolve_device(cfg.device)
        policy = make_policy_for_env(cfg.policy, cfg.env, specs)
        stats = ds.stats if cfg.normalize_actions else None
        if stats is not None:
            attach_action_stats(policy, stats)
        policy = policy.to(device)
        with ckpt.preserve_rng():
            train_td, val_td = (_normalised(ds.train, stats), _normalised(ds.val, stats))
        objective = OfflineBCObjective(cfg, policy, train_td.to(device), val_td.to(device),
                                       ds.layout, stats)
        # what deployment needs (cameras, crop, FPS, action layout): in every checkpoint
        objective.checkpoint_extras = {DEPLOYMENT: ds.setup().to_dict()}
        with say_how_to_resume(run):  # Ctrl-C: one line naming the resume= to pass
            state = fit(cfg, objective, run, resume=mode == "resume", start_time=start)
        plot = replay_plot(objective, run.root / REPLAY_PLOT, cfg.replay_episodes)
        close_logger(objective.logger)
        last = state.rows[-1] if state.rows else {}
        result = {
            "dataset": str(ds.path), "task": ds.meta["task"], "camera": ds.meta["camera"],
            "frame": ds.meta["frame"], "encoder": cfg.policy.encoder.name,
            "best_val_loss": state.best_score, "best_epoch": state.best_epoch,
            "last_epoch": state.last_eval_epoch, "steps": state.step,
            "val_errors": {k: last.get(k) for k in objective.metric_names if k != M.VAL_LOSS},
            "action_names": ds.meta["actions"]["names"],
            "action_stats": stats.to_dict() if stats is not None else None,
            "replay_plot": str(plot.relative_to(run.root)),
            "run_dir": str(run.root), "seed": cfg.seed,
            "wall_time_s": state.elapsed_s + time.perf_counter() - start,
        }
        write_json_atomic(result, run.summary)
        return result
    finally:
        run.release()


def _normalised(td: TensorDictBase, stats: ActionStats | None) -> TensorDictBase:
    td = td.clone()
    if stats is not None:
        td.set(keys.ACTION, stats.normalize(td.get(keys.ACTION)))
    return td
