"""``train(cfg)``: behaviour cloning with periodic collector-based evaluation.

This is what ``recipes/bc_metaworld.py`` runs, in the style of TorchRL's
sota-implementations: validate the config, claim the run directory, build the policy and
the demonstrations with ``make_*``, hand a :class:`~lift3d_rl.training.bc.BCObjective` to
the generic loop (:func:`~lift3d_rl.training.loop.fit`), then write videos, the
success-rate plot and ``summary.json``.
"""

from __future__ import annotations

import dataclasses
import functools
import time
from collections.abc import Callable
from typing import Any

import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModuleBase

from lift3d_rl import metrics as M
from lift3d_rl.checks import raise_problems
from lift3d_rl.config import BCConfig, DataConfig, EnvConfig
from lift3d_rl.data import ensure_demos, load_split
from lift3d_rl.envs.checks import suite_env_problems
from lift3d_rl.envs.suite import env_specs, resolve_env_config
from lift3d_rl.envs.task_list import normalize_tasks, resolve_tasks, task_label, task_problems
from lift3d_rl.models.policy import count_parameters
from lift3d_rl.runs import checkpoint as ckpt
from lift3d_rl.runs.device import resolve_device
from lift3d_rl.runs.policy import EnvFactory, make_policy_default, policy_env
from lift3d_rl.runs.rundir import RunDir, write_json_atomic
from lift3d_rl.training import distributed
from lift3d_rl.training.bc import BCObjective
from lift3d_rl.training.checks import check_bc_config
from lift3d_rl.training.device import compile_policy
from lift3d_rl.training.eval_workers import EvalWorkers
from lift3d_rl.training.evaluate import eval_seeds
from lift3d_rl.training.logger import close_logger, log_media
from lift3d_rl.training.loop import TrainState, fit, start_run
from lift3d_rl.training.multitask import load_task_splits, task_results
from lift3d_rl.training.plots import plot_success_curve
from lift3d_rl.training.resume_checks import say_how_to_resume, verify_finished_run
from lift3d_rl.training.video import record_videos

PolicyFactory = Callable[[BCConfig], TensorDictModuleBase]
DataFactory = Callable[[EnvConfig, DataConfig], tuple[TensorDict, TensorDict]]


def as_bc_config(cfg: Any) -> BCConfig:
    """A :class:`BCConfig` from itself or a hydra ``DictConfig`` of the ``bc_schema``, with
    the env's suite defaults filled in (horizon, crop box, robot state of the task)."""
    if not isinstance(cfg, BCConfig):
        from omegaconf import OmegaConf

        cfg = OmegaConf.to_object(cfg)
        if not isinstance(cfg, BCConfig):
            raise TypeError(
                f"expected a BCConfig (compose with bc_schema); got {type(cfg).__name__}")
    # the config boundary of training: past it, cfg.env.task is one name or a checked list
    # of two or more (code reads cfg.env.tasks)
    env = normalize_tasks(cfg.env)  # a task list: one policy on several tasks
    if len(env.tasks) > 1 or task_problems(env):
        try:  # a bad list, or defaults that differ: validate_config reports it
            env = env if task_problems(env) else resolve_tasks(env)
        except ValueError:
            pass
        return dataclasses.replace(cfg, env=env)
    return dataclasses.replace(cfg, env=resolve_env_config(env))


def validate_config(cfg: BCConfig) -> None:
    """Reject every setting the run cannot use, naming each option, before any work.

    Raises:
        ConfigError: see :func:`lift3d_rl.training.checks.check_bc_config`.
    """
    check_bc_config(cfg)


def load_demo_splits(env_cfg: EnvConfig, data_cfg: DataConfig) -> tuple[TensorDict, TensorDict]:
    """Train and validation demos as flat TensorDicts, collecting them first if missing.

    Under DDP rank 0 collects while the others wait. Without ``data.collect_if_missing``
    a missing dataset raises the data package's error, which names the collect command.
    """
    if data_cfg.collect_if_missing:
        if distributed.current().is_main:
            ensure_demos(env_cfg, data_cfg)
        distributed.barrier()
    specs = env_specs(env_cfg)  # the policy's sizes: the dataset must match them
    return (load_split(env_cfg, data_cfg, "train", specs=specs),
            load_split(env_cfg, data_cfg, "val", specs=specs))


