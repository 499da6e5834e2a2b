"""The evaluation's worker envs: seed-tagged, batched in shared memory, named when they die.

* :class:`EpisodeSeedTag`: every worker env tags each episode with the layout seed it was
  assigned (``-1`` for a fast worker's surplus), which is how
  :func:`~lift3d_rl.training.evaluate.evaluate` counts exactly the assigned seeds;
* :class:`SharedMemoryParallelEnv`: TorchRL's ``ParallelEnv`` whose main process sleeps
  instead of spinning while its workers step, and whose workers never see a Ctrl-C;
* :func:`worker_failure`: the one-line :class:`EvalWorkerError` of a worker that was
  killed or crashed, instead of the pipe errors it leaves behind.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import sys
import threading
import time
from collections.abc import Sequence
from typing import Any

import torch
from tensordict import TensorDictBase
from torchrl.data import Unbounded
from torchrl.envs import EnvBase, ParallelEnv
from torchrl.envs.transforms import Transform, TransformedEnv

from lift3d_rl.config import EnvConfig
from lift3d_rl.runs.policy import EnvFactory
from lift3d_rl.training.eval_workers import EvalWorkerEnv

__all__ = ["EVAL_SEED", "EpisodeSeedTag", "EvalWorkerError", "SharedMemoryParallelEnv",
           "WorkerDied", "tagged_env", "worker_env", "worker_failure"]

EVAL_SEED = "eval_seed"  # (1,) int64: layout seed assigned to the episode, -1 = surplus


class EvalWorkerError(RuntimeError):
    """An evaluation env worker process stopped in the middle of an evaluation."""


class WorkerDied(RuntimeError):
    """Raised by :class:`SharedMemoryParallelEnv` when worker processes are gone."""

    def __init__(self, workers: list[str]) -> None:
        super().__init__(f"evaluation env {', '.join(workers)} died")
        self.workers = workers


def _describe_worker(i: int, proc: Any) -> str:
    return (f"worker {i} (pid {getattr(proc, 'pid', '?')}, exit code "
            f"{getattr(proc, 'exitcode', '?')})")


def _dead_workers(env: EnvBase) -> list[str]:
    """``"worker i (pid p, exit code c)"`` of each worker process of ``env`` that is gone."""
    base = env
    while isinstance(base, TransformedEnv):  # the policy's transforms
        base = base.base_env
    out = []  # (vars: a batched env forwards unknown attributes to its workers' envs)
    for i, proc in enumerate(vars(base).get("_workers") or []):
        try:
            if not proc.is_alive():
                out.append(_describe_worker(i, proc))
        except (AttributeError, ValueError):  # closed by the env's own shut-down
            continue
    return out


def worker_failure(env: EnvBase, err: BaseException, env_cfg: EnvConfig,
                    seeds: Sequence[int]) -> EvalWorkerError | None:
    """The one-line error of a dead worker behind ``err`` (``None``: no worker died)."""
    chain: list[BaseException] = []  # an error raised while shutting down hides the first
    cur: BaseException | None = err
    while cur is not None and len(chain) < 10:
        chain.append(cur)
        cur = cur.__cause__ or cur.__context__
    died = [w for e in chain if isinstance(e, WorkerDied) for w in e.workers]
    dead = died or _dead_workers(env)
    pipe = any(isinstance(e, EOFError | BrokenPipeError | ConnectionResetError) for e in chain)
    if not dead and not pipe:
        return None
    who = ", ".join(dead) or "a worker (its pipe closed)"
    return EvalWorkerError(
        f"evaluation env {who} stopped while evaluating task {env_cfg.task!r} on seeds "
        f"{seeds[0]}..{seeds[-1]}: it was killed (exit code -9: SIGKILL, often out of "
        "memory) or crashed (its own error is printed above). Nothing of this evaluation is "
        "counted; resume the run, or evaluate with fewer workers (eval.num_envs) or "
        "eval.parallel=false")


class EpisodeSeedTag(Transform):
    """Writes :data:`EVAL_SEED` = the seed of the worker's k-th episode (``-1`` past the list).

    Args:
        seeds: the seeds this (unbatched) env plays, in reset order.
    """

    def __init__(self, seeds: Sequence[int]) -> None:
        super().__init__(in_keys=[], out_keys=[EVAL_SEED])
        self.seeds = [int(s) for s in seeds]
        self._episode = -1

    def rewind(self) -> None:
        """Back to the state before the first reset (a reused worker, :mod:`eval_workers`)."""
        self._episode = -1

    def _current(self) -> torch.Tensor:
        k = self._episode
        return torch.tensor([self.seeds[k] if 0 <= k < len(self.seeds) else -1])

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase):
        self._episode += 1
        tensordict_reset.set(EVAL_SEED, self._current())
        return tensordict_reset

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase):
        next_tensordict.set(EVAL_SEED, self._current())
        return next_tensordict

    def transform_observation_spec(self, observation_spec):
        observation_spec[EVAL_SEED] = Unbounded(
            (*observation_spec.shape, 1), dtype=torch.int64, device=observation_spec.device
        )
        return observation_spec


class SharedMemoryParallelEnv(ParallelEnv):
    """``ParallelEnv`` whose main process sleeps, instead of spinning, while workers step.

    TorchRL's shared-memory path has the main process spin on the workers' "done" flags
    without pausing; that busy loop holds one core for the whole rollout. With as many
    workers as cores (16 on 16, or 2 on this 2-core machine) it takes a core from a
    worker, and the lock-step batch waits for the worker that shares it: measured here,
    ``ParallelEnv(2)`` ran at 0.39x of ``SerialEnv(2)``. This wait spins for a few
    microseconds (fast env steps), then sleeps with a backoff capped at
    :attr:`MAX_SLEEP_S` (0.2 ms: under 2 % of a 10-25 ms rendered step). Transport is
    unchanged: observations and actions stay in shared memory.
    """

    SPIN = 200  # flag checks before the first sleep
    MAX_SLEEP_S = 2e-4

    def _start_workers(self) -> None:
        """Start the workers with SIGINT blocked, so that they never see a Ctrl-C.

        A terminal sends Ctrl-C's SIGINT to its whole foreground process group, workers
        included; a worker then printed its own ``KeyboardInterrupt`` traceback (53-150
        lines each), most often while it was still importing (spawned workers start a
        fresh interpreter, so a handler set in the worker's env factory comes too late).
        A blocked signal mask survives fork and exec, so the workers start, and stay,
        deaf to SIGINT; the main process gets the ``KeyboardInterrupt`` and terminates
        them (:meth:`_shutdown_workers`). A Ctrl-C in the main process while the
        workers start is held until they have started, then raised as usual.
        """
        if threading.current_thread() is not threading.main_thread():
            return super()._start_workers()  # signal masks are per thread; rare path
        old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
        try:
            super()._start_workers()
        except BaseException:
            signal.pthread_sigmask(signal.SIG_SETMASK, old)
            self._terminate_workers()
            raise
        try:
            signal.pthread_sigmask(signal.SIG_SETMASK, old)  # a held Ctrl-C is raised here
        except KeyboardInterrupt:
            # the env may not be anyone's yet (specs read while it is being built), so
            # nobody else would close these workers
            self._terminate_workers()
            raise

    def _shutdown_workers(self) -> None:
        """Close the workers; while a Ctrl-C unwinds, terminate them instead.

        After an interrupted step the workers' pipes may be out of step with the main
        process: the polite "close" then waited its full timeout per worker and the
        workers died printing ``ConnectionResetError`` tracebacks. Terminated
        (SIGTERM, then SIGKILL after 2 s), they hold nothing worth keeping: an
        evaluation's results are the main process's.
        """
        if not _interrupted() or self.is_closed:
            return super()._shutdown_workers()
        self._terminate_workers()

    def _terminate_workers(self) -> None:
        """SIGTERM the workers (SIGKILL after 2 s) and release what refers to them."""
        if not hasattr(self, "_workers"):
            return
        for proc in self._workers:
            if proc.is_alive():
                proc.terminate()
        for proc in self._workers:
            proc.join(2.0)
            if proc.is_alive():
                proc.kill()
                proc.join(2.0)
        for channel in getattr(self, "parent_channels", []):
            channel.close()
        if self._use_buffers and hasattr(self, "shared_tensordicts"):
            del self.shared_tensordicts, self.shared_tensordict_parent
        del self._workers
        if hasattr(self, "parent_channels"):
            del self.parent_channels
        self._cuda_events = None
        self._events = None
        self.event = None


    def _wait_for_workers(self, workers_range) -> None:
        if not getattr(self, "_use_buffers", False):
            return super()._wait_for_workers(workers_range)  # pipe path already blocks
        flags, index = self._shm_done_flags, self._worker_indices
        workers = list(workers_range)
        start = last_check = time.monotonic()
        sleep, spins = 1e-5, 0
        while not all(flags[index[i]] for i in workers):
            spins += 1
            if spins <= self.SPIN:
                continue
            time.sleep(sleep)
            sleep = min(sleep * 2, self.MAX_SLEEP_S)
            now = time.monotonic()
            if now - last_check > 1.0:  # health checks, as the parent class does
                last_check = now
                dead = [_describe_worker(i, self._workers[i]) for i in workers
                        if not flags[index[i]] and not self._workers[i].is_alive()]
                if dead:
                    try:
                        self._shutdown_workers()
                    finally:
                        raise WorkerDied(dead)
                if now - start > self.BATCHED_PIPE_TIMEOUT:
                    raise RuntimeError(f"env workers did not finish a step within "
                                       f"{self.BATCHED_PIPE_TIMEOUT} s (BATCHED_PIPE_TIMEOUT)")
        for i in workers:
            flags[index[i]] = 0


def _interrupted() -> bool:
    """A ``KeyboardInterrupt`` is being handled (or caused the exception being handled)."""
    err = sys.exc_info()[1]
    for _ in range(32):
        if err is None:
            return False
        if isinstance(err, KeyboardInterrupt):
            return True
        err = err.__context__
    return False


def tagged_env(env_factory: EnvFactory, env_cfg: EnvConfig, seeds: Sequence[int]) -> EnvBase:
    """The env of one worker playing ``seeds``, its episodes tagged, rewindable
    (:mod:`~lift3d_rl.training.eval_workers`)."""
    env = env_factory(env_cfg, episode_seeds=list(seeds))
    return EvalWorkerEnv(env, EpisodeSeedTag(seeds), seeds)  # rewindable (eval_workers)


def worker_env(env_factory: EnvFactory, env_cfg: EnvConfig, seeds: Sequence[int]) -> EnvBase:
    """A ``ParallelEnv`` worker's env, built in the worker: one core's worth of threads.

    Each worker owns one core: torch runs one intra-op thread and Mesa's software
    rasterizer (llvmpipe, behind both EGL and OSMesa) renders in one thread
    (``LP_NUM_THREADS=1`` unless set). Left alone, every worker's llvmpipe starts one
    render thread per core and N workers fight over the cores with N x cores threads;
    the serial path keeps llvmpipe's threads, which speed up its one render at a time.
    """
    os.environ.setdefault("LP_NUM_THREADS", "1")  # read when the worker's GL context is made
    torch.set_num_threads(1)
    # Ctrl-C reaches every process of the terminal's group: the main process stops the
    # workers (closing its env); a worker of its own would only add a traceback. (Only in a
    # worker process: this function may also run in the main one, for the env's specs.)
    if multiprocessing.parent_process() is not None:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    return tagged_env(env_factory, env_cfg, seeds)
