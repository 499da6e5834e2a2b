"""Load demonstration datasets as TensorDicts and TorchRL replay buffers."""

from __future__ import annotations

import torch
from tensordict import TensorDict
from torchrl.data import (
    SamplerWithoutReplacement,
    TensorDictReplayBuffer,
    TensorStorage,
)

from lift3d_rl import keys
from lift3d_rl.config import DataConfig, EnvConfig
from lift3d_rl.data.signature import dataset_dir
from lift3d_rl.data.storage import (
    SPLITS,
    DatasetCorruptedError,
    DatasetNotFoundError,
    check_dataset,
    check_specs,
    collect_command,
    load_split_dir,
    remake_advice,
)
from lift3d_rl.envs.instructions import task_instruction
from lift3d_rl.envs.suite import EnvSpecs

__all__ = ["dataset_instruction", "load_demos", "load_split"]


def load_split(
    env_cfg: EnvConfig,
    data_cfg: DataConfig,
    split: str = "train",
    *,
    in_memory: bool = True,
    verify: bool = True,
    specs: EnvSpecs | None = None,
) -> TensorDict:
    """Load one split as a flat TensorDict of all its steps.

    Args:
        env_cfg: env settings the dataset must match (task, camera, points, size, crop).
        data_cfg: dataset settings (``root``, episode counts, seed starts, ...).
        split: ``"train"`` or ``"val"``.
        in_memory: copy into RAM (default) instead of keeping read-only memory maps.
        verify: check every file's sha256 against the metadata first.
        specs: the specs of the env the policy is built for
            (:func:`lift3d_rl.envs.env_specs`); the dataset's recorded action and
            robot-state shapes must match them.

    Returns:
        TensorDict with batch_size ``[T_total]``: the env keys at the root
        (``privileged_state`` (T,39), ``robot_state`` (T,4), ``point_cloud`` (T,N,3), ...,
        ``action`` (T,4), ``episode``/``step_count``/``seed`` (T,1) int64) and
        ``("next", k)`` for ``reward``, ``done``, ``terminated``, ``truncated``, ``success``;
        ``language_instruction``: the task's instruction (a ``NonTensorData`` string, the
        same on every step), from ``metadata["language_instruction"]`` or, in a dataset
        written before the field existed, the task's description.

    Raises:
        ValueError: unknown split name.
        DatasetNotFoundError: no dataset (the message gives the collect command), or the
            split was collected with 0 episodes.
        DatasetCorruptedError: incomplete, unreadable or failing its checksums.
        DatasetMismatchError: collected with other settings (the message lists them), or
            its specs differ from ``specs``.
    """
    if split not in SPLITS:
        raise ValueError(f"unknown split {split!r}; expected one of {SPLITS}")
    path = dataset_dir(env_cfg, data_cfg)
    meta = check_dataset(path, env_cfg, data_cfg, verify=verify)
    if specs is not None:
        check_specs(meta, specs, path)
    info = meta.get("splits", {}).get(split)
    if not info or info.get("episodes", 0) == 0:
        raise DatasetNotFoundError(
            f"dataset {path} has no {split!r} episodes; collect with data.{split}_episodes > 0"
        )
    td = load_split_dir(path, split)
    if td.batch_size != torch.Size([info["steps"]]):
        raise DatasetCorruptedError(
            f"split {split!r} of {path} has {tuple(td.batch_size)} steps, metadata says "
            f"{info['steps']}; {remake_advice(collect_command(env_cfg, data_cfg))}"
        )
    td = td.clone() if in_memory else td.copy()
    td.set_non_tensor(keys.LANGUAGE_INSTRUCTION, dataset_instruction(meta, env_cfg))
    return td


def dataset_instruction(meta: dict, env_cfg: EnvConfig) -> str:
    """A dataset's instruction: its metadata's, or (older datasets) its task's description."""
    stored = meta.get("language_instruction")
    if isinstance(stored, str) and stored:
        return stored
    return task_instruction(str(meta.get("suite", env_cfg.suite)),
                            str(meta.get("task", env_cfg.task)))


def load_demos(
    env_cfg: EnvConfig,
    data_cfg: DataConfig,
    *,
    batch_size: int,
    split: str = "train",
    seed: int | None = None,
    drop_last: bool = False,
    in_memory: bool = True,
    verify: bool = True,
    specs: EnvSpecs | None = None,
) -> TensorDictReplayBuffer:
    """A replay buffer over one split, sampling epochs without replacement.

    Args:
        env_cfg: see :func:`load_split`.
        data_cfg: see :func:`load_split`.
        batch_size: samples per ``rb.sample()``; each sample has batch_size ``[B]`` and
            the same root keys as an env step.
        split: ``"train"`` or ``"val"``.
        seed: seeds the buffer's own ``torch.Generator`` (same seed -> same batches);
            ``None`` uses torch's global generator.
        drop_last: drop the last incomplete batch of each epoch.
        in_memory: see :func:`load_split`.
        verify: see :func:`load_split`.
        specs: see :func:`load_split`.

    Returns:
        ``TensorDictReplayBuffer(storage=TensorStorage(td), sampler=SamplerWithoutReplacement)``;
        iterating over it yields one epoch.

    Warning:
        A sample holds the demonstrated ``action``, and a policy called on it writes its
        own ``action`` over it: ``mse(policy(batch)["action"], batch["action"])`` is
        exactly 0. Use :func:`lift3d_rl.training.make_loss` (TorchRL's ``BCLoss``) or
        ``policy(batch.exclude("action"))``; see "Your own training loop" in docs/training.md.
        ``privileged_state`` (the simulator's state, object and goal positions included)
        is for experts and checks, not a policy input.

    Examples:
        >>> from lift3d_rl.training import make_loss  # doctest: +SKIP
        >>> loss = make_loss(policy)(rb.sample())["loss_bc"]  # doctest: +SKIP
    """
    if batch_size < 1:
        raise ValueError(f"batch_size must be >= 1; got {batch_size}")
    td = load_split(env_cfg, data_cfg, split, in_memory=in_memory, verify=verify, specs=specs)
    generator = torch.Generator().manual_seed(seed) if seed is not None else None
    return TensorDictReplayBuffer(
        storage=TensorStorage(td),
        sampler=SamplerWithoutReplacement(drop_last=drop_last, shuffle=True),
        batch_size=batch_size,
        generator=generator,
    )
