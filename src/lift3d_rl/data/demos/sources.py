"""Demonstrations from whichever source the configs name: the dispatcher above the sources.

``data.source`` (else the suite's ``demos.source`` in ``envs/<suite>.yaml``) picks the
source: ``scripted`` rolls out MetaWorld's scripted experts
(:func:`~lift3d_rl.data.demos.collect.collect_scripted_demos`), a Minari dataset id replays
recorded Adroit episodes (:func:`~lift3d_rl.data.demos.minari.import_minari_demos`). Both get
the same config checks first (:func:`~lift3d_rl.data.checks.data_problems`), so an
imported dataset is held to the rules a collected one is. The sources share the episode
format (:mod:`~lift3d_rl.data.episodes`) and never import each other or this module.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Iterator
from pathlib import Path

from tensordict.nn import TensorDictModuleBase
from torchrl.envs import EnvBase

from lift3d_rl.checks import ConfigError
from lift3d_rl.config import CollectConfig, DataConfig, EnvConfig
from lift3d_rl.data.checks import check_collect_config, data_problems
from lift3d_rl.data.demos import collect, minari
from lift3d_rl.data.signature import SCRIPTED, dataset_dir, demo_source
from lift3d_rl.data.storage import DatasetError, DatasetMismatchError, check_dataset
from lift3d_rl.envs.checks import env_problems
from lift3d_rl.envs.suite import resolve_env_config

__all__ = ["collect_demos", "collect_each", "ensure_demos"]


def _validate(env_cfg: EnvConfig, data_cfg: DataConfig) -> None:
    problems = env_problems(env_cfg) + data_problems(data_cfg, env_cfg)
    if problems:
        raise ConfigError(problems)


def collect_demos(
    env_cfg: EnvConfig,
    data_cfg: DataConfig,
    *,
    env: EnvBase | None = None,
    expert: TensorDictModuleBase | None = None,
    overwrite: bool = False,
    progress: bool = True,
) -> Path:
    """Collect (or import) the train and val splits for one task/camera and write them.

    Args:
        env_cfg: env settings; the env is built with ``make_env`` unless ``env`` is given.
        data_cfg: episodes, seed starts, success filter, retries, root, stored extras,
            ``source``.
        env: an already built unbatched env (it is left open; scripted collection with a
            given env or expert always uses the scripted path).
        expert: action source; ``None`` uses :func:`~lift3d_rl.data.demos.expert.make_expert`.
        overwrite: recollect even if a complete dataset exists.
        progress: tqdm bars per split.

    Returns:
        The dataset directory (:func:`~lift3d_rl.data.signature.dataset_dir`).

    Raises:
        ConfigError: invalid env or data options (checked for every source).
        DatasetMismatchError: a complete dataset with other settings exists and
            ``overwrite`` is false.
        DatasetError: the expert failed the success filter more than ``max_retries``
            times, or the source could not be replayed.
    """
    env_cfg = resolve_env_config(env_cfg)
    _validate(env_cfg, data_cfg)
    if env is None and expert is None and demo_source(env_cfg, data_cfg) != SCRIPTED:
        return minari.import_minari_demos(env_cfg, data_cfg, overwrite=overwrite,
                                          progress=progress)
    return collect.collect_scripted_demos(env_cfg, data_cfg, env=env, expert=expert,
                                          overwrite=overwrite, progress=progress)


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


def collect_each(cfg: CollectConfig, *, collect: Callable[..., Path] | None = None
                 ) -> Iterator[Path]:
    """Check a collection config once, then collect (or import, or reuse) the dataset of
    every ``tasks`` x ``cameras`` pair (default: ``env.task`` / ``env.camera``), in order.

    The loop of ``recipes/collect_metaworld.py`` and ``recipes/import_adroit.py``: the
    source is picked per dataset by :func:`collect_demos` (``collect``).

    Raises:
        ConfigError: listing every invalid option, before any dataset is touched.
    """
    check_collect_config(cfg)
    collect = collect or collect_demos
    for task in cfg.tasks or [cfg.env.task]:
        for camera in cfg.cameras or [cfg.env.camera]:
            env_cfg = dataclasses.replace(cfg.env, task=task, camera=camera)
            yield collect(env_cfg, cfg.data, overwrite=cfg.overwrite, progress=cfg.progress)
