"""Import recorded Adroit expert episodes (Minari / D4RL) as point-cloud demonstrations.

The Minari datasets ``D4RL/{door,hammer,pen,relocate}/expert-v2`` are state-only (no
images), so every episode is *replayed* in our Adroit env, through the same point-cloud
stack the policy sees at evaluation, and rendered there. How a replay follows the
recording depends on what the dataset holds, best first:

``state``
    ``infos["state"]`` (the env's ``get_env_state()`` at every step: qpos, qvel and the
    task's layout): every step starts from the recorded state of that step, restored
    with the env's own ``set_env_state``, so deviations cannot accumulate; the step and
    its render are the simulator's, as in an evaluation step.
``initial_state``
    the episode's reset option ``initial_state_dict`` (how the D4RL datasets were made):
    the initial state is restored and the recorded actions replayed open-loop.
``seed``
    only the episode's reset seed: reset to it and replay the actions open-loop.

The replay is verified against the recorded observations: the largest absolute
difference per episode and over the dataset goes into the metadata (``replay``), and an
episode deviating by more than ``tolerance`` is an error (the dataset does not fit this
simulator). The recorded success flags and rewards are kept (``("next", "success")``,
``("next", "reward")``); the replay's own flags are compared with them
(``replay.success_agreement``). The paper uses 100 episodes of
100 steps per task (``envs/adroit.yaml``: ``demos``).

The replay itself (:class:`RecordedEpisode`, :class:`ReplayGym`) lives in
:mod:`lift3d_rl.data.demos.minari_replay`; this module opens the Minari dataset, drives the
replays through the point-cloud stack and writes the demos.

Output: the same memory-mapped TensorDict format, metadata and checksums as the
scripted MetaWorld demos (:mod:`lift3d_rl.data.storage`); ``seed`` holds the source
episode id (``metadata["splits"][split]["seeds"]`` lists them).

Examples:
    >>> from lift3d_rl.config import DataConfig, EnvConfig
    >>> from lift3d_rl.data import ensure_demos
    >>> ensure_demos(EnvConfig(suite="adroit", task="door"), DataConfig())  # doctest: +SKIP
"""

from __future__ import annotations

import dataclasses
import logging
import time
from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule

from lift3d_rl import keys
from lift3d_rl.config import DataConfig, EnvConfig, ResolvedEnvConfig
from lift3d_rl.data.demos.minari_replay import (
    RecordedActions,
    RecordedEpisode,
    ReplayGym,
)
from lift3d_rl.data.episodes import (
    SplitResult,
    collection_env_cfg,
    dataset_metadata,
    dist_version,
    format_episode,
)
from lift3d_rl.data.signature import (
    dataset_dir,
    demo_source,
    download_command,
)
from lift3d_rl.data.storage import (
    DatasetError,
    DatasetMismatchError,
    DatasetNotFoundError,
    reuse_complete,
    write_dataset,
)
from lift3d_rl.envs.adroit import ADROIT_GYM_IDS, AdroitGym, make_raw_adroit
from lift3d_rl.envs.stack import make_point_cloud_env
from lift3d_rl.envs.suite import get_suite, resolve_env_config
from lift3d_rl.threads import torch_threads

__all__ = [
    "RecordedEpisode",
    "ReplayGym",
    "download_command",
    "import_minari_demos",
    "load_minari_dataset",
    "require_minari",
]

log = logging.getLogger(__name__)

_INSTALL = "pip install 'lift3d_rl[adroit]'  (or: pip install 'minari[hdf5]')"


def require_minari() -> Any:
    """The ``minari`` module.

    Raises:
        ImportError: minari (or its HDF5 backend) is not installed; names the install.
    """
    try:
        import minari
        from minari.dataset._storages import hdf5_storage  # noqa: F401  (the D4RL format)
    except ImportError as err:
        raise ImportError(
            f"importing Adroit demonstrations needs minari with HDF5 support ({err}); "
            f"install it with: {_INSTALL}"
        ) from err
    return minari


def load_minari_dataset(dataset_id: str, *, download: bool = False) -> Any:
    """Open a local Minari dataset, downloading it first if asked.

    Args:
        dataset_id: e.g. ``"D4RL/door/expert-v2"``; looked up under
            ``$MINARI_DATASETS_PATH`` (default ``~/.minari/datasets``).
        download: fetch it with ``minari.download_dataset`` when it is not there.

    Raises:
        ImportError: minari is not installed.
        DatasetNotFoundError: not there (and not downloadable); names the download command.
    """
    minari = require_minari()
    from minari.storage.datasets_root_dir import get_dataset_path

    where = get_dataset_path(dataset_id)
    hint = (
        f"download it with: {download_command(dataset_id)}  (or set data.download=true; "
        "MINARI_DATASETS_PATH picks the directory)"
    )
    try:
        return minari.load_dataset(dataset_id)
    except FileNotFoundError:
        if not download:
            raise DatasetNotFoundError(
                f"Minari dataset {dataset_id} is not at {where}; {hint}"
            ) from None
    try:
        minari.download_dataset(dataset_id)
    except Exception as err:  # network and hub errors come in many types
        raise DatasetNotFoundError(
            f"could not download Minari dataset {dataset_id} ({type(err).__name__}: {err}); "
            f"{hint}"
        ) from err
    return minari.load_dataset(dataset_id)


