"""The objective-agnostic training loop: epochs, evaluation schedule, checkpoints, logging.

An :class:`~lift3d_rl.training.objective.Objective` says *what* is trained (behaviour
cloning in :mod:`lift3d_rl.training.bc`, the stage-1 masked autoencoder in
:mod:`lift3d_rl.training.mae`): the model, its optimiser and scheduler, the training
samples, one gradient step, and an evaluation that returns metrics. :func:`fit` says
*how*: seeded shuffled mini-batches (:class:`~lift3d_rl.training.sampler.EpochSampler`,
sharded across DDP ranks), evaluation every ``objective.eval_every_epochs`` epochs and at
the end, ``best.pt`` when the objective's score improves, ``last.pt`` after every epoch (and every
``checkpoint_every_steps`` steps), ``metrics.csv`` and the logger, bit-exact resume.

Examples:
    >>> state = fit(cfg, objective, run)  # doctest: +SKIP
    >>> state.best_score, state.best_epoch  # doctest: +SKIP
"""

from __future__ import annotations

import dataclasses
import random
import time
from typing import Any

import numpy as np
import torch

from lift3d_rl import console
from lift3d_rl import metrics as M
from lift3d_rl.config import RunConfig
from lift3d_rl.runs import checkpoint as ckpt
from lift3d_rl.runs.checkpoint import stage1_problem
from lift3d_rl.runs.rundir import RunDir, write_config_yaml
from lift3d_rl.training import distributed
from lift3d_rl.training.claim import claim_run_dir
from lift3d_rl.training.device import static_batches
from lift3d_rl.training.distributed import DistInfo
from lift3d_rl.training.logger import MetricsCSV, log_media, log_metrics, make_logger, run_name
from lift3d_rl.training.objective import Objective
from lift3d_rl.training.resume_checks import check_config_matches, edited_config_note, resume_note
from lift3d_rl.training.sampler import EpochSampler


def seed_everything(seed: int) -> None:
    """Seed python, numpy and torch (all devices)."""
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)


def config_dict(cfg: Any) -> dict[str, Any]:
    """The config as plain data (what checkpoints and ``config.yaml`` store)."""
    return dataclasses.asdict(cfg)


def start_run(cfg: RunConfig) -> tuple[RunDir, str]:
    """Begin a run of any objective: DDP, the run directory, the resume check, threads, seed.

    Args:
        cfg: the run config (``device``, ``resume``, ``run_dir``, ``overwrite``,
            ``logger.exp_name``, ``torch_threads``, ``seed``).

    Returns:
        ``(run, mode)`` as :func:`~lift3d_rl.training.claim.claim_run_dir` returns them.
        For ``"finished"`` nothing else happens (the caller returns the run's summary);
        otherwise the directory is locked, and the caller releases it
        (``run.release()``, in a ``finally``) when the run ends.

    Raises:
        CheckpointMismatchError: a resumed run's config differs (the lock is released).
    """
    distributed.init_distributed(cfg.device)
    run, mode = claim_run_dir(cfg.resume, cfg.run_dir, cfg.overwrite, cfg.logger.exp_name)
    if mode == "finished":
        console.say(f"{run.root} is finished (summary.json); nothing to do")
        return run, mode
    if distributed.current().is_main:
        console.say(f"run directory {run.root}" + (" (resumed)" if mode == "resume" else ""))
    if mode == "resume":  # compare configs before any expensive work
        try:
            payload = ckpt.load_checkpoint(run.last)
            _check_same_stage(payload, run, cfg)
            saved = payload["config"]
            check_config_matches(saved, config_dict(cfg))
        except BaseException:
            run.release()
            raise
        note = resume_note(saved, config_dict(cfg))
        if note and distributed.current().is_main:
            print(note)
        if distributed.current().is_main:  # a hand-edited config.yaml does not win: say so
            if edited := edited_config_note(run, saved):
                print(edited, flush=True)
    if cfg.torch_threads is not None:
        torch.set_num_threads(cfg.torch_threads)
    seed_everything(cfg.seed)
    return run, mode


def _check_same_stage(payload: dict[str, Any], run: RunDir, cfg: RunConfig) -> None:
    """A BC resume of a stage-1 run (or the reverse) names the stages, not 100 config keys."""
    stage1_run, stage1_cfg = stage1_problem(payload, run.root, "") is not None, hasattr(
        cfg, "frames")
    if stage1_run and not stage1_cfg:
        raise ckpt.CheckpointMismatchError(
            stage1_problem(payload, run.root, f"resumed by a BC run (resume={run.root})"))
    if stage1_cfg and not stage1_run:
        raise ckpt.CheckpointMismatchError(
            f"resume={run.root} is a stage-2 (BC) run; recipes/pretrain_mae.py resumes "
            "stage-1 runs only (resume it with recipes/bc_metaworld.py)")


