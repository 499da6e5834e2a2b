"""What a resumed or re-claimed run directory is checked for before any work.

* :func:`check_config_matches` -- a resume runs the config of its ``last.pt``: only the
  :data:`RESUMABLE_KEYS` may change, and :func:`resume_note` lists those that do.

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
from collections.abc import Iterator, Mapping
from typing import Any

from lift3d_rl.runs import checkpoint as ckpt
from lift3d_rl.runs.rundir import RunDir
from lift3d_rl.weights import CheckpointMismatchError

__all__ = ["EDITED_SUFFIX", "RESUMABLE_KEYS", "check_config_matches", "config_differences",
           "edited_config_note", "flatten_config", "resume_note", "say_how_to_resume",
           "verify_finished_run"]

EDITED_SUFFIX = ".edited"

# Config entries that may differ between an interrupted run and its resumption: they
# change where/how long/how visibly the run goes, not what it computes.
RESUMABLE_KEYS: tuple[str, ...] = (
    "resume",
    "overwrite",
    "run_dir",
    "optim.max_steps",
    "checkpoint_every_steps",
    "logger",
    "eval",  # the evaluation protocol may change; train() prints what changed
    "data.root",
    "data.collect_if_missing",
    "device",
    "env.device",
    "torch_threads",
    "eval.torch_threads",
    "compile",
)


def flatten_config(cfg: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """``{"optim": {"lr": 1e-3}} -> {"optim.lr": 1e-3}`` (lists are leaves)."""
    out: dict[str, Any] = {}
    for k, v in cfg.items():
        name = f"{prefix}{k}"
        if isinstance(v, Mapping):
            out.update(flatten_config(v, prefix=f"{name}."))
        else:
            out[name] = v
    return out


def config_differences(
    saved: Mapping[str, Any], current: Mapping[str, Any], ignore: tuple[str, ...] = RESUMABLE_KEYS
) -> dict[str, tuple[Any, Any]]:
    """Config entries that differ, ``{key: (saved, current)}``, skipping ``ignore`` prefixes."""
    a, b = flatten_config(saved), flatten_config(current)

    def ignored(key: str) -> bool:
        return any(key == p or key.startswith(p + ".") for p in ignore)

    keys = sorted(k for k in set(a) | set(b) if not ignored(k))
    missing = "<missing>"
    return {k: (a.get(k, missing), b.get(k, missing)) for k in keys
            if a.get(k, missing) != b.get(k, missing)}


def check_config_matches(saved: Mapping[str, Any], current: Mapping[str, Any]) -> None:
    """Raise if ``current`` changes anything but :data:`RESUMABLE_KEYS` of ``saved``.

    Raises:
        CheckpointMismatchError: listing each differing key with both values.
    """
    diff = config_differences(saved, current)
    if diff:
        lines = "\n".join(f"  {k}: checkpoint={a!r} config={b!r}" for k, (a, b) in diff.items())
        raise CheckpointMismatchError(
            "the config differs from the checkpoint's; resume with the same settings "
            f"(only {', '.join(RESUMABLE_KEYS)} may change):\n{lines}"
        )


_BOOKKEEPING = ("resume", "overwrite", "run_dir")


def resume_note(saved: Mapping[str, Any], current: Mapping[str, Any]) -> str | None:
    """A note listing the resumable settings a resume changes (``None`` if none do).

    Changes to ``eval.*`` are called out: evaluations from now on use the new protocol,
    while earlier ``metrics.csv`` rows and the ``best.pt`` chosen so far used the old one.
    """
    a, b = flatten_config(saved), flatten_config(current)
    missing = "<missing>"
    changed = {k: (a.get(k, missing), b.get(k, missing)) for k in sorted(set(a) | set(b))
               if a.get(k, missing) != b.get(k, missing)
               and not any(k == p or k.startswith(p + ".") for p in _BOOKKEEPING)}
    if not changed:
        return None
    lines = "; ".join(f"{k}: {x!r} -> {y!r}" for k, (x, y) in changed.items())
    note = f"[lift3d_rl] resuming with changed settings: {lines}."
    if any(k.startswith("eval.") for k in changed):
        note += (" The evaluation protocol changed: evaluations from now on use the new one; "
                 "earlier rows of metrics.csv and the best.pt chosen so far used the old one.")
    return note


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
        diff = config_differences(saved, on_disk, ignore=("resume", "overwrite"))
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
