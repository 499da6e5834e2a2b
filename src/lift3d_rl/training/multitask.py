"""The training side of one policy on several tasks (``env.task=[reach,assembly]``).

:func:`~lift3d_rl.training.run.train` stays a single-task loop; for a task list it uses:

* :func:`~lift3d_rl.runs.policy.policy_env`: the env config and specs the policy is built
  for, after checking that every task has the same action and robot-state sizes;
* :func:`load_task_splits`: each task's demos, loaded (collected first if missing) by the
  single-task data path, then concatenated. Batches mix tasks: the loop's
  :class:`~lift3d_rl.training.sampler.EpochSampler` shuffles the concatenated steps, so
  every demonstration step is equally likely and a task weighs in proportion to its
  steps (equal with the same episode counts and horizons);
* :func:`~lift3d_rl.training.evaluate.evaluate_tasks`: the usual seeded evaluation on
  every task (same seeds, each task's own horizon), logged as
  ``eval/<task>/success_rate`` etc., with ``eval/success_rate`` the mean over the tasks
  (it picks ``best.pt``);
* :func:`task_results` and :func:`~lift3d_rl.training.video.record_task_videos` for
  ``summary.json`` and ``videos/<task>/``.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase

from lift3d_rl import keys
from lift3d_rl import metrics as M
from lift3d_rl.config import DataConfig, EnvConfig
from lift3d_rl.envs.task_list import task_configs
from lift3d_rl.runs.policy import one_policy_per_task_hint

__all__ = [
    "concat_task_demos",
    "load_task_splits",
    "task_results",
]

DataFactory = Callable[[EnvConfig, DataConfig], tuple[TensorDict, TensorDict]]


def _layout(td: TensorDictBase) -> dict[str, tuple[tuple[int, ...], torch.dtype]]:
    return {str(k): (tuple(v.shape[1:]), v.dtype)
            for k, v in td.items(include_nested=True, leaves_only=True)}


def concat_task_demos(parts: Sequence[TensorDictBase], tasks: Sequence[str],
                      split: str = "train") -> TensorDict:
    """One flat TensorDict of the tasks' demonstration steps, task after task.

    Episode ids (:data:`keys.EPISODE`) are offset so that they stay unique and contiguous
    across tasks (history windows never cross a task's episodes); every step gets its
    task's position in ``tasks`` as :data:`keys.TASK_INDEX` (balanced sampling and the
    per-task validation loss read it).

    Raises:
        ValueError: the tasks' datasets hold different keys, shapes or dtypes (the message
            names each difference).
    """
    ref = _layout(parts[0])
    out, offset = [], 0
    for i, (task, td) in enumerate(zip(tasks, parts, strict=True)):
        layout = _layout(td)
        if layout != ref:
            diff = sorted(k for k in set(ref) | set(layout) if ref.get(k) != layout.get(k))
            shown = "; ".join(f"{k}: {tasks[0]} {ref.get(k)}, {task} {layout.get(k)}"
                              for k in diff)
            raise ValueError(f"the {split} demos of {tasks[0]!r} and {task!r} differ in {shown} "
                             f"(shape, dtype per step); one policy needs one observation "
                             f"layout: {one_policy_per_task_hint(tasks)}")
        if keys.EPISODE in td.keys() and td.batch_size[0]:
            episode = td.get(keys.EPISODE)
            td = td.clone(recurse=False)  # shares every other tensor
            td.set(keys.EPISODE, episode - episode.min() + offset)
            offset = int(td.get(keys.EPISODE).max()) + 1
        td = td.clone(recurse=False)
        td.set(keys.TASK_INDEX, torch.full((td.batch_size[0], 1), i, dtype=torch.int64))
        out.append(td)
    return torch.cat(out)


def load_task_splits(data_factory: DataFactory, env_cfg: EnvConfig, data_cfg: DataConfig
                     ) -> tuple[TensorDict, TensorDict]:
    """``data_factory(env_cfg, data_cfg)`` for one task; for several, each task's splits
    (collected first if missing, as for one task) concatenated by :func:`concat_task_demos`."""
    if len(env_cfg.tasks) == 1:
        return data_factory(env_cfg, data_cfg)
    cfgs = task_configs(env_cfg)
    names = [c.task for c in cfgs]
    parts = [data_factory(c, data_cfg) for c in cfgs]
    return (concat_task_demos([p[0] for p in parts], names, "train"),
            concat_task_demos([p[1] for p in parts], names, "val"))


def task_results(rows: Sequence[Mapping[str, Any]], tasks: Sequence[str],
                 checkpoint_epoch: int) -> dict[str, dict[str, Any]]:
    """Per-task outcome of a multi-task run from its metric rows (``summary.json``: ``tasks``).

    ``best_success_rate``: the task's best evaluation (the max, as ``best`` is for a
    single-task run), at ``best_epoch``; ``last_success_rate``: its last evaluation;
    ``checkpoint_success_rate``: at ``checkpoint_epoch``, the epoch of ``best.pt`` (chosen
    by the mean over the tasks).
    """
    out: dict[str, dict[str, Any]] = {}
    for task in tasks:
        key = M.task_metric(task, M.EVAL_SUCCESS_RATE)
        evals = [(int(float(r[M.EPOCH])), float(r[key])) for r in rows
                 if r.get(key, "") != ""]
        best = max(evals, key=lambda e: e[1], default=(-1, float("nan")))
        at_ckpt = [v for e, v in evals if e == checkpoint_epoch]
        out[task] = {
            "best_success_rate": best[1], "best_epoch": best[0],
            "last_success_rate": evals[-1][1] if evals else float("nan"),
            "checkpoint_success_rate": at_ckpt[-1] if at_ckpt else float("nan"),
            "num_evals": len(evals),
        }
    return out