def _make_replay_env(cfg: ResolvedEnvConfig) -> tuple[Any, ReplayGym]:
    """The shared point-cloud stack over ``AdroitGym(ReplayGym(raw env))``."""
    replay = ReplayGym(make_raw_adroit(cfg.task, max_episode_steps=cfg.max_episode_steps))
    return make_point_cloud_env(AdroitGym(replay), cfg), replay


def _check_source(dataset: Any, dataset_id: str, env_cfg: EnvConfig) -> None:
    recorded = getattr(dataset.env_spec, "id", None)
    wanted = ADROIT_GYM_IDS[env_cfg.task]
    if recorded is not None and recorded.replace("Sparse", "") != wanted:
        raise DatasetMismatchError(
            f"Minari dataset {dataset_id} was recorded on {recorded}, but env.task="
            f"{env_cfg.task} is {wanted}; set data.source to a {env_cfg.task} dataset "
            f"(e.g. D4RL/{env_cfg.task}/expert-v2)"
        )


def _episodes(dataset: Any) -> Any:
    """``RecordedEpisode`` of every dataset episode, in id order (lazily)."""
    ids = [int(i) for i in dataset.episode_indices]
    metas = dataset.storage.get_episode_metadata(ids)
    for ep, meta in zip(dataset.iterate_episodes(ids), metas, strict=True):
        yield RecordedEpisode.from_minari(ep, meta)


def _import_split(
    env: Any, replay: ReplayGym, episodes: Any, *, num: int, steps: int,
    data_cfg: DataConfig, tolerance: float, name: str, progress: bool,
) -> tuple[SplitResult, list[dict[str, Any]]]:
    """Replay dataset episodes until ``num`` pass the success filter."""
    from tqdm.auto import tqdm

    accepted: list[TensorDict]
    result, accepted, reports = SplitResult(data=TensorDict()), [], []
    low, high = float(env.action_spec.space.low.min()), float(env.action_spec.space.high.max())
    with tqdm(total=num, desc=name, unit="ep", disable=not progress) as bar:
        for ep in episodes:
            replay.load(ep)
            policy = TensorDictModule(RecordedActions(ep.actions, low, high), [keys.STEP],
                                      [keys.ACTION])
            traj = env.rollout(min(steps, len(ep.actions)), policy, auto_reset=True,
                               break_when_any_done=True)
            s = replay.stats
            reports.append({"episode": ep.id, "mode": ep.mode, "steps": s.steps,
                            "max_deviation": s.deviation,
                            "success_agreement": s.success_agreement / max(s.steps, 1)})
            if s.deviation > tolerance:
                raise DatasetError(
                    f"{name}: the replay of episode {ep.id} ({ep.mode} mode) deviates from the "
                    f"recorded observations by up to {s.deviation:.3g} (> tolerance "
                    f"{tolerance}); the dataset does not match this simulator (task, "
                    "gymnasium-robotics or mujoco version)"
                )
            n_success = int(traj.get(("next", keys.SUCCESS)).sum())
            if n_success < data_cfg.min_success_steps:
                result.rejected_seeds.append(ep.id)
                if len(result.rejected_seeds) > data_cfg.max_retries:
                    raise DatasetError(
                        f"{name}: {len(result.rejected_seeds)} episodes succeed on fewer than "
                        f"data.min_success_steps={data_cfg.min_success_steps} of their first "
                        f"{steps} steps, more than data.max_retries={data_cfg.max_retries}; "
                        "lower data.min_success_steps or raise data.episode_steps"
                    )
                continue
            accepted.append(format_episode(traj, episode=len(accepted), seed=ep.id))
            result.seeds.append(ep.id)
            result.success_steps.append(n_success)
            bar.update(1)
            if len(accepted) == num:
                break
    if len(accepted) < num:
        raise DatasetError(
            f"{name}: the Minari dataset ran out of episodes ({len(accepted)} of {num} "
            f"accepted, {len(result.rejected_seeds)} rejected); ask for fewer episodes"
        )
    result.data = torch.cat(accepted, 0)
    return result, reports


