"""Benchmark definitions (task lists, cameras, env settings) shipped as package YAML.

One file per suite of :data:`lift3d_rl.envs.suite.SUITES`, ``lift3d_rl/conf/envs/<name>.yaml``
(symlinked as ``envs/<name>.yaml`` at the repository root). Keys:

* ``name``, ``title`` (as printed in tables), ``package`` (what it runs on);
* ``tasks`` (optional: default, the tasks of ``groups`` in order) and ``groups`` (label ->
  tasks: the difficulty groups or the paper's task set, averaged in the results tables);
* ``table``: ``groups`` (the overview table shows group means) or ``tasks`` (one by one);
* ``cameras``: the paper's cameras (scores are averaged over them);
* ``env``: EnvConfig defaults of every task; ``task_env``: per-task EnvConfig defaults;
* ``demos``: ``source`` (``scripted`` or a Minari dataset id with ``{task}``),
  ``episodes`` and ``steps`` per task as in the paper.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path
from typing import Any

from lift3d_rl.envs.registry import SUITES

__all__ = ["BENCHMARKS", "benchmark_path", "load_benchmark", "benchmark_tasks"]

BENCHMARKS: tuple[str, ...] = tuple(SUITES)
"""Names accepted by :func:`load_benchmark` (files ``lift3d_rl/conf/envs/<name>.yaml``)."""
_REQUIRED = ("name", "title", "groups", "table", "cameras", "env", "demos")


def benchmark_path(name: str = "metaworld") -> Path:
    """Path of the benchmark YAML, inside the installed package (editable or not).

    Raises:
        ValueError: unknown benchmark name; lists the valid ones.
    """
    if name not in BENCHMARKS:
        raise ValueError(f"unknown benchmark {name!r}; expected one of {list(BENCHMARKS)}")
    path = Path(str(resources.files("lift3d_rl") / "conf" / "envs" / f"{name}.yaml"))
    if not path.is_file():
        raise FileNotFoundError(f"{path} is missing: reinstall lift3d_rl (package data)")
    return path


def load_benchmark(name: str = "metaworld") -> dict[str, Any]:
    """The benchmark definition as a plain dict (keys: see the module docstring).

    ``tasks`` is filled in from ``groups`` when the file does not list it.

    Raises:
        ValueError: unknown name, or a file lacking a required key (named).
    """
    import yaml

    with benchmark_path(name).open() as f:
        data: dict[str, Any] = yaml.safe_load(f)
    missing = [k for k in _REQUIRED if k not in data]
    if missing:
        raise ValueError(f"benchmark definition {benchmark_path(name)} lacks {missing}")
    if "tasks" not in data:
        data["tasks"] = [t for group in data["groups"].values() for t in group]
    return data


def benchmark_tasks(name: str = "metaworld", group: str | None = None) -> list[str]:
    """Task names of a benchmark, optionally of one difficulty group.

    Raises:
        ValueError: unknown group; lists the valid groups.
    """
    data = load_benchmark(name)
    if group is None:
        return list(data["tasks"])
    if group not in data["groups"]:
        raise ValueError(f"unknown group {group!r}; expected one of {list(data['groups'])}")
    return list(data["groups"][group])
