"""Turn run directories into the paper's results tables (Markdown, CSV) and curves (PNG).

A run directory is what :func:`lift3d_rl.training.train` writes; the fields read here are
named once in :data:`RUN_FORMAT`. Runs are grouped by *method* (see :func:`method_label`),
task, camera and seed. A table cell is the mean over the expected cameras x seeds; a
cell with any expected run missing shows ``n/a (missing: corner2 seed 1)`` instead of a
mean over whatever happens to be there, and a group mean over an incomplete cell is
``n/a`` too. Success rates are printed in percent.

Runs of several suites (``env.suite``) share one table, laid out as the paper does: the
overview table shows MetaWorld's difficulty groups and mean next to Adroit's hammer,
door, pen and mean (Table 4), the per-task table each suite's tasks and mean (Table 6).
What a suite contributes comes from its benchmark definition (``envs/<suite>.yaml``:
``title``, ``groups``, ``table``). Tasks of suites other than MetaWorld are named
``<suite>/<task>`` (MetaWorld and Adroit both have a ``hammer``).

Where the benchmark definition ships the paper's numbers (``envs/metaworld.yaml``:
``paper``, Table 6 per task), a method whose runs name it (``policy.method``, set by the
method presets) and match a paper row's ``method`` also gets an "against the paper"
table: our best success next to the paper's per task and group, the difference, and how
many evaluations our "best" is the maximum of.

Examples:
    >>> from lift3d_rl.reporting import load_runs, build_tables  # doctest: +SKIP
    >>> tables = build_tables(load_runs(["runs/sweep"]))  # doctest: +SKIP
    >>> print(tables.markdown())  # doctest: +SKIP

The pieces: :mod:`~lift3d_rl.reporting.cells` (a cell's mean or what it misses),
:mod:`~lift3d_rl.reporting.layout` (:class:`Tables`: the columns and the Markdown/CSV
text), :mod:`~lift3d_rl.reporting.curves` (the PNG); this module aggregates runs into
them (:func:`build_tables`) and writes the outputs (:func:`write_outputs`).
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Sequence
from pathlib import Path

from lift3d_rl.atomic import write_text_atomic
from lift3d_rl.envs.benchmark import BENCHMARKS
from lift3d_rl.reporting.cells import Cell, group_cell, mean_key, task_cell
from lift3d_rl.reporting.curves import plot_curves
from lift3d_rl.reporting.layout import Tables
from lift3d_rl.reporting.runs import (
    METRICS,
    OVERVIEW_ORDER,
    PaperRow,
    Run,
    paper_rows,
    suite_groups,
    suite_of,
    suite_order,
)


def _task_order(tasks: Iterable[str], groups: dict[str, tuple[str, ...]]) -> list[str]:
    """Suites in Table 4 order; in a suite, its benchmark (group) order, then the rest."""
    bench = [t for g in groups.values() for t in g]
    tasks = set(tasks)
    out = []
    for suite in suite_order({suite_of(t) for t in tasks}, OVERVIEW_ORDER):
        mine = {t for t in tasks if suite_of(t) == suite}
        out += [t for t in bench if t in mine] + sorted(mine - set(bench))
    return out


def _default_groups(tasks: Iterable[str]) -> dict[str, tuple[str, ...]]:
    """The groups of every suite the tasks belong to."""
    out: dict[str, tuple[str, ...]] = {}
    for suite in suite_order({suite_of(t) for t in tasks}, OVERVIEW_ORDER):
        if suite in BENCHMARKS:
            out |= suite_groups(suite)
    return out


def _cells(runs: Sequence[Run], methods: Sequence[str], tasks: Sequence[str],
           suite_cameras: dict[str, list[str]], seeds: Sequence[int],
           groups: dict[str, tuple[str, ...]]
           ) -> tuple[dict[tuple[str, str, str], Cell], dict[tuple[str, str, str], Cell]]:
    """Every ``(metric, method, task)`` cell over the expected cameras and seeds, and every
    ``(metric, method, group)`` cell: the groups, the mean and (several suites) each
    suite's mean."""
    suites = {suite_of(t) for t in tasks}
    index = {(r.method, r.task, r.camera, r.seed): r for r in runs if r.finished}
    task_cells: dict[tuple[str, str, str], Cell] = {}
    group_cells: dict[tuple[str, str, str], Cell] = {}
    means = [("Mean", tuple(tasks))]
    if len(suites) > 1:
        means += [(mean_key(s), tuple(t for t in tasks if suite_of(t) == s)) for s in suites]
    for metric in METRICS:
        for m in methods:
            for t in tasks:
                expected = [(c, s) for c in suite_cameras[suite_of(t)] for s in seeds]
                task_cells[(metric, m, t)] = task_cell(
                    [index.get((m, t, c, s)) for c, s in expected], expected, metric
                )
            for g, members in [*groups.items(), *means]:
                group_cells[(metric, m, g)] = group_cell(
                    [task_cells.get((metric, m, t)) for t in members], members
                )
    return task_cells, group_cells


