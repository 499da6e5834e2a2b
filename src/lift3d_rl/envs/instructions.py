"""The instruction of a task: the text that names it to a conditioned policy.

A task's instruction is its ``descriptions`` entry in the benchmark definition
(``envs/metaworld.yaml``), the very text stage 1 gives CLIP for each task's frames, so a
text-conditioned policy and the affordance maps read the same words. A task without a
description (a suite whose definition lists none) falls back to its name with the dashes
as spaces ("door" -> "door").

Examples:
    >>> task_instruction("metaworld", "drawer-open")
    'pull the green drawer open by its handle'
"""

from __future__ import annotations

import functools

from lift3d_rl.envs.benchmark import BENCHMARKS, load_benchmark

__all__ = ["task_instruction", "task_instructions"]


@functools.cache
def _descriptions(suite: str) -> dict[str, str]:
    if suite not in BENCHMARKS:
        return {}
    return {str(k): str(v) for k, v in (load_benchmark(suite).get("descriptions") or {}).items()}


def task_instruction(suite: str, task: str) -> str:
    """The instruction of ``task`` in ``suite`` (its description, else its name)."""
    return _descriptions(suite).get(task, task.replace("-", " "))


def task_instructions(suite: str, tasks: list[str]) -> list[str]:
    """:func:`task_instruction` of each task, in order."""
    return [task_instruction(suite, t) for t in tasks]