def train(cfg: Any, *, env_factory: EnvFactory | None = None,
          policy_factory: PolicyFactory | None = None,
          data_factory: DataFactory | None = None) -> dict[str, Any]:
    """Train a policy by behaviour cloning and evaluate it; returns the run summary.

    Args:
        cfg: a :class:`~lift3d_rl.config.BCConfig` (or a hydra ``DictConfig`` of it).
        env_factory: replaces ``lift3d_rl.envs.make_env`` (tests use a toy env).
        policy_factory: ``cfg -> policy``; default :func:`make_policy_default` (sizes from
            the specs of ``env_factory``'s env).
        data_factory: ``(env_cfg, data_cfg) -> (train_td, val_td)``; default collects
            demos if missing, then loads both splits. With ``env.task`` a list (one
            policy on several tasks, :mod:`lift3d_rl.training.multitask`) it is called
            once per task and the splits are concatenated.

    Returns:
        The dict written to ``summary.json`` (best/last success rate, epoch of best, ...).
        With ``resume=auto`` on a finished run, that run's summary (nothing is trained).
    """
    cfg = as_bc_config(cfg)
    validate_config(cfg)
    if env_factory is None:  # the suite's own envs: unknown task/camera before any work
        raise_problems(suite_env_problems(cfg.env))
    if len(cfg.env.tasks) > 1:  # one observation layout for all tasks, before any work
        policy_env(cfg.env, env_factory)
    start = time.perf_counter()
    run, mode = start_run(cfg)
    if mode == "finished":  # its own checkpoints verified, run_dir = this directory
        return verify_finished_run(run)
    try:
        device = resolve_device(cfg.device)
        if policy_factory is None:  # sizes from the env's specs
            policy_factory = functools.partial(make_policy_default, env_factory=env_factory)
        policy = policy_factory(cfg).to(device)  # fail fast
        if cfg.compile:
            compile_policy(policy, cfg.compile_mode)
        with ckpt.preserve_rng():  # collecting or loading demos leaves the training RNG alone
            train_td, val_td = load_task_splits(data_factory or load_demo_splits, cfg.env,
                                                cfg.data)
        # the demonstrations move to the training device once, not per batch
        objective = BCObjective(cfg, policy, train_td.to(device), val_td.to(device),
                                env_factory=env_factory)
        # evaluation workers start once and serve every evaluation, then close (or on error)
        with EvalWorkers(enabled=cfg.eval.persistent_workers):
            with say_how_to_resume(run):  # Ctrl-C: one line naming the resume= to pass
                state = fit(cfg, objective, run, resume=mode == "resume", start_time=start)
            return finish(cfg, run, state, policy, env_factory, logger=objective.logger)
    finally:
        run.release()


def summary(cfg: BCConfig, state: TrainState, policy: torch.nn.Module, wall_s: float,
            run: RunDir, videos: list) -> dict[str, Any]:
    """What ``summary.json`` holds: best and last success rate, epoch of best, times, sizes."""
    trainable, total = count_parameters(policy)
    d = cfg.data
    tasks = ({"tasks": task_results(state.rows, cfg.env.tasks, state.best_epoch)}
             if len(cfg.env.tasks) > 1 else {})
    return {
        "task": cfg.env.task, "camera": cfg.env.camera,
        "encoder": cfg.policy.encoder.name, "backbone": cfg.policy.encoder.backbone,
        "best_success_rate": state.best_score, "best_epoch": state.best_epoch,
        "last_success_rate": state.last_score, "last_epoch": state.last_eval_epoch,
        "num_evals": state.num_evals,
        "epochs_completed": state.epoch, "steps": state.step,
        "wall_time_s": wall_s,
        "parameters_total": total, "parameters_trainable": trainable,
        "eval_episodes": cfg.eval.episodes,
        "eval_seeds": [cfg.eval.seed_start, cfg.eval.seed_start + cfg.eval.episodes - 1],
        "train_seed_start": d.train_seed_start, "val_seed_start": d.val_seed_start,
        "seed": cfg.seed, "world_size": distributed.current().world_size,
        "run_dir": str(run.root), "videos": [str(p.relative_to(run.root)) for p in videos],
        **tasks,
    }


def finish(cfg: BCConfig, run: RunDir, state: TrainState, policy: torch.nn.Module,
           env_factory: EnvFactory | None, logger: Any | None = None) -> dict[str, Any]:
    """The success-rate plot, ``summary.json``, then the videos (rank 0); returns the summary.

    The summary is written before the videos (and again with them): a video that fails (a
    full disk) loses no success rate. The plot and the videos also go to ``logger`` (wandb)
    when there is one.
    """
    info = distributed.current()
    result: dict[str, Any] = {}
    t0 = time.perf_counter()
    if info.is_main:
        plot_success_curve(state.rows, run.plot, title=f"{task_label(cfg.env)} ({cfg.env.camera})")
        result = summary(cfg, state, policy, state.elapsed_s + time.perf_counter() - t0, run, [])
        write_json_atomic(result, run.summary)
        try:
            videos = record_videos(policy, cfg.env, eval_seeds(cfg.eval)[: cfg.eval.videos],
                                   run.videos, stop_on_success=cfg.eval.stop_on_success,
                                   env_factory=env_factory)
        except OSError as err:  # a full disk: ENOSPC, or a broken ffmpeg pipe
            raise OSError(err.errno, f"writing the videos failed ({err}); the run's results "
                          f"are saved in {run.summary} and {run.metrics} (without videos). "
                          "Free space, or set eval.videos=0") from err
        log_media(logger, {M.PLOT_SUCCESS_RATE: run.plot,
                           **{f"{M.VIDEO_PREFIX}{p.relative_to(run.videos).with_suffix('')}": p
                              for p in videos}}, step=state.step)
        close_logger(logger)  # wandb: the run's files are complete when train() returns
        wall_s = state.elapsed_s + time.perf_counter() - t0
        result = summary(cfg, state, policy, wall_s, run, videos)
        write_json_atomic(result, run.summary)
    result = distributed.broadcast_object(result)
    distributed.barrier()
    return result