@dataclasses.dataclass
class TrainState:
    """Counters saved in checkpoints (plain data)."""

    epoch: int = 0  # completed epochs
    step: int = 0  # gradient steps so far
    step_in_epoch: int = 0  # steps done in the current (unfinished) epoch
    best_score: float = float("nan")  # best value of the objective's score so far
    best_epoch: int = -1
    last_score: float = float("nan")
    last_eval_epoch: int = -1
    num_evals: int = 0  # evaluations so far ("best" is the best of these many)
    elapsed_s: float = 0.0  # wall time of earlier parts of a resumed run
    logger_run_id: str | None = None  # wandb run id, reused on resume
    rows: list[dict[str, Any]] = dataclasses.field(default_factory=list)
    # sums of update()'s scalars over the steps done in the unfinished epoch, so that a
    # resumed epoch logs the mean of all its steps, as an uninterrupted run does
    epoch_sums: dict[str, float] = dataclasses.field(default_factory=dict)
    # the training row of an epoch whose evaluation had not finished when last.pt was
    # saved (it is saved before evaluating): a resumed run evaluates and records it first
    pending_row: dict[str, Any] | None = None

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> TrainState:
        return cls(**d)


class Timer:
    """``with timer: ...`` accumulates seconds in ``timer.seconds``."""

    def __init__(self) -> None:
        self.seconds = 0.0

    def __enter__(self) -> Timer:
        self._t = time.perf_counter()
        return self

    def __exit__(self, *exc: object) -> None:
        self.seconds += time.perf_counter() - self._t

    @property
    def running_s(self) -> float:
        """Seconds so far, including the ``with`` block still open."""
        return self.seconds + time.perf_counter() - self._t


def _restore(run: RunDir, cfg: RunConfig, objective: Objective) -> TrainState:
    payload = ckpt.load_checkpoint(run.last)
    check_config_matches(payload["config"], config_dict(cfg))
    ckpt.load_model_state(objective.model, payload["model"])
    objective.optimizer.load_state_dict(payload["optimizer"])
    if payload["scheduler"] is not None and objective.scheduler is not None:
        objective.scheduler.load_state_dict(payload["scheduler"])
    ckpt.set_rng_state(payload["rng"])
    return TrainState.from_dict(payload["counters"])


def _save(path, cfg: RunConfig, state: TrainState, objective: Objective,
          rng_state: dict[str, Any]) -> None:
    ckpt.save_checkpoint(path, model=objective.model, optimizer=objective.optimizer,
                         scheduler=objective.scheduler, config=config_dict(cfg),
                         counters=state.to_dict(), rng_state=rng_state,
                         extras=getattr(objective, "checkpoint_extras", None))


def _floats(sums: dict[str, Any]) -> dict[str, float]:
    """The loop's running sums (device scalars) as floats: one host sync."""
    return {k: float(v) for k, v in sums.items()}


def fit(cfg: RunConfig, objective: Objective, run: RunDir, *, resume: bool = False,
        start_time: float | None = None) -> TrainState:
    """Train ``objective`` for ``cfg.optim.epochs`` epochs (or ``cfg.optim.max_steps``).

    Args:
        cfg: the run config (``optim``, ``logger``, ``seed``, ``checkpoint_every_steps``).
        objective: what to train and how to evaluate it.
        run: the claimed run directory.
        resume: continue from ``run.last`` (config compared first).
        start_time: ``time.perf_counter()`` when the run started (default: now).

    Returns:
        The final counters (best/last score, epochs, steps, metric rows).
    """
    return _Fit(cfg, objective, run, resume=resume, start_time=start_time).run_epochs()


def _make_sampler(cfg: RunConfig, objective: Objective, info: DistInfo) -> Any:
    """The objective's own sampler (``make_sampler``, e.g. balanced per-task batches), else
    an :class:`EpochSampler` over its training samples."""
    make = getattr(objective, "make_sampler", None)
    if make is not None:
        return make(info)
    return EpochSampler(objective.train_data.batch_size[0], objective.batch_size, cfg.seed,
                        info, drop_last=static_batches(cfg))


@dataclasses.dataclass
class _EpochPass:
    """What one epoch's training pass measured."""

    sums: dict[str, float]  # sums of update()'s scalars (a resumed epoch's included)
    earlier: int  # steps in ``sums`` from before an interruption
    n_steps: int = 0
    n_samples: int = 0
    timer: Timer = dataclasses.field(default_factory=Timer)


