"""Roll out the scripted expert through the TorchRL env stack and store the demos.

Demos go through exactly the env (and transforms) the policy sees at evaluation, one
seeded episode at a time on a single env, so every episode is reproducible from its
recorded layout seed and the same configuration yields a byte-identical dataset.

What a stored step holds (batch_size ``[T_total]``, episodes concatenated):

* every root key the env emits at step t (``privileged_state``, ``robot_state``,
  ``point_cloud``, ``num_valid_points``, optional ``point_rgb``, ...), except ``depth``
  and ``pixels`` unless ``data.store_depth`` / ``data.store_pixels`` ask for them, and
  ``language_instruction`` (the same on every step: stored once, as
  ``metadata["language_instruction"]``);
* ``action``: the action the env executed, i.e. the scripted expert's action clipped to
  the action bounds [-1, 1] (the raw expert reaches about +-2);
* ``episode``, ``seed`` (layout seed) and ``step_count`` (step index), all (1,) int64;
* ``("next", k)`` for ``reward``, ``done``, ``terminated``, ``truncated``, ``success``.
  The ``("next", <observation>)`` copies are not stored (they duplicate step t+1 and
  would double the size on disk); the last step's next observation is dropped with them.
"""

from __future__ import annotations

import dataclasses
import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModuleBase
from torchrl.envs import EnvBase

import lift3d_rl
from lift3d_rl import keys
from lift3d_rl.config import DataConfig, EnvConfig
from lift3d_rl.data.storage import (
    DatasetError,
    DatasetMismatchError,
    check_dataset,
    data_signature,
    dataset_dir,
    env_signature,
    write_dataset,
)
from lift3d_rl.disk import check_free_space
from lift3d_rl.envs.suite import resolve_env_config
from lift3d_rl.threads import torch_threads

SCRIPTED = "scripted"
"""``data.source`` of demos rolled out by MetaWorld's scripted experts."""

__all__ = [
    "SCRIPTED",
    "SplitResult",
    "collection_env_cfg",
    "dataset_metadata",
    "demo_source",
    "format_episode",
    "torch_threads",
    "collect_demos",
    "collect_episode",
    "collect_split",
    "dataset_summary",
    "ensure_demos",
]

log = logging.getLogger(__name__)

_NEXT_KEYS = ("reward", "done", "terminated", "truncated", keys.SUCCESS)
_ACTION_NOTE = (
    "action = the action the env executed: the scripted expert's action clipped to the "
    "action bounds [-1, 1]"
)


@dataclass
class SplitResult:
    """Accepted episodes of one split.

    Attributes:
        data: concatenated steps, batch_size ``[T_total]``.
        seeds: layout seed of each accepted episode, in episode order.
        rejected_seeds: seeds whose episode failed the success filter.
        success_steps: number of successful steps of each accepted episode.
    """

    data: TensorDict
    seeds: list[int] = field(default_factory=list)
    rejected_seeds: list[int] = field(default_factory=list)
    success_steps: list[int] = field(default_factory=list)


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


