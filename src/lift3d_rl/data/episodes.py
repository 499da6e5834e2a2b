"""The stored episode format every demonstration source shares.

How a rollout becomes stored steps (:func:`format_episode`), one split's result
(:class:`SplitResult`), the env settings demos are rendered with
(:func:`collection_env_cfg`) and a dataset's ``metadata.json`` (:func:`dataset_metadata`).
The sources (:mod:`~lift3d_rl.data.demos.collect`: scripted experts;
:mod:`~lift3d_rl.data.demos.minari`: recorded Adroit episodes) both build on it, so neither
imports the other.

What a stored step holds (batch_size ``[T_total]``, episodes concatenated):

* every root key the env emits at step t (``privileged_state``, ``robot_state``,
  ``point_cloud``, ``num_valid_points``, optional ``point_rgb``, ...), except ``depth``
  and ``pixels`` unless ``data.store_depth`` / ``data.store_pixels`` ask for them, and
  ``language_instruction`` (stored once, as ``metadata["language_instruction"]``);
* ``action``: the action the env executed (the scripted expert's or the recorded one,
  clipped to the action bounds [-1, 1]);
* ``episode``, ``seed`` (layout seed) and ``step_count`` (step index), all (1,) int64;
* ``("next", k)`` for ``reward``, ``done``, ``terminated``, ``truncated``, ``success``.
  The ``("next", <observation>)`` copies are not stored (they duplicate step t+1 and
  would double the size on disk); the last step's next observation is dropped with them.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from importlib.metadata import PackageNotFoundError, version
from typing import Any, TypeVar

import tensordict
import torch
import torchrl
from tensordict import TensorDict
from torchrl.envs import EnvBase

import lift3d_rl
from lift3d_rl import keys
from lift3d_rl.config import DataConfig, EnvConfig, ResolvedEnvConfig
from lift3d_rl.data.signature import data_signature, env_signature
from lift3d_rl.data.storage import DatasetError, split_nbytes
from lift3d_rl.envs.instructions import task_instruction
from lift3d_rl.envs.suite import EnvSpecs

__all__ = [
    "NEXT_KEYS",
    "SplitResult",
    "collection_env_cfg",
    "dataset_metadata",
    "dataset_summary",
    "dist_version",
    "estimated_nbytes",
    "format_episode",
]

_Env = TypeVar("_Env", bound=EnvConfig)  # a resolved config stays one

NEXT_KEYS = ("reward", "done", "terminated", "truncated", keys.SUCCESS)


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
    out.set("next", nxt.select(*NEXT_KEYS, strict=False).contiguous())
    steps = out.shape[0]
    if keys.STEP not in out.keys():
        out.set(keys.STEP, torch.arange(steps, dtype=torch.int64).unsqueeze(-1))
    out.set(keys.EPISODE, torch.full((steps, 1), episode, dtype=torch.int64))
    out.set(keys.SEED, torch.full((steps, 1), seed, dtype=torch.int64))
    return out


def estimated_nbytes(env: EnvBase, env_cfg: ResolvedEnvConfig, data_cfg: DataConfig) -> int:
    """Upper bound on the dataset's size from the env's specs (full-length episodes).

    One stored step holds the env's root entries (those the env emits: ``depth``/``pixels``
    only when stored), the ``("next", k)`` flags and three int64 counters.
    """
    fake = env.fake_tensordict()
    step = split_nbytes(fake.exclude("next")) + 3 * 8
    step += split_nbytes(fake.get("next").select(*NEXT_KEYS, strict=False))
    episodes = data_cfg.train_episodes + data_cfg.val_episodes
    return step * env_cfg.max_episode_steps * episodes


def collection_env_cfg(env_cfg: _Env, data_cfg: DataConfig) -> _Env:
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


def _instruction(env_cfg: EnvConfig) -> str:
    return task_instruction(env_cfg.suite, env_cfg.task)


def dataset_metadata(
    env_cfg: ResolvedEnvConfig,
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
        "keys": _stored_keys(next(iter(results.values())).data),
        "specs": EnvSpecs.from_env(env).to_dict(),
        "transforms": _transform_reprs(env),
        "action": _ACTION_NOTE,
        "next_observation_stored": False,
        # first frames rendered after MetaWorldGym's position update (older datasets of
        # STALE_RESET_TASKS show the object where the previous layout draw put it)
        "metaworld_reset_positions": "updated",
        "expert": f"metaworld.policies.ENV_POLICY_MAP['{env_cfg.task}-v3']",
        "versions": _versions(),
        **source,
    }


def _stored_keys(td: TensorDict) -> dict[str, dict[str, Any]]:
    """``{key (dotted): {"shape": per-step shape, "dtype"}}`` of every stored tensor."""
    return {
        ".".join(k) if isinstance(k, tuple) else k: {
            "shape": list(td.get(k).shape[1:]),
            "dtype": str(td.get(k).dtype).removeprefix("torch."),
        }
        for k in sorted(td.keys(True, True), key=str)
    }


def _versions() -> dict[str, str]:
    """The versions of the libraries that made a dataset (recorded in its metadata)."""
    return {
        "lift3d_rl": lift3d_rl.__version__,
        "torch": torch.__version__,
        "torchrl": torchrl.__version__,
        "tensordict": tensordict.__version__,
        "metaworld": dist_version("metaworld"),
        "gymnasium_robotics": dist_version("gymnasium_robotics"),
        "mujoco": dist_version("mujoco"),
    }


def dist_version(name: str) -> str:
    """Installed version of a distribution, read from its metadata (no import)."""
    try:
        return version(name)
    except PackageNotFoundError:
        return "not installed"


def dataset_summary(meta: dict[str, Any]) -> str:
    """One line describing a dataset's metadata (for logs and the recipe)."""
    parts = [f"{meta['task']}/{meta['camera']}"]
    for name, info in meta.get("splits", {}).items():
        parts.append(f"{name}: {info['episodes']} eps, {info['steps']} steps")
    return ", ".join(parts)
