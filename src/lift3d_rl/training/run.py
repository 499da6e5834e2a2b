"""``train(cfg)``: behaviour cloning with periodic collector-based evaluation.

This is the loop ``recipes/bc_metaworld.py`` runs, kept short and visible in the style of
TorchRL's sota-implementations: build everything with ``make_*``, then loop over epochs,
evaluate every ``eval.every_epochs`` epochs (and at the end), log, checkpoint.
"""

from __future__ import annotations

import functools
import time
from typing import Any

import torch
from tqdm.auto import tqdm

from lift3d_rl.training import distributed
from lift3d_rl.training import metrics as M
from lift3d_rl.training.bc import (
    BCUpdater,
    make_loss,
    make_optimizer,
    make_scheduler,
    validation_loss,
)
from lift3d_rl.training.checkpoint import get_rng_state, preserve_rng
from lift3d_rl.training.evaluate import EnvFactory, eval_seeds, evaluate
from lift3d_rl.training.logger import MetricsCSV, log_metrics, make_logger
from lift3d_rl.training.plots import plot_success_curve
from lift3d_rl.training.trainer import (
    DataFactory,
    EpochSampler,
    PolicyFactory,
    Timer,
    TrainState,
    as_bc_config,
    load_demo_splits,
    make_policy_default,
    resolve_run_dir,
    restore,
    save,
    seed_everything,
    summary,
    validate_config,
    write_config_yaml,
    write_json_atomic,
)
from lift3d_rl.training.video import record_videos