def format_episode(
    traj: TensorDict,
    *,
    episode: int,
    seed: int,
    store_depth: bool = False,
    store_pixels: bool = False,
) -> TensorDict:
    """Lay out a ``[T]`` rollout as stored demo steps (see the module docstring).

    Args:
        traj: ``env.rollout`` output, batch_size ``[T]``.
        episode: value written under ``episode``.
        seed: value written under ``seed`` (the layout seed; -1 if there is none).
        store_depth: keep ``depth`` (the env must emit it).
        store_pixels: keep ``pixels`` (the env must emit it).

    Raises:
        DatasetError: a stored extra is missing, or the rollout lacks next-step keys.
    """
    optional = {
        keys.DEPTH: ("store_depth", store_depth),
        keys.PIXELS: ("store_pixels", store_pixels),
    }
    for key, (flag, wanted) in optional.items():
        if wanted and key not in traj.keys():
            raise DatasetError(
                f"data.{flag}=true but the env does not emit {key!r}; build the env with it "
                f"(collect_demos does so itself) or set data.{flag}=false"
            )
    drop = [key for key, (_, wanted) in optional.items() if not wanted]
    drop.append(keys.LANGUAGE_INSTRUCTION)  # one per dataset: metadata["language_instruction"]
    nxt = traj.get("next")
    missing = [k for k in ("reward", "done", keys.SUCCESS) if k not in nxt.keys()]
    if missing:
        raise DatasetError(f"env rollout lacks ('next', k) for k in {missing}")
    out = traj.exclude("next", *drop).contiguous()
    out.set("next", nxt.select(*_NEXT_KEYS, strict=False).contiguous())
    steps = out.shape[0]
    if keys.STEP not in out.keys():
        out.set(keys.STEP, torch.arange(steps, dtype=torch.int64).unsqueeze(-1))
    out.set(keys.EPISODE, torch.full((steps, 1), episode, dtype=torch.int64))
    out.set(keys.SEED, torch.full((steps, 1), seed, dtype=torch.int64))
    return out


def collect_split(
    env: EnvBase,
    expert: TensorDictModuleBase,
    *,
    num_episodes: int,
    seed_start: int,
    max_steps: int,
    min_success_steps: int,
    max_retries: int,
    name: str = "demos",
    progress: bool = True,
    store_depth: bool = False,
    store_pixels: bool = False,
    num_threads: int | None = 1,
) -> SplitResult:
    """Collect ``num_episodes`` accepted episodes from seeds ``seed_start, seed_start+1, ...``.

    An episode is accepted when ``("next", "success")`` is true on at least
    ``min_success_steps`` steps; a rejected seed is skipped for the next unused one.

    Args:
        env, expert: see :func:`collect_episode`.
        num_episodes: accepted episodes wanted (>= 1).
        seed_start: first layout seed.
        max_steps: steps per episode.
        min_success_steps: success filter threshold.
        max_retries: rejections tolerated; one more raises.
        name: label used in the progress bar and errors (e.g. ``"button-press/corner train"``).
        progress: show a tqdm bar (one tick per accepted episode).
        store_depth, store_pixels: see :func:`collect_episode`.
        num_threads: torch intra-op threads while collecting (see :func:`torch_threads`).

    Raises:
        DatasetError: more than ``max_retries`` episodes were rejected.
    """
    import time

    from lift3d_rl import console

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
            td = collect_episode(
                env,
                expert,
                seed,
                max_steps=max_steps,
                episode=len(episodes),
                store_depth=store_depth,
                store_pixels=store_pixels,
            )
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
                    raise DatasetError(
                        f"{name}: {len(result.rejected_seeds)} episodes (seeds "
                        f"{result.rejected_seeds[:10]}...) succeeded on fewer than "
                        f"{min_success_steps} steps, more than data.max_retries={max_retries}; "
                        "the scripted expert does not solve this task/camera reliably. "
                        "Raise data.max_retries or lower data.min_success_steps."
                    )
            seed += 1
    result.data = torch.cat(episodes, 0)
    if progress:
        n, plural = len(episodes), "s" if len(episodes) != 1 else ""
        console.say(f"{name}: {n} episode{plural} ({len(result.rejected_seeds)} rejected) "
                    f"in {time.perf_counter() - start:.1f} s")
    return result


def _validate(env_cfg: EnvConfig, data_cfg: DataConfig) -> None:
    from lift3d_rl.validate import ConfigError, data_problems, env_problems

    problems = env_problems(env_cfg) + data_problems(data_cfg, env_cfg)
    if problems:
        raise ConfigError(problems)


def estimated_nbytes(env: EnvBase, env_cfg: EnvConfig, data_cfg: DataConfig) -> int:
    """Upper bound on the dataset's size from the env's specs (full-length episodes).

    One stored step holds the env's root entries (those the env emits: ``depth``/``pixels``
    only when stored), the ``("next", k)`` flags and three int64 counters.
    """
    from lift3d_rl.data.storage import split_nbytes

    fake = env.fake_tensordict()
    step = split_nbytes(fake.exclude("next")) + 3 * 8
    step += split_nbytes(fake.get("next").select(*_NEXT_KEYS, strict=False))
    episodes = data_cfg.train_episodes + data_cfg.val_episodes
    return step * env_cfg.max_episode_steps * episodes


