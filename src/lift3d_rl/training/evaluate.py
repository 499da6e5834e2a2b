"""Policy evaluation on fixed, seeded layouts: TorchRL collector over batched envs, or a loop.

An episode is a success if ``("next", "success")`` is true at any step; with
``eval.stop_on_success`` the env terminates it at that step. Seeds are assigned to
workers up front (worker ``i`` plays ``seeds[i::num_envs]`` in order), and every worker
env tags each episode with the seed it was assigned
(:class:`~lift3d_rl.training.eval_envs.EpisodeSeedTag`), so the
count covers *exactly* the assigned seeds whatever order episodes complete in: a fast
worker's surplus episodes (which would otherwise over-represent short, successful
episodes) carry the tag ``-1`` and are dropped.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import time
from collections.abc import Sequence
from typing import Any

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.envs import EnvBase, ExplorationType, ParallelEnv, SerialEnv, set_exploration_type

from lift3d_rl import console, keys
from lift3d_rl import metrics as M
from lift3d_rl.config import EnvConfig, EvalConfig, ResolvedEnvConfig
from lift3d_rl.envs import make_env
from lift3d_rl.envs.perturb import active_factors, describe, perturbed_factory
from lift3d_rl.envs.suite import resolve_env_config
from lift3d_rl.envs.task_list import task_configs
from lift3d_rl.runs.policy import EnvFactory
from lift3d_rl.threads import torch_threads
from lift3d_rl.training import distributed, eval_workers
from lift3d_rl.training.device import policy_device
from lift3d_rl.training.eval_envs import (
    EVAL_SEED,
    EvalWorkerError,
    SharedMemoryParallelEnv,
    tagged_env,
    worker_env,
    worker_failure,
)

EVAL_MODES = ("collector", "loop")


def default_env_factory() -> EnvFactory:
    """``lift3d_rl.envs.make_env``, the evaluation env factory when none is given."""
    return make_env


def eval_seeds(cfg: EvalConfig) -> list[int]:
    """The evaluation layout seeds: ``seed_start, seed_start + 1, ...`` (``episodes`` of them)."""
    if cfg.episodes < 1:
        raise ValueError(f"eval.episodes must be >= 1; got {cfg.episodes}")
    return list(range(cfg.seed_start, cfg.seed_start + cfg.episodes))


def make_eval_env(env_cfg: EnvConfig, cfg: EvalConfig, seeds: Sequence[int],
                  env_factory: EnvFactory | None = None) -> EnvBase:
    """``SerialEnv``/``ParallelEnv`` of ``min(num_envs, len(seeds))`` tagged workers.

    Worker ``i`` plays ``seeds[i::n]``; one worker gives the plain env (no batching).
    ``ParallelEnv`` workers are separate processes exchanging TensorDicts through shared
    memory (the policy runs once per step on the stacked observations of all workers, in
    this process, on the policy's device); each worker uses one core
    (:func:`~lift3d_rl.training.eval_envs.worker_env`).
    """
    factory = env_factory or default_env_factory()
    perturb = getattr(cfg, "perturb", None)
    if perturb is not None:  # eval.perturb: the factory's envs get the scene perturbations
        factory = perturbed_factory(factory, perturb)
    env_cfg = dataclasses.replace(env_cfg, terminate_on_success=cfg.stop_on_success)
    n = max(1, min(cfg.num_envs, len(seeds)))
    build = worker_env if cfg.parallel and n > 1 else tagged_env
    makers = [functools.partial(build, factory, env_cfg, list(seeds[i::n])) for i in range(n)]
    if n == 1:
        return makers[0]()
    if cfg.parallel:
        # eval workers hold no state: 3 s to exit cleanly, then they are terminated
        return SharedMemoryParallelEnv(n, makers, shared_memory=True, num_sub_threads=1,
                                       shutdown_timeout=3.0)
    return SerialEnv(n, makers)


def with_policy_transforms(env: EnvBase, policy: Any) -> EnvBase:
    """``env`` plus the transforms ``policy`` declares in ``policy.env_transforms()``.

    A policy that conditions on more than the current observation (DP3: an observation
    history and ``is_init``) says what it needs; other policies leave ``env`` unchanged.
    """
    make = getattr(policy, "env_transforms", None)
    if make is None:
        return env
    for transform in make():
        env = env.append_transform(transform)
    return env


def _episodes_from_padded(batch: TensorDictBase) -> list[dict[str, Any]]:
    """Per-trajectory records from a ``(N, T)`` padded collector batch."""
    mask = batch.get(("collector", "mask"))
    succ = batch.get(("next", keys.SUCCESS)).reshape(mask.shape) & mask
    reward = batch.get(("next", "reward"), None)
    ret = ((reward.reshape(mask.shape) * mask).sum(-1) if reward is not None
           else torch.zeros(mask.shape[0]))
    seed = batch.get(EVAL_SEED)[:, 0].reshape(-1)
    if keys.SEED in batch.keys():
        env_seed = batch.get(keys.SEED)[:, 0].reshape(-1)
        tagged = seed >= 0
        if not torch.equal(env_seed[tagged], seed[tagged]):
            raise RuntimeError(
                f"evaluation seed bookkeeping is off: env seeds {env_seed[tagged].tolist()} vs "
                f"assigned {seed[tagged].tolist()}"
            )
    return [
        {"seed": int(seed[i]), "success": bool(succ[i].any()), "return": float(ret[i]),
         "length": int(mask[i].sum())}
        for i in range(mask.shape[0])
    ]


def _middle_cloud(batch: TensorDictBase, i: int) -> torch.Tensor | None:
    """The point cloud the policy saw half-way through trajectory ``i`` of a padded batch."""
    if keys.POINT_CLOUD not in batch.keys():
        return None
    length = int(batch.get(("collector", "mask"))[i].sum())
    return batch.get(keys.POINT_CLOUD)[i, max(length - 1, 0) // 2].detach().cpu().clone()


def _collect(env: EnvBase, policy: TensorDictModuleBase, seeds: Sequence[int],
             max_steps: int, keep_env: bool = False
             ) -> tuple[list[dict[str, Any]], float, torch.Tensor | None]:
    from torchrl.collectors import Collector

    start = time.perf_counter()
    n_envs = env.batch_size.numel() if env.batch_size else 1
    wanted = {int(s) for s in seeds}
    found: dict[int, dict[str, Any]] = {}
    sample = None
    # The env (and its workers) stay on the CPU; the policy may sit on a GPU: the
    # collector moves each step's stacked observations there and the actions back.
    collector = Collector(
        env, policy, frames_per_batch=n_envs * max_steps, total_frames=-1,
        trajs_per_batch=n_envs, traj_format="padded",
        exploration_type=ExplorationType.DETERMINISTIC, auto_register_policy_transforms=False,
        policy_device=policy_device(policy), env_device=env.device, storing_device=env.device,
    )
    bar = console.progress(total=len(wanted), desc="eval episodes", leave=False, unit="ep",
                           disable=not distributed.current().is_main)
    try:
        # Each batch holds n_envs complete episodes; a fast worker's surplus is tagged -1.
        # Workers step in lockstep, so all assigned episodes end within
        # len(wanted) * max_steps steps, i.e. at most that many batches (a safety net).
        for _ in range(len(wanted) * max_steps + 1):
            batch = collector.next()
            for i, ep in enumerate(_episodes_from_padded(batch)):
                if ep["seed"] in wanted and ep["seed"] not in found:
                    found[ep["seed"]] = ep
                    if sample is None:
                        sample = _middle_cloud(batch, i)
                    bar.update()
            if len(found) == len(wanted):
                break
        else:
            raise RuntimeError(f"evaluation never played seeds {sorted(wanted - set(found))}")
        elapsed = time.perf_counter() - start  # rollouts, not the workers' shut-down
    finally:
        bar.close()
        collector.shutdown(close_env=not keep_env)  # a pooled env stays open
    return [found[int(s)] for s in seeds], elapsed, sample


def _loop(env: EnvBase, policy: TensorDictModuleBase, seeds: Sequence[int],
          max_steps: int) -> tuple[list[dict[str, Any]], float, torch.Tensor | None]:
    start = time.perf_counter()
    out = []
    sample = None
    for _ in console.progress(seeds, desc="eval episodes", leave=False, unit="ep",
                              disable=not distributed.current().is_main):
        # the env's episode_seeds order fixes the layout; the tag reports it
        td = env.rollout(max_steps, policy, auto_reset=True, break_when_any_done=True,
                         auto_cast_to_device=True)  # observations to the policy's device
        td = td.unsqueeze(0)
        td.set(("collector", "mask"), torch.ones(td.shape, dtype=torch.bool))
        out.extend(_episodes_from_padded(td))
        if sample is None:
            sample = _middle_cloud(td, 0)
    return out, time.perf_counter() - start, sample


def evaluate(policy: TensorDictModuleBase, env_cfg: EnvConfig, cfg: EvalConfig, *,
             seeds: Sequence[int] | None = None, env_factory: EnvFactory | None = None,
             split_across_ranks: bool = True,
             point_cloud_sample: bool = False) -> dict[str, Any]:
    """Play one episode per seed and report success rate, return and length.

    Runs under ``torch.no_grad()``, deterministic exploration and ``policy.eval()``. Under
    ``torchrun`` rank ``r`` plays ``seeds[r::world_size]`` and the results are gathered.

    Args:
        policy: reads the env's observation keys, writes ``action``.
        env_cfg: the environment (``terminate_on_success`` is taken from ``cfg``).
        cfg: ``episodes``, ``seed_start``, ``num_envs``, ``parallel``, ``mode``,
            ``stop_on_success``.
        seeds: overrides :func:`eval_seeds` (e.g. a known subset in tests).
        env_factory: ``make_env``-like callable ``(env_cfg, *, episode_seeds) -> env``.
        split_across_ranks: share the seeds between DDP ranks.
        point_cloud_sample: also return, under ``"media"``, the cloud the policy saw
            half-way through the first episode (``{"eval/point_cloud": (N, 3)}``, this
            rank's; for the logger's 3D view).

    Returns:
        ``{eval/success_rate, eval/episode_return, eval/episode_length, eval/num_episodes,
        eval/env_steps_per_s, "episodes": [{"seed", "success", "return", "length"}, ...]}``.
        For a task list (``env_cfg.task``): the per-task results and their mean
        (:func:`evaluate_tasks`).
    """
    if len(env_cfg.tasks) > 1:  # one policy, several tasks: per-task results and their mean
        return evaluate_tasks(policy, env_cfg, cfg, seeds=seeds, env_factory=env_factory,
                              split_across_ranks=split_across_ranks,
                              point_cloud_sample=point_cloud_sample)
    env_cfg = resolve_env_config(env_cfg)  # the task's horizon
    mode = getattr(cfg, "mode", "collector")
    if mode not in EVAL_MODES:
        raise ValueError(f"unknown eval.mode {mode!r}; expected one of {EVAL_MODES}")
    seeds = list(eval_seeds(cfg) if seeds is None else seeds)
    info = distributed.current()
    mine = seeds[info.rank :: info.world_size] if split_across_ranks else seeds
    episodes: list[dict[str, Any]] = []
    elapsed, sample = 0.0, None
    if mine:
        episodes, elapsed, sample = _play(policy, env_cfg, cfg, mine, mode, env_factory)
    if split_across_ranks:
        gathered = distributed.gather_objects((episodes, elapsed))
        episodes = sorted((e for part, _ in gathered for e in part), key=lambda e: e["seed"])
        elapsed = max(t for _, t in gathered)
    out = summarize(episodes, elapsed)
    if getattr(cfg, "perturb", None) is not None:
        if active_factors(cfg.perturb):
            out["perturbation"] = describe(cfg.perturb)
    if point_cloud_sample and sample is not None:
        out[M.MEDIA] = {M.EVAL_POINT_CLOUD: sample}
    return out


def _play(policy: TensorDictModuleBase, env_cfg: ResolvedEnvConfig, cfg: EvalConfig,
          seeds: Sequence[int], mode: str, env_factory: EnvFactory | None
          ) -> tuple[list[dict[str, Any]], float, torch.Tensor | None]:
    """This rank's episodes on ``seeds``: ``(episodes, rollout seconds, a cloud or None)``.

    The env comes from the run's worker pool when there is one (and stays there), else it
    is built and closed here; a dead worker is one :class:`EvalWorkerError`, its env not
    kept. The policy is in eval mode meanwhile, and back in its own mode after.
    """
    was_training = policy.training
    policy.eval()
    ecfg = cfg if mode == "collector" else dataclasses.replace(cfg, num_envs=1)
    pool = eval_workers.active()  # a run's persistent workers, if any

    def build() -> EnvBase:
        return with_policy_transforms(make_eval_env(env_cfg, ecfg, seeds, env_factory), policy)

    env = (pool.acquire(eval_workers.env_key(env_cfg, ecfg, seeds, env_factory, policy), build)
           if pool is not None else build())
    keep = pool is not None and pool.holds(env)
    failure: EvalWorkerError | None = None
    try:
        if isinstance(env, ParallelEnv) and env.is_closed:
            env.start()  # spawn the workers now: their start-up is not rollout time
        with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
            with torch_threads(cfg.torch_threads):  # timed inside: rollouts only
                try:
                    if mode == "collector":
                        return _collect(env, policy, seeds, env_cfg.max_episode_steps,
                                        keep_env=keep)
                    return _loop(env, policy, seeds, env_cfg.max_episode_steps)
                except (EOFError, OSError, RuntimeError) as err:
                    if (failure := worker_failure(env, err, env_cfg, seeds)) is None:
                        raise
    finally:
        try:
            if failure is not None and pool is not None:
                pool.discard(env)  # a dead worker's env is not kept
            elif not keep or failure is not None:
                env.close(raise_if_closed=False)  # the collector may have closed it
        except (RuntimeError, ValueError, OSError):
            if failure is None:
                raise  # (with a dead worker the closing fails too: say why it died)
        policy.train(was_training)
    assert failure is not None  # reached only when a worker failed (else returned or raised)
    raise failure from None


def summarize(episodes: list[dict[str, Any]], elapsed: float) -> dict[str, Any]:
    """Metric dict (names from :mod:`metrics`) from per-episode records."""
    n = len(episodes)
    steps = sum(e["length"] for e in episodes)
    return {
        M.EVAL_SUCCESS_RATE: sum(e["success"] for e in episodes) / max(n, 1),
        M.EVAL_EPISODE_RETURN: sum(e["return"] for e in episodes) / max(n, 1),
        M.EVAL_EPISODE_LENGTH: steps / max(n, 1),
        M.EVAL_NUM_EPISODES: n,
        M.EVAL_ENV_STEPS_PER_S: steps / elapsed if elapsed > 0 else float("nan"),
        "episodes": episodes,
    }


def evaluate_tasks(policy: TensorDictModuleBase, env_cfg: EnvConfig, cfg: EvalConfig, *,
                   seeds: Sequence[int] | None = None, env_factory: EnvFactory | None = None,
                   split_across_ranks: bool = True,
                   point_cloud_sample: bool = False) -> dict[str, Any]:
    """:func:`evaluate` on every task of ``env_cfg``.

    Every task plays the same seeds (``seeds``, default ``eval.episodes`` of them from
    ``eval.seed_start``) on its own horizon; ``split_across_ranks`` as for ``evaluate``;
    ``point_cloud_sample``: one cloud per task under ``"media"``
    (``eval/point_cloud/<task>``).

    Returns:
        ``eval/<task>/{success_rate, episode_return, episode_length, num_episodes}`` per
        task; ``eval/success_rate``: the mean of the tasks' success rates;
        ``eval/episode_return`` / ``episode_length``: means over all episodes;
        ``eval/num_episodes``: all episodes; ``eval/env_steps_per_s``: over all rollouts;
        ``episodes``: every episode record, with its ``task``.
    """
    out: dict[str, Any] = {}
    episodes: list[dict[str, Any]] = []
    rates, seconds = [], 0.0
    for task_cfg in task_configs(env_cfg):
        r = evaluate(policy, task_cfg, cfg, seeds=seeds, env_factory=env_factory,
                     split_across_ranks=split_across_ranks,
                     point_cloud_sample=point_cloud_sample)
        for name, item in (r.get(M.MEDIA) or {}).items():
            out.setdefault(M.MEDIA, {})[f"{name}/{task_cfg.task}"] = item
        for name in M.PER_TASK_METRICS:
            out[M.task_metric(task_cfg.task, name)] = r[name]
        rates.append(r[M.EVAL_SUCCESS_RATE])
        episodes += [{**e, "task": task_cfg.task} for e in r["episodes"]]
        n = sum(e["length"] for e in r["episodes"])
        sps = r[M.EVAL_ENV_STEPS_PER_S]
        seconds += n / sps if sps and math.isfinite(sps) else 0.0
    out |= summarize(episodes, seconds)  # pooled over all tasks' episodes
    out[M.EVAL_SUCCESS_RATE] = sum(rates) / len(rates)  # the mean of the tasks' rates
    return out