class _Fit:
    """One run of :func:`fit`: its set-up, then per epoch train, row, evaluate, record."""

    def __init__(self, cfg: RunConfig, objective: Objective, run: RunDir, *, resume: bool,
                 start_time: float | None) -> None:
        self.cfg, self.objective, self.run = cfg, objective, run
        self.start = time.perf_counter() if start_time is None else start_time
        self.info = info = distributed.current()
        self.show = info.is_main
        self.sampler = _make_sampler(cfg, objective, info)
        self.state = state = _restore(run, cfg, objective) if resume else TrainState()
        self.elapsed_before = state.elapsed_s
        distributed.broadcast_module(objective.model)
        self.logger = (make_logger(cfg.logger, run.root, state.logger_run_id,
                                   config=config_dict(cfg), name=run_name(cfg))
                       if info.is_main else None)
        state.logger_run_id = getattr(getattr(self.logger, "experiment", None), "id", None)
        objective.logger = self.logger
        columns = (M.EPOCH, M.STEP, *dict.fromkeys((*M.LOOP_METRICS, *objective.metric_names)))
        self.csv = MetricsCSV(run.metrics, state.rows, columns=columns)
        if info.is_main:
            write_config_yaml(cfg, run.config)
        self.max_steps = (cfg.optim.max_steps if cfg.optim.max_steps is not None
                          else float("inf"))
        self.every = cfg.checkpoint_every_steps
        self.improved = False  # the last evaluation's score beat the best (best.pt due)

    def save(self, path: Any, rng_state: dict[str, Any]) -> None:
        _save(path, self.cfg, self.state, self.objective, rng_state)

    def run_epochs(self) -> TrainState:
        """The epochs from the state's count on; returns the final counters."""
        state, cfg = self.state, self.cfg
        # the bar counts completed epochs (a resumed run starts at its own count)
        self.bar = console.progress(desc="epochs", total=cfg.optim.epochs, unit="epoch",
                                    disable=not self.show)
        self.bar.update(state.epoch)
        if state.pending_row is not None:  # interrupted during that epoch's evaluation
            row, rng = dict(state.pending_row), ckpt.get_rng_state()  # last.pt restored both
            done = state.epoch >= cfg.optim.epochs or state.step >= self.max_steps
            self.record(row, self.evaluate(row, rng), rng)
            if done:
                self.bar.close()
                state.elapsed_s = self.elapsed_before + time.perf_counter() - self.start
                return state
        for epoch in range(state.epoch, cfg.optim.epochs):
            trained = self.train_epoch(epoch)
            distributed.broadcast_module(self.objective.model, buffers_only=True)
            if state.step_in_epoch >= self.sampler.steps_per_epoch:
                state.epoch, state.step_in_epoch = epoch + 1, 0
                self.bar.update()
            done = state.epoch >= cfg.optim.epochs or state.step >= self.max_steps
            row = self.epoch_row(trained)
            rng_after_training = ckpt.get_rng_state()
            media: dict[str, Any] = {}
            if done or (state.epoch > 0 and state.epoch % self.objective.eval_every_epochs == 0
                        and state.step_in_epoch == 0):
                # the epoch's training is kept before its evaluation: a Ctrl-C or a crash
                # there resumes with that evaluation, not with the epoch trained again
                self.save_before_evaluation(row, rng_after_training)
                media = self.evaluate(row, rng_after_training)
            self.record(row, media, rng_after_training)
            if done:
                break
        self.bar.close()
        state.elapsed_s = self.elapsed_before + time.perf_counter() - self.start
        return state

    def train_epoch(self, epoch: int) -> _EpochPass:
        """The gradient steps of ``epoch`` still to do (all, unless resumed mid-epoch)."""
        state = self.state
        # a resumed epoch continues the sums of its steps before the interruption
        sums: dict[str, Any] = dict(state.epoch_sums) if state.step_in_epoch else {}
        ep = _EpochPass(sums, earlier=state.step_in_epoch if sums else 0)
        steps_bar = console.progress(desc=f"epoch {epoch + 1}", unit="step", leave=False,
                                     total=self.sampler.steps_per_epoch - state.step_in_epoch,
                                     disable=not self.show)
        with ep.timer:
            for idx in self.sampler.batches(epoch, skip=state.step_in_epoch):
                out = self.objective.update(self.objective.train_data[idx], step=state.step)
                for k, v in out.items():  # summed on their device (float64, as floats
                    # would be): no host sync per step
                    sums[k] = sums.get(k, 0.0) + (v.detach().double() if torch.is_tensor(v)
                                                  else float(v))
                ep.n_steps += 1
                ep.n_samples += int(idx.shape[0])
                state.step += 1
                state.step_in_epoch += 1
                steps_bar.update()
                if not steps_bar.disable and (ep.n_steps % 10 == 0 or ep.n_steps < 10):
                    # the log interval: the one place in the loop that reads a step's loss
                    steps_bar.set_postfix(console.step_postfix(
                        float(sums.get("loss", float("nan"))) / ep.n_steps,
                        self.objective.optimizer.param_groups[0]["lr"],
                        ep.n_samples / max(ep.timer.running_s, 1e-9)),
                        refresh=ep.n_steps == 1)  # drawn at once, then at tqdm's pace
                if state.step >= self.max_steps:
                    break
                if self.every and state.step % self.every == 0:  # mid-epoch resume point
                    self.objective.check_finite()  # (every rank) no weights after a bad loss
                    if self.info.is_main:
                        self.save_mid_epoch(sums)
        steps_bar.close()
        self.objective.check_finite()  # the epoch's steps, before its metrics and checkpoints
        ep.sums = _floats(sums)
        return ep

    def save_mid_epoch(self, sums: dict[str, Any]) -> None:
        """``last.pt`` in the middle of an epoch (``checkpoint_every_steps``): a resume point."""
        self.state.elapsed_s = self.elapsed_before + time.perf_counter() - self.start
        self.state.epoch_sums = _floats(sums)
        self.save(self.run.last, ckpt.get_rng_state())

    def save_before_evaluation(self, row: dict[str, Any], rng_state: dict[str, Any]) -> None:
        """``last.pt`` with the epoch's training row pending (rank 0)."""
        self.state.elapsed_s = self.elapsed_before + time.perf_counter() - self.start
        self.state.pending_row = dict(row)
        try:
            if self.info.is_main:
                self.save(self.run.last, rng_state)
        finally:
            self.state.pending_row = None

    def epoch_row(self, ep: _EpochPass) -> dict[str, Any]:
        """The epoch's training metrics (means over all its steps), printed on rank 0."""
        state = self.state
        row: dict[str, Any] = {M.EPOCH: state.epoch, M.STEP: state.step,
                               M.TIME_EPOCH: ep.timer.seconds,
                               M.TRAIN_LR: self.objective.optimizer.param_groups[0]["lr"]}
        if ep.n_steps + ep.earlier:
            means = {k: v / (ep.n_steps + ep.earlier) for k, v in ep.sums.items()}
            if "loss" in means:
                means["loss"] = distributed.all_reduce_mean(means["loss"])
            row |= self.objective.train_metrics(means)
            if ep.n_steps:
                row[M.TIME_TRAIN_SAMPLES_PER_S] = (
                    ep.n_samples * self.info.world_size / ep.timer.seconds)
        # kept while the epoch is unfinished (max_steps reached mid-way), else reset
        state.epoch_sums = dict(ep.sums) if state.step_in_epoch else {}
        if self.show:
            console.say(console.epoch_line(row, self.cfg.optim.epochs))
        return row

    def evaluate(self, row: dict[str, Any], rng_after_training: dict[str, Any]
                 ) -> dict[str, Any]:
        """Evaluate into ``row``, keep ``best.pt`` if the score improved; returns the media."""
        state, objective = self.state, self.objective
        with ckpt.preserve_rng(), Timer() as eval_timer:
            results = objective.evaluate(state.epoch)
        row |= {k: v for k, v in results.items() if isinstance(v, int | float)}
        media = dict(results.get(M.MEDIA) or {})
        row[M.TIME_EVAL] = eval_timer.seconds
        state.last_score = float(results[objective.score_key])
        state.last_eval_epoch = state.epoch
        state.num_evals += 1
        self.improved = objective.improved(state.last_score, state.best_score)
        if self.improved:
            state.best_score, state.best_epoch = state.last_score, state.epoch
        short = objective.score_key.split("/")[-1]
        self.bar.set_postfix({short: f"{state.last_score:.3g}",
                              "best": f"{state.best_score:.3g}"})
        if self.show:
            console.say(console.eval_line(row, best=state.best_score,
                                          best_epoch=state.best_epoch,
                                          score_key=objective.score_key))
        return media

    def record(self, row: dict[str, Any], media: dict[str, Any],
               rng_after_training: dict[str, Any]) -> None:
        """The epoch's row into ``metrics.csv`` and the logger, then ``best.pt`` (if the
        evaluation improved) and ``last.pt`` (rank 0): the scores are on disk before any
        checkpoint (a full disk loses no success rate)."""
        state = self.state
        state.elapsed_s = self.elapsed_before + time.perf_counter() - self.start
        row[M.TIME_TOTAL] = state.elapsed_s
        improved, self.improved = self.improved, False
        if self.info.is_main:
            self.csv.append(row)
            log_metrics(self.logger, row, step=state.step)
            log_media(self.logger, media, step=state.step)
            state.rows = self.csv.rows
            if improved:
                self.save(self.run.best, rng_after_training)
            self.save(self.run.last, rng_after_training)
