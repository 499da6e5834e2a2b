"""Every metric name the training loop logs, in one place.

Loggers, the metrics CSV, the success-rate plot and ``summary.json`` all read these
constants, so a dashboard name is spelled exactly once. Plain strings on the ground floor
(no imports), so the console, the reporting tables and the trainers all read them without
importing :mod:`lift3d_rl.training`.
"""

from __future__ import annotations

TRAIN_LOSS = "train/loss"  # mean BC loss over the epoch's steps (MSE on the action)
TRAIN_GRAD_NORM = "train/grad_norm"  # mean total gradient norm (before clipping)
TRAIN_LR = "train/lr"  # learning rate at the end of the epoch
VAL_LOSS = "val/loss"  # BC loss on the held-out demonstrations
EVAL_SUCCESS_RATE = "eval/success_rate"  # fraction of evaluation episodes with any success
EVAL_EPISODE_RETURN = "eval/episode_return"  # mean undiscounted return per episode
EVAL_EPISODE_LENGTH = "eval/episode_length"  # mean steps per episode (ends at first success)
EVAL_NUM_EPISODES = "eval/num_episodes"  # episodes counted
EVAL_ENV_STEPS_PER_S = "eval/env_steps_per_s"  # rollout throughput (env start-up excluded)
TIME_EPOCH = "time/epoch_s"  # wall time of the training part of the epoch
TIME_EVAL = "time/eval_s"  # wall time of one evaluation (rollouts + validation loss)
TIME_TOTAL = "time/total_s"  # wall time since the run (or its first part) started
TIME_TRAIN_SAMPLES_PER_S = "time/train_samples_per_s"  # training throughput of the epoch

# Pictures (not metrics: never in metrics.csv); an objective's evaluate() may return them
# under MEDIA as {name: picture} and the loop hands them to the logger (wandb).
MEDIA = "media"
EVAL_POINT_CLOUD = "eval/point_cloud"  # (N, 3) the policy's input half-way through an episode
EVAL_RECONSTRUCTIONS = "eval/reconstructions"  # stage 1: reconstructions.png of this evaluation
PLOT_SUCCESS_RATE = "plots/success_rate"  # success_rate.png
VIDEO_PREFIX = "videos/"  # videos/seed_<s>: the final evaluation's videos

EPOCH = "epoch"  # counters written next to the metrics
STEP = "step"

# What the generic loop (``training/loop.py``) writes for every objective: the training
# part, then the timings.
TRAIN_METRICS: tuple[str, ...] = (TRAIN_LOSS, TRAIN_GRAD_NORM, TRAIN_LR)
TIME_METRICS: tuple[str, ...] = (TIME_EPOCH, TIME_EVAL, TIME_TOTAL, TIME_TRAIN_SAMPLES_PER_S)
LOOP_METRICS: tuple[str, ...] = TRAIN_METRICS + TIME_METRICS

# What behaviour cloning adds.
BC_METRICS: tuple[str, ...] = (
    VAL_LOSS,
    EVAL_SUCCESS_RATE,
    EVAL_EPISODE_RETURN,
    EVAL_EPISODE_LENGTH,
    EVAL_NUM_EPISODES,
    EVAL_ENV_STEPS_PER_S,
)

# What the stage-1 masked autoencoder adds (train/loss is the weighted sum of the two).
TRAIN_LOSS_RECON = "train/loss_recon"  # L1 reconstruction of the masked patches' target
TRAIN_LOSS_DISTILL = "train/loss_distill"  # L1 of adapted vs frozen encoder tokens
VAL_LOSS_RECON = "val/loss_recon"  # the same on held-out frames (fixed masks)
VAL_LOSS_DISTILL = "val/loss_distill"
VAL_AFFORDANCE_FRACTION = "val/affordance_fraction"  # affordance patches / all patches
MAE_METRICS: tuple[str, ...] = (
    TRAIN_LOSS_RECON,
    TRAIN_LOSS_DISTILL,
    VAL_LOSS,
    VAL_LOSS_RECON,
    VAL_LOSS_DISTILL,
    VAL_AFFORDANCE_FRACTION,
)

ALL_METRICS: tuple[str, ...] = TRAIN_METRICS + BC_METRICS + TIME_METRICS

# A multi-task run (``env.task=[reach,assembly]``) also logs these per task, as
# ``eval/<task>/success_rate`` etc.; ``eval/success_rate`` is then the mean over the tasks.
PER_TASK_METRICS: tuple[str, ...] = (
    EVAL_SUCCESS_RATE,
    EVAL_EPISODE_RETURN,
    EVAL_EPISODE_LENGTH,
    EVAL_NUM_EPISODES,
)


def task_metric(task: str, name: str) -> str:
    """``eval/success_rate`` of ``task``: ``eval/<task>/success_rate``."""
    group, _, leaf = name.partition("/")
    return f"{group}/{task}/{leaf}"


def task_metric_names(tasks: list[str] | tuple[str, ...]) -> tuple[str, ...]:
    """Every per-task metric name of a multi-task run, task by task."""
    return tuple(task_metric(t, n) for t in tasks for n in PER_TASK_METRICS)