def build_tables(
    runs: Sequence[Run],
    *,
    tasks: Sequence[str] | None = None,
    cameras: Sequence[str] | None = None,
    seeds: Sequence[int] | None = None,
    groups: dict[str, tuple[str, ...]] | None = None,
    paper: dict[str, PaperRow] | None = None,
    all_groups: bool = True,
) -> Tables:
    """Aggregate runs into cells (in percent) without averaging over missing runs.

    Args:
        runs: loaded runs.
        tasks: the tasks of the table, as table names (:func:`task_id`; default: every
            task seen, benchmark order first).
        cameras: expected cameras per cell (default: every camera seen in the cell's suite).
        seeds: expected seeds per cell (default: every seed seen).
        groups: groups of tasks (default: each suite's, from its benchmark definition,
            dropped when no table task belongs to them; ``{}`` disables the group table).
        paper: the paper's rows by our method name (default: :func:`paper_rows` of the
            table's suites; ``{}`` leaves the paper out). A
            method gets its row only if all its runs carry that name (``policy.method``).
        all_groups: show every group of a suite that has a table task; ``False`` leaves out
            the groups no method has a value for (a one-task run: no table of ``n/a``).
            The cells and the CSV hold every group either way.

    Returns:
        The :class:`Tables`.
    """
    if not runs:
        raise ValueError("no runs to summarise")
    seen = tasks or {r.task for r in runs}
    groups = _default_groups(seen) if groups is None else groups
    tasks = _task_order(seen, groups)
    # A suite's groups are all shown (incomplete ones as n/a) once any table task is in one.
    active = {suite_of(t) for m in groups.values() for t in m if t in tasks}
    groups = {g: m for g, m in groups.items() if m and suite_of(m[0]) in active}
    suites = {suite_of(t) for t in tasks}
    suite_cameras = {
        s: sorted(cameras or {r.camera for r in runs if suite_of(r.task) == s}) for s in suites
    }
    all_cameras = sorted({c for cams in suite_cameras.values() for c in cams})
    seeds = sorted(seeds or {r.seed for r in runs})
    methods = sorted({r.method for r in runs})
    task_cells, group_cells = _cells(runs, methods, tasks, suite_cameras, seeds, groups)
    if paper is None:
        paper = paper_rows(sorted(suites))
    named = {m for m in methods if all(r.method_name == m for r in runs if r.method == m)}
    return Tables(methods, tasks, all_cameras, seeds, groups, task_cells, group_cells,
                  list(runs), suite_cameras, {m: row for m, row in paper.items() if m in named},
                  all_groups)


def write_outputs(tables: Tables, out_dir: str | os.PathLike, plot: bool = True) -> list[Path]:
    """Write ``results.md``, ``results.csv`` and (optionally) ``success_curves.png``."""
    out = Path(out_dir)
    written = [out / "results.md", out / "results.csv"]
    write_text_atomic(tables.markdown(), written[0])
    write_text_atomic(tables.csv_text(), written[1])
    if plot:
        written.append(plot_curves(tables, out / "success_curves.png"))
    return written
