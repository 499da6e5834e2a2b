"""Roll out the scripted expert through the TorchRL env stack and store the demos.

Demos go through exactly the env (and transforms) the policy sees at evaluation, one
seeded episode at a time on a single env, so every episode is reproducible from its
recorded layout seed and the same configuration yields a byte-identical dataset.

What a stored step holds (batch_size ``[T_total]``, episodes concatenated):

* every root key the env emits at step t (``privileged_state``, ``robot_state``,
  ``point_cloud``, ``num_valid_points``, optional ``point_rgb``, ...), except ``depth``
  and ``pixels`` unless ``data.store_depth`` / ``data.store_pixels`` ask for them, and
  ``language_instruction`` (stored once, as ``metadata["language_instruction"]``);
* ``action``: the action the env executed, i.e. the scripted expert's action clipped to
  the action bounds [-1, 1] (the raw expert reaches about +-2);
* ``episode``, ``seed`` (layout seed) and ``step_count`` (step index), all (1,) int64;
* ``("next", k)`` for ``reward``, ``done``, ``terminated``, ``truncated``, ``success``.
  The ``("next", <observation>)`` copies are not stored (they duplicate step t+1 and
  would double the size on disk); the last step's next observation is dropped with them.
"""

from __future__ import annotations

import logging
from pathlib import Path

import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModuleBase
from torchrl.envs import EnvBase

from lift3d_rl import console, keys
from lift3d_rl.config import DataConfig, EnvConfig, ResolvedEnvConfig
from lift3d_rl.data.demos.expert import make_expert
from lift3d_rl.data.episodes import (
    SplitResult,
    collection_env_cfg,
    dataset_metadata,
    estimated_nbytes,
    format_episode,
)
from lift3d_rl.data.signature import dataset_dir
from lift3d_rl.data.storage import (
    DatasetError,
    read_metadata,
    reuse_complete,
    write_dataset,
)
from lift3d_rl.disk import check_free_space
from lift3d_rl.envs.metaworld import STALE_RESET_TASKS
from lift3d_rl.envs.suite import get_suite, make_env, resolve_env_config
from lift3d_rl.threads import torch_threads

__all__ = [
    "SplitResult",
    "collect_episode",
    "collect_scripted_demos",
    "collect_split",
    "collection_env_cfg",
    "dataset_metadata",
    "format_episode",
]

log = logging.getLogger(__name__)


def _short_horizon_hint(env_cfg: ResolvedEnvConfig) -> str:
    """A hint when ``env.max_episode_steps`` is below the task's own horizon, else ``""``."""
    try:
        default = get_suite(env_cfg.suite).task_defaults(env_cfg.task).get("max_episode_steps")
    except (ValueError, TypeError):
        return ""
    if not isinstance(default, int) or env_cfg.max_episode_steps >= default:
        return ""
    return (f" More likely, the horizon is the cause: env.max_episode_steps="
            f"{env_cfg.max_episode_steps} is shorter than the task's {default} steps, too few "
            "for the expert to finish; raise it (or leave it unset for the task's default).")


def collect_episode(
    env: EnvBase,
    expert: TensorDictModuleBase,
    seed: int,
    *,
    max_steps: int,
    episode: int = 0,
    store_depth: bool = False,
    store_pixels: bool = False,
) -> TensorDict:
    """Roll out one seeded episode and format it as stored demo steps.

    Args:
        env: unbatched TorchRL env following the lift3d_rl key contract.
        expert: module reading ``observation`` and writing ``action`` (already clipped).
        seed: layout seed passed to ``env.reset(seed=seed)``.
        max_steps: rollout length (the env's own truncation may end it earlier).
        episode: value written under ``episode``.
        store_depth: keep ``depth`` (the env must emit it).
        store_pixels: keep ``pixels`` (the env must emit it).

    Returns:
        TensorDict with batch_size ``[T]``, laid out as in the module docstring.
    """
    if env.batch_size != torch.Size([]):
        raise ValueError(f"collect with an unbatched env; got batch_size {tuple(env.batch_size)}")
    reset = env.reset(seed=seed)
    traj = env.rollout(
        max_steps, expert, tensordict=reset, auto_reset=False, break_when_any_done=True
    )
    return format_episode(
        traj, episode=episode, seed=seed, store_depth=store_depth, store_pixels=store_pixels
    )


def _too_many_rejections(name: str, result: SplitResult, min_success_steps: int,
                         max_retries: int) -> DatasetError:
    """The error of a split whose expert failed more than ``data.max_retries`` seeds."""
    return DatasetError(
        f"{name}: {len(result.rejected_seeds)} episodes (seeds "
        f"{result.rejected_seeds[:10]}...) succeeded on fewer than "
        f"{min_success_steps} steps, more than data.max_retries={max_retries}; "
        "the scripted expert does not solve this task/camera reliably. "
        "Raise data.max_retries or lower data.min_success_steps."
    )


