"""Config checks' shared ground floor: :class:`ConfigError` and small predicates.

Each layer checks its own config sections next to its own registries
(:mod:`lift3d_rl.envs.checks`, :mod:`lift3d_rl.data.checks`, :mod:`lift3d_rl.models.checks`,
:mod:`lift3d_rl.training.checks`); the recipes' whole-config checks aggregate them where
they are used. Every predicate returns a list of problems, each naming its option, its
value and what is allowed, so one pass reports them all.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import torch

__all__ = [
    "ConfigError",
    "at_least",
    "choice",
    "device_problems",
    "fraction",
    "optional_at_least",
    "raise_problems",
    "unique",
    "writable_problem",
]


class ConfigError(ValueError):
    """Invalid config options; the message lists every one with its value and the fix."""

    def __init__(self, problems: Sequence[str]) -> None:
        self.problems = list(problems)
        n = len(self.problems)
        head = "an invalid option" if n == 1 else f"{n} invalid options"
        super().__init__(f"{head} (nothing was run):\n  " + "\n  ".join(self.problems))



def raise_problems(problems: Iterable[str]) -> None:
    """Raise :class:`ConfigError` listing ``problems`` (empty entries dropped), if any."""
    found = [p for p in problems if p]
    if found:
        raise ConfigError(found)


def at_least(value: Any, low: int | float, option: str) -> list[str]:
    """``option=value`` must be a number ``>= low``."""
    if value is None or isinstance(value, bool) or not isinstance(value, int | float) \
            or not value >= low:
        return [f"{option}={value!r}: must be >= {low}"]
    return []


def optional_at_least(value: Any, low: int, option: str) -> list[str]:
    """``option=value`` must be ``None`` or an integer ``>= low``."""
    if value is None or (isinstance(value, int) and not isinstance(value, bool) and value >= low):
        return []
    return [f"{option}={value!r}: must be >= {low} or null"]


def fraction(value: float, option: str, *, closed: bool = False) -> list[str]:
    """``option=value`` must lie in ``[0, 1)`` (``[0, 1]`` if ``closed``)."""
    ok = isinstance(value, int | float) and (0 <= value <= 1 if closed else 0 <= value < 1)
    return [] if ok else [f"{option}={value!r}: must be in [0, 1{']' if closed else ')'}"]


def choice(value: Any, choices: Iterable[Any], option: str) -> list[str]:
    """``option=value`` must be one of ``choices`` (the message lists them)."""
    valid = sorted(choices, key=str)
    return [] if value in valid else [f"{option}={value!r}: unknown; expected one of {valid}"]


def device_problems(value: str, option: str) -> list[str]:
    """``option=value`` must be a torch device this machine has."""
    try:
        dev = torch.device(value)
    except (RuntimeError, TypeError) as err:
        return [f"{option}={value!r}: not a torch device ({err})"]
    if dev.type == "cuda" and not torch.cuda.is_available():
        return [f"{option}={value!r}: CUDA is not available on this machine; use {option}=cpu"]
    return []


def writable_problem(path: str | os.PathLike, option: str) -> str | None:
    """Why ``path`` (a directory to create or write into) is not writable, or ``None``.

    Probes the nearest existing ancestor by creating (and deleting) a temporary file:
    permission bits alone are wrong for root and for read-only mounts.
    """
    target = Path(path).absolute()
    existing = target
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    if not existing.is_dir():
        return f"{option}={str(path)!r}: {existing} is a file, not a directory"
    try:
        with tempfile.TemporaryFile(dir=existing):
            pass
    except OSError as err:
        return (f"{option}={str(path)!r}: cannot write into {existing} ({err.strerror or err}); "
                f"point {option} at a writable directory")
    return None


def unique(problems: list[str]) -> list[str]:
    """``problems`` without repeats, in order (the same problem found for several tasks)."""
    return list(dict.fromkeys(problems))
