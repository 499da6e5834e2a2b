"""Run directories that are never reused by accident, and the files written into them.

A run directory holds one run's results. :func:`claim_run_dir` decides which directory a
run uses and makes sure nothing is lost:

- the default name is unique per run (microseconds, plus a suffix if it exists anyway);
- a directory that already holds results (a checkpoint, ``metrics.csv``,
  ``summary.json``) is only reused with ``resume=<dir>`` / ``resume=auto`` (continue it)
  or ``overwrite=true`` (replace it); ``resume=auto`` on a run killed before its first
  ``last.pt`` starts it again (there is nothing to continue from);
- while a run trains, its directory is locked (``fcntl.flock`` on ``.lock``, released when
  the process ends, even by a crash), so two processes never write into one directory.

Under DDP rank 0 decides and broadcasts, so every rank uses the same directory.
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
from lift3d_rl.config.store import AUTO
from lift3d_rl.training import distributed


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


def default_run_root(exp_name: str) -> Path:
    """``runs/<exp_name>/<date_time_microseconds>`` (unique per run in practice)."""
    return Path("runs") / exp_name / datetime.now().strftime("%Y-%m-%d_%H-%M-%S-%f")


def _hydra_output_dir() -> str | None:
    try:
        from hydra.core.hydra_config import HydraConfig

        return HydraConfig.get().runtime.output_dir if HydraConfig.initialized() else None
    except ImportError:
        return None


def _unique(root: Path) -> Path:
    """Create ``root``, else ``root-1``, ``root-2``, ... exclusively (``mkdir`` is atomic).

    Two processes that race for one default name (same microsecond, a parallel sweep)
    get two directories: only one ``mkdir`` of a name succeeds.
    """
    candidate, k = root, 0
    while True:
        try:
            candidate.mkdir(parents=True, exist_ok=False)
            return candidate
        except FileExistsError:
            k += 1
            candidate = root.with_name(f"{root.name}-{k}")


def _decide(resume: str | None, run_dir: str | None, overwrite: bool,
            exp_name: str) -> tuple[str, str]:
    """(directory, mode) with mode in {"fresh", "resume", "finished", "restart"}."""
    if resume and resume != AUTO:
        run = RunDir(resume)
        if not run.last.is_file():
            raise FileNotFoundError(
                f"resume={resume!r}: no checkpoints/last.pt there (start a new run without "
                "resume=, or point resume= at a run directory)"
            )
        return str(run.root), "resume"
    explicit = run_dir or _hydra_output_dir()
    if resume == AUTO:
        if not explicit:
            raise ValueError("resume=auto needs run_dir=<dir> (or a hydra output dir)")
        run = RunDir(explicit)
        if run.is_finished() and not overwrite:
            return str(run.root), "finished"
        if run.last.is_file() and not overwrite:
            return str(run.root), "resume"
        if run.results() and not overwrite:
            # killed before its first last.pt (a best.pt or metrics row may precede it):
            # nothing to continue from, so the job starts again (a sweep loses no run)
            print(f"[lift3d_rl] {run.root}: interrupted before its first checkpoint; "
                  "starting it again")
            return str(run.root), "restart"
    if explicit:
        run = RunDir(explicit)
        found = run.results()
        if found and not overwrite:
            names = ", ".join(str(p.relative_to(run.root)) for p in found)
            raise RunDirError(
                f"run_dir {run.root} already holds a run ({names}); continue it with "
                f"resume={run.root}, replace it with overwrite=true, or choose another run_dir"
            )
        return str(run.root), "fresh"
    return str(_unique(default_run_root(exp_name))), "fresh"


def claim_run_dir(resume: str | None, run_dir: str | None, overwrite: bool,
                  exp_name: str) -> tuple[RunDir, str]:
    """Pick the run directory, lock it (rank 0), and say how the run uses it.

    Args:
        resume: ``cfg.resume`` (a run dir, ``"auto"`` or ``None``).
        run_dir: ``cfg.run_dir`` (``None``: hydra's output dir, else a unique default).
        overwrite: ``cfg.overwrite``: replace results already in the directory.
        exp_name: ``cfg.logger.exp_name`` (names the default directory).

    Returns:
        ``(run, mode)``; mode is ``"fresh"``, ``"resume"`` or ``"finished"`` (``resume=auto``
        on a run that already wrote its summary: nothing to do).

    Raises:
        RunDirError: the directory holds results and neither resume nor overwrite was
            asked, or another live process trains in it.
        FileNotFoundError: ``resume=<dir>`` without ``checkpoints/last.pt``.
    """
    decision: tuple[str, str] | BaseException
    if distributed.current().is_main:
        try:
            root, mode = _decide(resume, run_dir, overwrite, exp_name)
            run = RunDir(root)
            if mode != "finished":
                run.acquire()  # before clearing: a live run's files are never touched
                if (mode == "fresh" and overwrite) or mode == "restart":
                    run.clear_results()
                    mode = "fresh"
            decision = (root, mode)
        except (RunDirError, FileNotFoundError, ValueError) as err:
            decision = err
        keep = run if not isinstance(decision, BaseException) else None
    else:
        decision, keep = ("", ""), None
    decision = distributed.broadcast_object(decision)
    if isinstance(decision, BaseException):
        raise decision
    root, mode = decision
    return (keep if keep is not None else RunDir(root)), mode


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
