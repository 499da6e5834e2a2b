"""Demonstration datasets: collection (MetaWorld's scripted experts), import (recorded
Adroit episodes from Minari, replayed and rendered), storage and loading.

Data flows the TorchRL way: env (same transforms as at evaluation) -> TensorDict
trajectories -> memory-mapped TensorDict on disk -> ``TensorDictReplayBuffer``.
``ensure_demos`` picks the source from the suite (``envs/<suite>.yaml``: ``demos.source``)
or ``data.source``.

Examples:
    >>> from lift3d_rl.config import DataConfig, EnvConfig
    >>> from lift3d_rl.data import ensure_demos, load_demos
    >>> env_cfg, data_cfg = EnvConfig(task="button-press"), DataConfig()
    >>> ensure_demos(env_cfg, data_cfg)  # doctest: +SKIP
    >>> rb = load_demos(env_cfg, data_cfg, batch_size=16, seed=0)  # doctest: +SKIP
    >>> batch = rb.sample()  # batch["point_cloud"]: (16, 1024, 3)  # doctest: +SKIP
"""

from __future__ import annotations

from lift3d_rl.data.demos.collect import SplitResult, collect_episode, collect_split
from lift3d_rl.data.demos.expert import ScriptedExpert, expert_task_names, make_expert
from lift3d_rl.data.demos.minari import import_minari_demos, load_minari_dataset
from lift3d_rl.data.demos.sources import collect_demos, ensure_demos
from lift3d_rl.data.episodes import dataset_summary
from lift3d_rl.data.replay import load_demos, load_split
from lift3d_rl.data.signature import dataset_dir, demo_source
from lift3d_rl.data.storage import (
    DatasetCorruptedError,
    DatasetError,
    DatasetMismatchError,
    DatasetNotFoundError,
    check_dataset,
    check_specs,
    collect_command,
    read_metadata,
)

__all__ = [
    "DatasetCorruptedError",
    "DatasetError",
    "DatasetMismatchError",
    "DatasetNotFoundError",
    "ScriptedExpert",
    "SplitResult",
    "check_dataset",
    "check_specs",
    "collect_command",
    "collect_demos",
    "collect_episode",
    "collect_split",
    "dataset_dir",
    "dataset_summary",
    "demo_source",
    "ensure_demos",
    "expert_task_names",
    "import_minari_demos",
    "load_demos",
    "load_minari_dataset",
    "load_split",
    "make_expert",
    "read_metadata",
]
