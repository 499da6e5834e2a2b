"""What a person sees on the console: one message channel, progress that suits the output.

* :func:`say` prints a ``[lift3d_rl]`` line once: through :mod:`logging` when logging is
  configured (hydra's console + ``.log`` file), else on stdout; never both.
* :func:`progress` is a tqdm bar on a terminal; when stderr is redirected (a file, a
  cluster log) it is silent, and the loops print one summary line per epoch and per
  evaluation instead (:func:`epoch_line`, :func:`eval_line`), so a log stays readable.

The command-line tools (``[project.scripts]``: ``lift3d-serve``, ``lift3d-import-lerobot``,
...) share one convention. Each is a module with ``main(argv: Sequence[str] | None = None)
-> int`` that runs as its console script and as ``python -m <module>`` alike:

* its parser comes from :func:`command_parser`: ``prog`` is the console script's name, and
  ``--help`` ends with the ``python -m`` spelling;
* ``main`` returns the exit status: :data:`OK` (0), or :data:`USAGE` (2) after :func:`fail`
  printed ``error: ...`` on stderr for a user error (a bad file, a value that cannot be
  right), without a traceback; argparse itself exits with 2 on a malformed command line and
  0 after ``--help``; a bug keeps its traceback;
* its result (a path, a table, a status line) goes to stdout through :func:`emit`, so it
  can be piped; progress and logging go to stderr;
* its module ends with ``if __name__ == "__main__": raise SystemExit(main())``.
"""

from __future__ import annotations

import argparse
import logging
import math
import sys
from collections.abc import Iterable, Mapping
from typing import Any

from tqdm.auto import tqdm

from lift3d_rl import metrics as M

PREFIX = "[lift3d_rl]"
OK = 0  # a command-line tool's exit status: done
USAGE = 2  # argparse's status for a bad command line; the tools' for every user error
logger = logging.getLogger("lift3d_rl")


def is_terminal() -> bool:
    """True when stderr (where tqdm draws) is an interactive terminal."""
    try:
        return sys.stderr.isatty()
    except (AttributeError, ValueError):  # replaced or closed stream
        return False


def _logging_configured() -> bool:
    """True when a handler would show ``logger.info`` (hydra installs root handlers)."""
    return logger.isEnabledFor(logging.INFO) and logger.hasHandlers()


def say(message: str) -> None:
    """Show ``message`` once: logged at INFO when logging is configured, else printed.

    Printing while a tqdm bar is drawn goes through ``tqdm.write`` so the bar stays intact.
    """
    if _logging_configured():
        logger.info(message)
    else:
        tqdm.write(f"{PREFIX} {message}", file=sys.stdout)


def progress(iterable: Iterable | None = None, *, desc: str, total: int | None = None,
             leave: bool = True, disable: bool = False, unit: str = "it") -> tqdm:
    """A tqdm bar on a terminal; disabled (no output at all) when stderr is redirected."""
    return tqdm(iterable, desc=desc, total=total, leave=leave, unit=unit,
                disable=disable or not is_terminal(), dynamic_ncols=True)


def _num(value: Any, fmt: str = ".4g") -> str:
    if isinstance(value, int | float) and math.isfinite(value):
        return format(value, fmt)
    return "n/a"


def step_postfix(loss: float, lr: float, samples_per_s: float) -> dict[str, str]:
    """The steps bar's postfix: running loss, learning rate, training throughput."""
    return {"loss": _num(loss), "lr": _num(lr, ".2e"), "samples/s": _num(samples_per_s, ".0f")}


def _present(row: Mapping[str, Any], spec: tuple[tuple[str, str, str], ...]) -> list[str]:
    """``template.format(value)`` for each ``(key, template, number format)`` in ``row``."""
    return [template.format(_num(row[key], fmt)) for key, template, fmt in spec if key in row]


def epoch_line(row: Mapping[str, Any], epochs: int) -> str:
    """``epoch 3/10 | step 120 | loss 0.0123 | lr 1.00e-04 | 850 samples/s | 12.1 s``."""
    parts = [f"epoch {int(row[M.EPOCH])}/{epochs}", f"step {int(row[M.STEP])}"]
    parts += _present(row, ((M.TRAIN_LOSS, "loss {}", ".4g"), (M.TRAIN_LR, "lr {}", ".2e"),
                            (M.TIME_TRAIN_SAMPLES_PER_S, "{} samples/s", ".0f"),
                            (M.TIME_EPOCH, "{} s", ".1f")))
    return " | ".join(parts)


def eval_line(row: Mapping[str, Any], *, best: float, best_epoch: int, score_key: str) -> str:
    """``eval @ epoch 3 | success 84.0% (21/25) | best 88.0% @ 2 | val loss 0.0101 | ...``.

    Success rates are shown in percent with the episode count; any other score (the MAE's
    ``val/loss``) by name.
    """
    parts = [f"eval @ epoch {int(row[M.EPOCH])}"]
    if M.EVAL_SUCCESS_RATE in row:
        rate = row[M.EVAL_SUCCESS_RATE]
        n = row.get(M.EVAL_NUM_EPISODES)
        count = f" ({round(rate * n)}/{int(n)})" if isinstance(n, int | float) and n else ""
        parts.append(f"success {100 * rate:.1f}%{count}")
    percent = score_key == M.EVAL_SUCCESS_RATE
    best_text = f"{100 * best:.1f}%" if percent and math.isfinite(best) else _num(best)
    parts.append(f"best {best_text} @ {best_epoch}")
    parts += _present(row, ((M.VAL_LOSS, "val loss {}", ".4g"),
                            (M.EVAL_EPISODE_LENGTH, "ep len {}", ".1f"),
                            (M.EVAL_ENV_STEPS_PER_S, "{} env steps/s", ".0f"),
                            (M.TIME_EVAL, "{} s", ".1f")))
    return " | ".join(parts)


def command_parser(script: str, module: str, description: str) -> argparse.ArgumentParser:
    """The argument parser of the console script ``script`` (also ``python -m module``)."""
    return argparse.ArgumentParser(prog=script, description=description,
                                   epilog=f"Also run as: python -m {module}")


def fail(err: BaseException | str) -> int:
    """Print ``error: <err>`` on stderr; return :data:`USAGE`, a tool's status for a user
    error (``return console.fail(err)`` in its ``main``)."""
    print(f"error: {err}", file=sys.stderr)
    return USAGE


def emit(text: str) -> None:
    """Write a tool's result to stdout, flushed (a server's status line shows at once)."""
    print(text.rstrip("\n"), flush=True)