def import_minari_demos(
    env_cfg: EnvConfig,
    data_cfg: DataConfig,
    *,
    overwrite: bool = False,
    progress: bool = True,
    tolerance: float = 1e-2,
) -> Path:
    """Replay a Minari dataset's episodes in the Adroit env and store them as demos.

    The first ``data.train_episodes`` episodes that succeed on at least
    ``data.min_success_steps`` of their first ``data.episode_steps`` steps (default: the
    suite's, 100) form the train split, the next ``data.val_episodes`` the val split.

    Args:
        env_cfg: an Adroit env config (task, camera, points, image size, crop box).
        data_cfg: ``source`` (default ``D4RL/{task}/expert-v2``), ``download``, counts,
            ``episode_steps``, success filter, ``root``.
        overwrite: re-import even if a complete dataset exists.
        progress: tqdm bars per split.
        tolerance: largest deviation (observation units) of the stored states from the
            recorded observations that is accepted.

    Returns:
        The dataset directory (:func:`~lift3d_rl.data.signature.dataset_dir`).

    Raises:
        ImportError: minari is missing (names the install command).
        DatasetNotFoundError: the Minari dataset is missing (names the download command).
        DatasetMismatchError: it was recorded on another task, or a complete dataset
            with other settings exists and ``overwrite`` is false.
        DatasetError: a replay deviates by more than ``tolerance``, or too few episodes
            pass the success filter.
    """
    env_cfg = resolve_env_config(env_cfg)
    if env_cfg.suite != "adroit":
        raise ValueError(f"Minari demos are imported for suite 'adroit'; got {env_cfg.suite!r}")
    path = dataset_dir(env_cfg, data_cfg)
    if not overwrite and reuse_complete(path, env_cfg, data_cfg, redo="importing again"):
        return path
    source = demo_source(env_cfg, data_cfg)
    dataset = load_minari_dataset(source, download=data_cfg.download)
    _check_source(dataset, source, env_cfg)
    steps = data_cfg.episode_steps or int(get_suite("adroit").definition["demos"]["steps"])
    cfg = dataclasses.replace(collection_env_cfg(env_cfg, data_cfg), max_episode_steps=steps)
    env, replay = _make_replay_env(cfg)
    start = time.perf_counter()
    try:
        results, reports = _import_splits(env, replay, _episodes(dataset), data_cfg,
                                          steps=steps, tolerance=tolerance, source=source,
                                          progress=progress)
        seconds = time.perf_counter() - start
        metadata = dataset_metadata(
            env_cfg, data_cfg, results, env, **_source_metadata(dataset, source, steps,
                                                                reports, seconds),
        )
    finally:
        env.close()
    return write_dataset(path, {k: r.data for k, r in results.items()}, metadata)


def _import_splits(env: Any, replay: Any, episodes: Any, data_cfg: DataConfig, *, steps: int,
                   tolerance: float, source: str, progress: bool
                   ) -> tuple[dict[str, SplitResult], list[dict[str, Any]]]:
    """The train split, then the val split, from the next unused episodes (one thread):
    ``({split: result}, the replay reports)``."""
    results: dict[str, SplitResult] = {}
    reports: list[dict[str, Any]] = []
    with torch_threads(1):
        for split in ("train", "val"):
            num = getattr(data_cfg, f"{split}_episodes")
            if num > 0:
                results[split], rep = _import_split(
                    env, replay, episodes, num=num, steps=steps, data_cfg=data_cfg,
                    tolerance=tolerance, name=f"{source} {split}", progress=progress,
                )
                reports += rep
    return results, reports


def _source_metadata(dataset: Any, source: str, steps: int, reports: list[dict[str, Any]],
                     seconds: float) -> dict[str, Any]:
    meta = dataset.storage.metadata
    replayed = sum(r["steps"] for r in reports)
    return {
        "expert": {
            "minari_dataset": source,
            "minari_version": meta.get("minari_version"),
            "algorithm": meta.get("algorithm_name"),
            "author": meta.get("author"),
            "code_permalink": meta.get("code_permalink"),
            "env_spec": getattr(dataset.env_spec, "id", None),
            "total_episodes": int(dataset.total_episodes),
        },
        "action": "action = the recorded action, clipped to the action bounds [-1, 1]",
        "replay": {
            "steps_per_episode": steps,
            "modes": sorted({r["mode"] for r in reports}),
            "max_deviation": max((r["max_deviation"] for r in reports), default=0.0),
            "success_agreement": (
                sum(r["success_agreement"] * r["steps"] for r in reports) / max(replayed, 1)
            ),
            "episodes": reports,
            "seconds": seconds,
            "steps_per_second": replayed / seconds if seconds > 0 else None,
        },
        "splits_seeds_are": "source episode ids",
        "minari": dist_version("minari"),
    }
