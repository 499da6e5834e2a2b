"""The one convention of the package's command-line tools (``[project.scripts]``).

Each tool is a module with ``main(argv: Sequence[str] | None = None) -> int`` that runs as
its console script (``lift3d-serve``, ...) and as ``python -m <module>`` alike:

* the parser comes from :func:`parser`: ``prog`` is the console script's name, and the
  ``--help`` text ends with the ``python -m`` spelling;
* ``main`` returns the exit status: :data:`OK` (0), or :data:`USAGE` (2) after
  :func:`fail` printed one ``error: ...`` line on stderr for a user error (a bad file, an
  option that cannot be right), without a traceback; argparse itself exits with 2 for a
  malformed command line and 0 for ``--help``; a bug keeps its traceback;
* results go to stdout through :func:`emit` (a path, a table, a status line), so they can
  be piped; progress and logging go to stderr.

The ``if __name__ == "__main__":`` line of every tool is ``raise SystemExit(main())``.
"""

from __future__ import annotations

import argparse
import sys

__all__ = ["OK", "USAGE", "emit", "fail", "parser"]

OK = 0
USAGE = 2  # argparse's status for a bad command line; ours for every user error too


def parser(script: str, module: str, description: str) -> argparse.ArgumentParser:
    """The argument parser of the console script ``script`` (also ``python -m module``)."""
    return argparse.ArgumentParser(prog=script, description=description,
                                   epilog=f"Also run as: python -m {module}")


def fail(err: BaseException | str) -> int:
    """Print ``error: <err>`` (one line per line of the message) on stderr; return
    :data:`USAGE`, the status ``main`` returns for a user error."""
    print(f"error: {err}", file=sys.stderr)
    return USAGE


def emit(text: str) -> None:
    """Write a tool's result to stdout (flushed: a server's status line must show at once)."""
    print(text.rstrip("\n"), flush=True)
