"""Which run directory a run uses: never one reused by accident (:func:`claim_run_dir`).

A run directory (:class:`~lift3d_rl.runs.rundir.RunDir`) holds one run's results.
:func:`claim_run_dir` decides which directory a run uses and makes sure nothing is lost:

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

from datetime import datetime
from pathlib import Path

from lift3d_rl.config.store import AUTO
from lift3d_rl.runs.rundir import RunDir, RunDirError
from lift3d_rl.training import distributed

__all__ = ["claim_run_dir", "default_run_root"]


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
