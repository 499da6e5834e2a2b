"""A run on disk -> its config and its policy module: what training writes, and evaluation,
reporting and deployment read.

* :mod:`~lift3d_rl.runs.rundir`: a run directory's files (:class:`RunDir`) and their writers;
  a directory given for its policy is its ``checkpoints/best.pt`` (:func:`checkpoint_file`);
* :mod:`~lift3d_rl.runs.checkpoint`: checkpoints written and read back verified, what kind
  of file a loaded one is (a stage-1 encoder is no policy);
* :mod:`~lift3d_rl.runs.config`: a checkpoint's saved config as its dataclass again;
* :mod:`~lift3d_rl.runs.policy`: the policy a config builds (sizes from the env's specs),
  with a checkpoint's weights restored;
* :mod:`~lift3d_rl.runs.device`: the ``torch.device`` a ``device=`` setting names.

Examples:
    >>> from lift3d_rl.runs import RunDir, load_checkpoint
    >>> payload = load_checkpoint(RunDir("runs/bc/2026-12-20").best)  # doctest: +SKIP
    >>> payload["counters"]["epoch"]  # doctest: +SKIP
"""

from __future__ import annotations

from lift3d_rl.runs.checkpoint import load_checkpoint, save_checkpoint
from lift3d_rl.runs.rundir import RunDir, RunDirError, checkpoint_file

__all__ = ["RunDir", "RunDirError", "checkpoint_file", "load_checkpoint", "save_checkpoint"]
