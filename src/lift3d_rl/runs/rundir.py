"""A run directory's files: :class:`RunDir` names them, the writers below write them.

Training writes a run directory (its claim, which directory and whether it may be reused,
is :mod:`lift3d_rl.training.claim`); evaluation, reporting and deployment read it, e.g. a
directory given for its policy is its ``checkpoints/best.pt`` (:func:`checkpoint_file`).
"""

from __future__ import annotations

import json
import math
import os
import shutil
from datetime import datetime
from pathlib import Path
from typing import Any

from lift3d_rl.atomic import write_text_atomic

__all__ = ["RunDir", "RunDirError", "checkpoint_file", "write_config_yaml", "write_json_atomic"]


class RunDirError(RuntimeError):
    """A run directory cannot be used as asked (it holds results, or another run owns it)."""


class RunDir:
    """Paths of one run's outputs (``config.yaml``, checkpoints, metrics, plot, videos)."""

    def __init__(self, root: str | os.PathLike) -> None:
        self.root = Path(root)
        self.config = self.root / "config.yaml"
        self.checkpoints = self.root / "checkpoints"
        self.last = self.checkpoints / "last.pt"
        self.best = self.checkpoints / "best.pt"
        self.metrics = self.root / "metrics.csv"
        self.plot = self.root / "success_rate.png"
        self.videos = self.root / "videos"
        self.summary = self.root / "summary.json"
        self.lock = self.root / ".lock"
        self._lock_fd: int | None = None

    def results(self) -> list[Path]:
        """The result files already present (empty for a fresh directory)."""
        found = [p for p in (self.last, self.best, self.metrics, self.summary) if p.exists()]
        if self.checkpoints.is_dir():
            found += [p for p in sorted(self.checkpoints.glob("*.pt")) if p not in found]
        return found

    def is_finished(self) -> bool:
        """True when the run wrote its ``summary.json`` (written last)."""
        return self.summary.is_file()

    def read_summary(self) -> dict[str, Any]:
        return json.loads(self.summary.read_text())

    def acquire(self) -> None:
        """Lock the directory for this process; raises if another live process holds it."""
        import fcntl

        self.root.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.lock, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            owner = os.read(fd, 200).decode(errors="replace").strip() or "unknown"
            os.close(fd)
            raise RunDirError(
                f"another process is training in {self.root} ({owner}); wait for it, or "
                "choose another run_dir"
            ) from None
        os.ftruncate(fd, 0)
        os.write(fd, f"pid {os.getpid()} on {os.uname().nodename} since "
                     f"{datetime.now():%Y-%m-%d %H:%M:%S}".encode())
        self._lock_fd = fd

    def release(self) -> None:
        if self._lock_fd is not None:
            os.close(self._lock_fd)  # closing drops the flock
            self._lock_fd = None

    def clear_results(self) -> None:
        """Remove what an earlier run wrote (``overwrite=true``)."""
        for p in (self.metrics, self.summary, self.config, self.plot):
            p.unlink(missing_ok=True)
        for d in (self.checkpoints, self.videos, self.root / "logs"):
            shutil.rmtree(d, ignore_errors=True)


def checkpoint_file(path: str | Path) -> Path:
    """``path`` itself, or for a run directory its ``checkpoints/best.pt`` (or ``best.pt``).

    A directory without a best checkpoint is returned unchanged, and
    :func:`~lift3d_rl.training.checks.check_eval_config` names the checkpoints it does hold.
    """
    path = Path(path)
    if path.is_dir():
        for candidate in (path / "checkpoints" / "best.pt", path / "best.pt"):
            if candidate.is_file():
                return candidate
    return path


def write_config_yaml(cfg: Any, path: Path) -> None:
    """The resolved config (a dataclass) as YAML (temp file + rename)."""
    from omegaconf import OmegaConf

    write_text_atomic(OmegaConf.to_yaml(OmegaConf.structured(cfg)), path)


def write_json_atomic(data: dict[str, Any], path: Path) -> None:
    """``data`` as indented JSON (non-finite floats as ``null``), temp file + rename."""
    write_text_atomic(json.dumps(_finite(data), indent=2, sort_keys=True) + "\n", path)


def _finite(x: Any) -> Any:
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: _finite(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_finite(v) for v in x]
    return x