def collect_split(env: EnvBase, expert: TensorDictModuleBase, *, num_episodes: int,
                  seed_start: int, max_steps: int, min_success_steps: int, max_retries: int,
                  name: str = "demos", progress: bool = True, store_depth: bool = False,
                  store_pixels: bool = False, num_threads: int | None = 1) -> SplitResult:
    """Collect ``num_episodes`` accepted episodes from seeds ``seed_start, seed_start+1, ...``.

    An episode is accepted when ``("next", "success")`` is true on at least
    ``min_success_steps`` steps; a rejected seed is skipped for the next unused one.

    Args:
        env: see :func:`collect_episode`.
        expert: see :func:`collect_episode`.
        num_episodes: accepted episodes wanted (>= 1).
        seed_start: first layout seed.
        max_steps: steps per episode.
        min_success_steps: success filter threshold.
        max_retries: rejections tolerated; one more raises.
        name: label used in the progress bar and errors (e.g. ``"button-press/corner train"``).
        progress: show a tqdm bar (one tick per accepted episode).
        store_depth: see :func:`collect_episode`.
        store_pixels: see :func:`collect_episode`.
        num_threads: torch intra-op threads while collecting (see :func:`torch_threads`).

    Raises:
        DatasetError: more than ``max_retries`` episodes were rejected.
    """
    import time

    if num_episodes < 1:
        raise ValueError(f"num_episodes must be >= 1; got {num_episodes}")
    result = SplitResult(data=TensorDict())
    episodes: list[TensorDict] = []
    seed = seed_start
    start = time.perf_counter()
    # a bar on a terminal; off one (a log file), the one summary line below
    bar = console.progress(total=num_episodes, desc=name, unit="ep", disable=not progress)
    with bar, torch_threads(num_threads):
        while len(episodes) < num_episodes:
            td = collect_episode(env, expert, seed, max_steps=max_steps, episode=len(episodes),
                                 store_depth=store_depth, store_pixels=store_pixels)
            n_success = int(td.get(("next", keys.SUCCESS)).sum())
            if n_success >= min_success_steps:
                episodes.append(td)
                result.seeds.append(seed)
                result.success_steps.append(n_success)
                bar.update(1)
            else:
                result.rejected_seeds.append(seed)
                bar.set_postfix(rejected=len(result.rejected_seeds))
                if len(result.rejected_seeds) > max_retries:
                    raise _too_many_rejections(name, result, min_success_steps, max_retries)
            seed += 1
    result.data = torch.cat(episodes, 0)
    if progress:
        n, plural = len(episodes), "s" if len(episodes) != 1 else ""
        console.say(f"{name}: {n} episode{plural} ({len(result.rejected_seeds)} rejected) "
                    f"in {time.perf_counter() - start:.1f} s")
    return result


def warn_stale_first_frames(path: Path, env_cfg: ResolvedEnvConfig) -> bool:
    """Warn (and return True) when ``path`` holds MetaWorld demos of a task in
    :data:`~lift3d_rl.envs.metaworld.STALE_RESET_TASKS` collected before lift3d_rl updated
    positions after reset: each episode's first frame shows the object elsewhere."""
    if env_cfg.suite != "metaworld" or env_cfg.task not in STALE_RESET_TASKS:
        return False
    if read_metadata(path).get("metaworld_reset_positions") == "updated":
        return False
    log.warning("dataset %s was collected before lift3d_rl recomputed MetaWorld's positions "
                "after each reset: the first frame of every episode shows the %s object where "
                "the previous layout draw put it (up to 20 cm away). Collect it again: "
                "python recipes/collect_metaworld.py overwrite=true (same settings; it replaces "
                "this dataset), or with another data.root to keep it", path, env_cfg.task)
    return True


def collect_scripted_demos(env_cfg: EnvConfig, data_cfg: DataConfig, *,
                           env: EnvBase | None = None,
                           expert: TensorDictModuleBase | None = None,
                           overwrite: bool = False, progress: bool = True) -> Path:
    """Roll out the scripted expert for the train and val splits and write them to disk.

    The scripted source behind :func:`lift3d_rl.data.demos.sources.collect_demos`, which resolves
    and validates the configs first (call that one; the arguments, return value and errors
    are the same). ``env`` given is left open; ``None`` builds and closes one.
    """
    env_cfg = resolve_env_config(env_cfg)
    path = dataset_dir(env_cfg, data_cfg)
    if not overwrite and reuse_complete(path, env_cfg, data_cfg, redo="recollecting"):
        warn_stale_first_frames(path, env_cfg)
        return path
    own_env = env is None
    if env is None:
        env = make_env(collection_env_cfg(env_cfg, data_cfg))
    if expert is None:
        expert = make_expert(env_cfg.task)
    try:
        # Before a long collection: would the dataset fit? (checked exactly again on write)
        check_free_space(path.parent, estimated_nbytes(env, env_cfg, data_cfg),
                         what=f"dataset {path.name} (estimated from the env's specs)",
                         option="data.root")
        results = {}
        for split in ("train", "val"):
            num = getattr(data_cfg, f"{split}_episodes")
            if num == 0:
                continue
            try:
                results[split] = collect_split(
                    env,
                    expert,
                    num_episodes=num,
                    seed_start=getattr(data_cfg, f"{split}_seed_start"),
                    max_steps=env_cfg.max_episode_steps,
                    min_success_steps=data_cfg.min_success_steps,
                    max_retries=data_cfg.max_retries,
                    name=f"{env_cfg.task}/{env_cfg.camera} {split}",
                    progress=progress,
                    store_depth=data_cfg.store_depth,
                    store_pixels=data_cfg.store_pixels,
                )
            except DatasetError as err:
                raise DatasetError(f"{err}{_short_horizon_hint(env_cfg)}") from None
        metadata = dataset_metadata(env_cfg, data_cfg, results, env)
    finally:
        if own_env:
            env.close()
    splits = {name: r.data for name, r in results.items()}
    return write_dataset(path, splits, metadata)