def collection_env_cfg(env_cfg: EnvConfig, data_cfg: DataConfig) -> EnvConfig:
    """Env settings for collection: full-length CPU episodes, depth/RGB only if stored."""
    return dataclasses.replace(
        env_cfg,
        device="cpu",
        terminate_on_success=False,
        render_rgb=data_cfg.store_pixels,
        keep_depth=data_cfg.store_depth,
    )


def _transform_reprs(env: EnvBase) -> list[str]:
    """One-line reprs of the env's transform stack (class names where a repr has an address)."""
    transform = getattr(env, "transform", None)
    if transform is None:
        return []
    items = list(transform) if hasattr(transform, "__iter__") else [transform]
    out = []
    for t in items:
        text = " ".join(repr(t).split())
        out.append(type(t).__name__ if "0x" in text else text)
    return out


def dataset_metadata(
    env_cfg: EnvConfig,
    data_cfg: DataConfig,
    results: dict[str, SplitResult],
    env: EnvBase,
    **source: Any,
) -> dict[str, Any]:
    """The ``metadata.json`` content of a dataset (checksums are added when written).

    Args:
        env_cfg: resolved env settings the demos were rendered with.
        data_cfg: dataset settings.
        results: accepted episodes per split.
        env: the env the demos went through (its specs and transform stack are recorded).
        **source: where the actions came from, overriding ``expert`` and ``action``
            (importers add their source dataset, replay fidelity, ...).
    """
    import tensordict
    import torchrl

    from lift3d_rl.envs.suite import EnvSpecs

    first = next(iter(results.values())).data
    stored = {
        ".".join(k) if isinstance(k, tuple) else k: {
            "shape": list(first.get(k).shape[1:]),
            "dtype": str(first.get(k).dtype).removeprefix("torch."),
        }
        for k in sorted(first.keys(True, True), key=str)
    }
    return {
        "suite": env_cfg.suite,
        "task": env_cfg.task,
        "camera": env_cfg.camera,
        "language_instruction": _instruction(env_cfg),
        "num_points": env_cfg.num_points,
        "image_size": env_cfg.image_size,
        "crop_low": list(env_cfg.crop_low),
        "crop_high": list(env_cfg.crop_high),
        "env": env_signature(env_cfg),
        "env_full": dict(sorted(dataclasses.asdict(env_cfg).items())),
        "data": data_signature(data_cfg),
        "splits": {
            name: {
                "episodes": len(r.seeds),
                "steps": int(r.data.shape[0]),
                "seeds": r.seeds,
                "rejected_seeds": r.rejected_seeds,
                "success_steps": r.success_steps,
            }
            for name, r in results.items()
        },
        "keys": stored,
        "specs": EnvSpecs.from_env(env).to_dict(),
        "transforms": _transform_reprs(env),
        "action": _ACTION_NOTE,
        "next_observation_stored": False,
        "expert": f"metaworld.policies.ENV_POLICY_MAP['{env_cfg.task}-v3']",
        "versions": {
            "lift3d_rl": lift3d_rl.__version__,
            "torch": torch.__version__,
            "torchrl": torchrl.__version__,
            "tensordict": tensordict.__version__,
            "metaworld": _dist_version("metaworld"),
            "gymnasium_robotics": _dist_version("gymnasium_robotics"),
            "mujoco": _dist_version("mujoco"),
        },
        **source,
    }


def _instruction(env_cfg: EnvConfig) -> str:
    from lift3d_rl.envs.instructions import task_instruction

    return task_instruction(env_cfg.suite, env_cfg.task)


