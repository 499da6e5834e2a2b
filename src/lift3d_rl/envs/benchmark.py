"""Benchmark definitions (task lists, cameras, env settings) shipped as package YAML."""

from __future__ import annotations

from importlib import resources
from pathlib import Path
from typing import Any

__all__ = ["BENCHMARKS", "benchmark_path", "load_benchmark", "benchmark_tasks"]

BENCHMARKS: tuple[str, ...] = ("metaworld", "adroit")
"""Names accepted by :func:`load_benchmark` (files ``lift3d_rl/conf/envs/<name>.yaml``)."""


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
    """The benchmark definition as a plain dict.

    Keys: ``name``, ``suite``, ``groups`` (difficulty -> task list), ``tasks`` (all, in
    group order; added here), ``cameras``, ``env`` (EnvConfig fields), ``demos_per_task``,
    ``demo_steps``.
    """
    import yaml

    with benchmark_path(name).open() as f:
        data: dict[str, Any] = yaml.safe_load(f)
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
