"""What a resumed or re-claimed run directory is checked for before any work.

* :func:`edited_config_note` -- ``config.yaml`` is a record, not an input: a resume runs
  the command line's config (which must match ``last.pt``'s). When the file was edited
  by hand since it was written, the edited copy is kept as ``config.yaml.edited`` and a
  note says which config wins and how to apply the edits (as overrides).
* :func:`say_how_to_resume` -- Ctrl-C (or SIGTERM turned into ``KeyboardInterrupt``)
  during training ends with one line naming the checkpoint and the ``resume=`` to pass, and
  with the ``KeyboardInterrupt`` itself (not an error raised while unwinding from it).
* :func:`verify_finished_run` -- ``resume=auto`` on a finished run returns its summary
  only after its own checkpoints pass their digests, and with ``run_dir`` pointing at
  *this* directory (a copied run's summary names the original's).
"""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Iterator
from typing import Any

from lift3d_rl.runs import checkpoint as ckpt
from lift3d_rl.runs.rundir import RunDir

__all__ = ["EDITED_SUFFIX", "edited_config_note", "say_how_to_resume", "verify_finished_run"]

EDITED_SUFFIX = ".edited"


def edited_config_note(run: RunDir, saved: dict[str, Any]) -> str | None:
    """A note when ``run.config`` differs from the config in ``last.pt`` (else ``None``).

    The hand-edited file is renamed to ``config.yaml.edited`` (the run rewrites
    ``config.yaml`` with the config it actually uses).
    """
    if not run.config.is_file():
        return None
    import yaml

    try:
        on_disk = yaml.safe_load(run.config.read_text())
    except (OSError, yaml.YAMLError):
        on_disk = None
    if not isinstance(on_disk, dict):
        diff: dict[str, Any] = {"config.yaml": ("unreadable", "")}
    else:
        diff = ckpt.config_differences(saved, on_disk, ignore=("resume", "overwrite"))
    if not diff:
        return None
    kept = run.config.with_name(run.config.name + EDITED_SUFFIX)
    os.replace(run.config, kept)
    edits = " ".join(f"{k}={b!r}" for k, (_, b) in list(diff.items())[:6])
    return (f"[lift3d_rl] {run.config} was edited since the run wrote it ({len(diff)} "
            f"entries, e.g. {edits}); a resume uses the command line's config, which must "
            f"match checkpoints/last.pt, not config.yaml. The edited file is kept as {kept}; "
            "to change a resumable setting (eval.*, optim.epochs/max_steps, logger.*), pass it "
            "on the command line")


def verify_finished_run(run: RunDir) -> dict[str, Any]:
    """The summary of a finished run, after checking its checkpoints (digests, weights).

    Raises:
        CheckpointCorruptedError: a checkpoint of this directory is damaged.
        FileNotFoundError: the run has a summary but no ``checkpoints/last.pt``.
    """
    if not run.last.is_file():
        raise FileNotFoundError(
            f"{run.root} has a summary.json but no checkpoints/last.pt (copied without its "
            "checkpoints?); copy them too, or start it again with overwrite=true")
    for path in (run.last, run.best):
        if path.is_file():
            ckpt.load_checkpoint(path)
    summary = run.read_summary()
    recorded = summary.get("run_dir")
    if recorded is not None and os.path.abspath(recorded) != os.path.abspath(run.root):
        summary["copied_from"] = recorded
        summary["run_dir"] = str(run.root)
        print(f"[lift3d_rl] {run.root} is a copy of {recorded}; its own checkpoints were "
              "verified", flush=True)
    return summary


def _interrupted(err: BaseException) -> bool:
    """``err`` is, or was raised while handling, a ``KeyboardInterrupt``."""
    seen: set[int] = set()
    cur: BaseException | None = err
    while cur is not None and id(cur) not in seen:
        if isinstance(cur, KeyboardInterrupt):
            return True
        seen.add(id(cur))
        cur = cur.__cause__ or cur.__context__
    return False


@contextlib.contextmanager
def say_how_to_resume(run: RunDir) -> Iterator[None]:
    """On an interruption, print how to resume ``run`` and re-raise a ``KeyboardInterrupt``."""
    try:
        yield
    except BaseException as err:
        if not _interrupted(err):
            raise
        if run.last.is_file():
            how = (f"the last checkpoint is {run.last}; resume with: resume={run.root} (add "
                   "checkpoint_every_steps=N for resume points inside an epoch)")
        else:
            how = (f"no checkpoint was written yet; start it again with: resume=auto "
                   f"run_dir={run.root}")
        print(f"[lift3d_rl] interrupted; {how}", file=sys.stderr, flush=True)
        if isinstance(err, KeyboardInterrupt):
            raise
        raise KeyboardInterrupt(str(err)) from None  # not the error raised while unwinding