def _dist_version(name: str) -> str:
    """Installed version of a distribution, without importing it (mujoco reads MUJOCO_GL)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version(name)
    except PackageNotFoundError:
        return "not installed"


def collect_demos(
    env_cfg: EnvConfig,
    data_cfg: DataConfig,
    *,
    env: EnvBase | None = None,
    expert: TensorDictModuleBase | None = None,
    overwrite: bool = False,
    progress: bool = True,
) -> Path:
    """Collect the train and val splits for one task/camera and write them to disk.

    Args:
        env_cfg: env settings; the env is built with ``make_env`` unless ``env`` is given.
        data_cfg: episodes, seed starts, success filter, retries, root, stored extras.
        env: an already built unbatched env (it is left open); ``None`` builds and closes one.
        expert: action source; ``None`` uses :func:`~lift3d_rl.data.expert.make_expert`.
        overwrite: recollect even if a complete dataset exists.
        progress: tqdm bars per split.

    Returns:
        The dataset directory (:func:`~lift3d_rl.data.storage.dataset_dir`).

    Raises:
        DatasetMismatchError: a complete dataset with other settings exists and
            ``overwrite`` is false.
        DatasetError: the expert failed the success filter more than ``max_retries`` times.
    """
    env_cfg = resolve_env_config(env_cfg)
    if env is None and expert is None and demo_source(env_cfg, data_cfg) != SCRIPTED:
        from lift3d_rl.data.minari import import_minari_demos

        return import_minari_demos(env_cfg, data_cfg, overwrite=overwrite, progress=progress)
    _validate(env_cfg, data_cfg)
    path = dataset_dir(env_cfg, data_cfg)
    if not overwrite and path.exists():
        try:
            check_dataset(path, env_cfg, data_cfg, verify=False)
            log.info("dataset %s is complete; skipping collection", path)
            return path
        except DatasetMismatchError:
            raise
        except DatasetError:
            log.warning("dataset %s is incomplete or corrupted; recollecting", path)
    own_env = env is None
    if own_env:
        from lift3d_rl.envs import make_env

        env = make_env(collection_env_cfg(env_cfg, data_cfg))
    if expert is None:
        from lift3d_rl.data.expert import make_expert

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
        metadata = dataset_metadata(env_cfg, data_cfg, results, env)
    finally:
        if own_env:
            env.close()
    splits = {name: r.data for name, r in results.items()}
    return write_dataset(path, splits, metadata)


def demo_source(env_cfg: EnvConfig, data_cfg: DataConfig) -> str:
    """``data.source``, else the suite's (``demos.source`` of ``envs/<suite>.yaml``), with
    ``{task}`` filled in: ``"scripted"`` or a Minari dataset id."""
    from lift3d_rl.envs.suite import get_suite

    source = data_cfg.source or get_suite(env_cfg.suite).definition["demos"]["source"]
    return str(source).format(task=env_cfg.task)


def ensure_demos(env_cfg: EnvConfig, data_cfg: DataConfig, *, progress: bool = True) -> Path:
    """Return the dataset directory, collecting it first if missing and allowed.

    Raises:
        DatasetNotFoundError: missing and ``data.collect_if_missing`` is false (the
            message gives the collect command).
        DatasetMismatchError, DatasetCorruptedError: see
            :func:`~lift3d_rl.data.storage.check_dataset`.
    """
    path = dataset_dir(env_cfg, data_cfg)
    try:
        check_dataset(path, env_cfg, data_cfg, verify=False)
        return path
    except DatasetMismatchError:
        raise
    except DatasetError:  # missing, incomplete or corrupted
        if not data_cfg.collect_if_missing:
            raise
    return collect_demos(env_cfg, data_cfg, progress=progress)


def dataset_summary(meta: dict[str, Any]) -> str:
    """One line describing a dataset's metadata (for logs and the recipe)."""
    parts = [f"{meta['task']}/{meta['camera']}"]
    for name, info in meta.get("splits", {}).items():
        parts.append(f"{name}: {info['episodes']} eps, {info['steps']} steps")
    return ", ".join(parts)