def train(cfg: Any, *, env_factory: EnvFactory | None = None,
          policy_factory: PolicyFactory | None = None,
          data_factory: DataFactory | None = None) -> dict[str, Any]:
    """Train a policy by behaviour cloning and evaluate it; returns the run summary.

    Args:
        cfg: a :class:`~lift3d_rl.config.BCConfig` (or a hydra ``DictConfig`` of it).
        env_factory: replaces ``lift3d_rl.envs.make_env`` (tests use a toy env).
        policy_factory: ``cfg -> policy``; default ``lift3d_rl.models.make_policy``.
        data_factory: ``(env_cfg, data_cfg) -> (train_td, val_td)``; default collects
            demos if missing, then loads both splits.

    Returns:
        The dict written to ``summary.json`` (best/last success rate, epoch of best, ...).
    """
    cfg = as_bc_config(cfg)
    validate_config(cfg)
    start = time.perf_counter()
    info = distributed.init_distributed(cfg.device)
    run = resolve_run_dir(cfg)
    if cfg.torch_threads is not None:
        torch.set_num_threads(cfg.torch_threads)
    seed_everything(cfg.seed)
    policy = (policy_factory or functools.partial(make_policy_default, env_factory=env_factory))(
        cfg).to(cfg.device)  # fail fast; sizes from the env's specs
    with preserve_rng():  # collecting or loading demos leaves the training RNG alone
        train_td, val_td = (data_factory or load_demo_splits)(cfg.env, cfg.data)
    loss = make_loss(policy)
    optimizer = make_optimizer(cfg.optim, policy.parameters())
    sampler = EpochSampler(train_td.batch_size[0], cfg.optim.batch_size, cfg.seed, info)
    scheduler = make_scheduler(cfg.optim, optimizer, cfg.optim.epochs * sampler.steps_per_epoch)
    update = BCUpdater(loss, optimizer, scheduler, cfg.optim.grad_clip)
    state = restore(run, cfg, policy, optimizer, scheduler) if cfg.resume else TrainState()
    elapsed_before = state.elapsed_s
    distributed.broadcast_module(policy)
    logger = make_logger(cfg.logger, run.root, state.logger_run_id) if info.is_main else None
    state.logger_run_id = getattr(getattr(logger, "experiment", None), "id", None)
    csv = MetricsCSV(run.metrics, state.rows)
    if info.is_main:
        write_config_yaml(cfg, run.config)
    max_steps = cfg.optim.max_steps if cfg.optim.max_steps is not None else float("inf")
    every = cfg.checkpoint_every_steps
    train_td, val_td = train_td.to(cfg.device), val_td.to(cfg.device)

    bar = tqdm(range(state.epoch, cfg.optim.epochs), desc="epochs", disable=not info.is_main)
    for epoch in bar:
        losses, norms, timer = [], [], Timer()
        with timer:
            for idx in tqdm(sampler.batches(epoch, skip=state.step_in_epoch), desc="steps",
                            total=sampler.steps_per_epoch - state.step_in_epoch, leave=False,
                            disable=not info.is_main):
                out = update(train_td[idx], step=state.step)
                losses.append(out["loss"].item())
                norms.append(out["grad_norm"].item())
                state.step += 1
                state.step_in_epoch += 1
                if state.step >= max_steps:
                    break
                if every and state.step % every == 0 and info.is_main:  # mid-epoch resume point
                    state.elapsed_s = elapsed_before + time.perf_counter() - start
                    save(run.last, cfg, state, policy, optimizer, scheduler, get_rng_state())
        distributed.broadcast_module(policy, buffers_only=True)
        if state.step_in_epoch >= sampler.steps_per_epoch:
            state.epoch, state.step_in_epoch = epoch + 1, 0
        done = state.epoch >= cfg.optim.epochs or state.step >= max_steps
        row = {M.EPOCH: state.epoch, M.STEP: state.step, M.TIME_EPOCH: timer.seconds,
               M.TRAIN_LR: optimizer.param_groups[0]["lr"]}
        if losses:
            row |= {M.TRAIN_LOSS: distributed.all_reduce_mean(sum(losses) / len(losses)),
                    M.TRAIN_GRAD_NORM: sum(norms) / len(norms),
                    M.TIME_TRAIN_SAMPLES_PER_S:
                        len(losses) * cfg.optim.batch_size * info.world_size / timer.seconds}
        rng_after_training = get_rng_state()
        if done or (state.epoch > 0 and state.epoch % cfg.eval.every_epochs == 0
                    and state.step_in_epoch == 0):
            with preserve_rng(), Timer() as eval_timer:
                results = evaluate(policy, cfg.env, cfg.eval, env_factory=env_factory)
                row[M.VAL_LOSS] = validation_loss(loss, val_td, cfg.optim.batch_size)
            row |= {k: v for k, v in results.items() if k != "episodes"}
            row[M.TIME_EVAL] = eval_timer.seconds
            state.last_success_rate = results[M.EVAL_SUCCESS_RATE]
            state.last_eval_epoch = state.epoch
            if state.last_success_rate > state.best_success_rate:
                state.best_success_rate, state.best_epoch = state.last_success_rate, state.epoch
                if info.is_main:
                    save(run.best, cfg, state, policy, optimizer, scheduler, rng_after_training)
            bar.set_postfix(success=f"{state.last_success_rate:.2f}")
        state.elapsed_s = elapsed_before + time.perf_counter() - start
        row[M.TIME_TOTAL] = state.elapsed_s
        if info.is_main:
            csv.append(row)
            log_metrics(logger, row, step=state.step)
            state.rows = csv.rows
            save(run.last, cfg, state, policy, optimizer, scheduler, rng_after_training)
        if done:
            break
    state.elapsed_s = elapsed_before + time.perf_counter() - start
    return finish(cfg, run, state, policy, env_factory)


def finish(cfg, run, state: TrainState, policy, env_factory: EnvFactory | None) -> dict[str, Any]:
    """Videos, the success-rate plot and ``summary.json`` (rank 0); returns the summary."""
    info = distributed.current()
    result: dict[str, Any] = {}
    t0 = time.perf_counter()
    if info.is_main:
        videos = record_videos(policy, cfg.env, eval_seeds(cfg.eval)[: cfg.eval.videos],
                               run.videos, stop_on_success=cfg.eval.stop_on_success,
                               env_factory=env_factory)
        plot_success_curve(state.rows, run.plot, title=f"{cfg.env.task} ({cfg.env.camera})")
        wall_s = state.elapsed_s + time.perf_counter() - t0
        result = summary(cfg, state, policy, wall_s, run, videos)
        write_json_atomic(result, run.summary)
    result = distributed.broadcast_object(result)
    distributed.barrier()
    return result
