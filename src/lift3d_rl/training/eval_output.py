"""Where an evaluation of a saved checkpoint writes, without ever replacing a user's file.

``output=`` names a new JSON file, or a directory (an existing one, or any path ending
in ``/``, created if needed): a file of this evaluation's own goes inside. An existing
file is refused before anything is played: it may be the checkpoint being evaluated, a
run's ``summary.json`` or an earlier evaluation, and evaluation output must not destroy
any of them.
"""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["output_problems", "output_target", "unused_path"]


def output_target(output: str | None) -> tuple[Path | None, bool]:
    """``(path, is_directory)`` of ``output=`` (``(None, False)``: not given).

    A trailing ``/`` says "a directory" even before it exists (``Path`` drops the slash,
    so ``output=results/`` would otherwise become a file named ``results``).

    Examples:
        >>> output_target("/nonexistent/results/")
        (PosixPath('/nonexistent/results'), True)
        >>> output_target("/nonexistent/results/e.json")
        (PosixPath('/nonexistent/results/e.json'), False)
    """
    if not output:
        return None, False
    seps = (os.sep, os.altsep) if os.altsep else (os.sep,)
    path = Path(output)
    return path, output.endswith(seps) or path.is_dir()


def output_problems(output: Path, checkpoint: Path) -> list[str]:
    """Why ``output=`` cannot receive the results JSON (``[]`` when it can).

    Examples:
        >>> output_problems(Path("/nonexistent/dir/new.json"), Path("best.pt"))
        []
    """
    if output.is_dir() or not (output.exists() or output.is_symlink()):
        return []
    what = ("the checkpoint being evaluated" if output.resolve() == checkpoint.resolve()
            else "a checkpoint" if output.suffix == ".pt"
            else "a run's summary" if output.name == "summary.json"
            else "an existing file")
    return [f"output={str(output)!r}: is {what}; evaluation never replaces a file. Name a new "
            f"file (e.g. output={str(output.with_name(output.stem + '_eval.json'))!r}) or a "
            "directory (the results go inside it)"]


def unused_path(path: Path) -> Path:
    """``path``, or ``<stem>-1<suffix>``, ``-2``, ... if it already exists."""
    candidate, k = path, 0
    while candidate.exists() or candidate.is_symlink():
        k += 1
        candidate = path.with_name(f"{path.stem}-{k}{path.suffix}")
    return candidate
