"""Reporting: what the runs give, as the paper shows it.

* :mod:`~lift3d_rl.reporting.runs`: run directories as the tables read them (the run
  format, method labels, the paper's rows, loading runs);
* :mod:`~lift3d_rl.reporting.tables`: the results tables (Markdown, CSV) and success
  curves (``recipes/summarize.py``);
* :mod:`~lift3d_rl.reporting.robustness`: the perturbed-evaluation table (success per
  ``eval.perturb`` factor, drops; ``recipes/summarize.py --robustness``);
* :mod:`~lift3d_rl.reporting.catalog`: the catalogue of suites, tasks, encoders,
  backbones, heads and method presets (``recipes/list.py``).
"""

from __future__ import annotations

from lift3d_rl.reporting.layout import Tables
from lift3d_rl.reporting.runs import (
    RUN_FORMAT,
    Run,
    find_run_dirs,
    load_run,
    load_runs,
    method_label,
    paper_rows,
    suite_tasks,
)
from lift3d_rl.reporting.tables import build_tables, write_outputs

__all__ = [
    "RUN_FORMAT",
    "Run",
    "Tables",
    "build_tables",
    "find_run_dirs",
    "load_run",
    "load_runs",
    "method_label",
    "paper_rows",
    "suite_tasks",
    "write_outputs",
]
