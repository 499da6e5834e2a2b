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
"""

from __future__ import annotations

import csv
import io
import math
import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from lift3d_rl.atomic import atomic_path, write_text_atomic
from lift3d_rl.envs.benchmark import (  # (envs first: it fixes MuJoCo's GL)
    BENCHMARKS,
    load_benchmark,
)
from lift3d_rl.reporting.runs import (
    METRICS,
    OVERVIEW_ORDER,
    PER_TASK_ORDER,
    RUN_FORMAT,
    PaperRow,
    Run,
    paper_rows,
    suite_groups,
    suite_of,
    suite_order,
)


@dataclass
class Cell:
    """Mean success (%) of one (method, column) over its expected runs, or what is missing."""

    value: float | None
    std: float | None
    n: int
    expected: int
    missing: str = ""  # human-readable list of missing runs / tasks

    def text(self) -> str:
        if self.value is None:
            return f"n/a ({self.missing})"
        return f"{self.value:.1f}"


def _mean_std(xs: Sequence[float]) -> tuple[float, float]:
    m = sum(xs) / len(xs)
    return m, math.sqrt(sum((x - m) ** 2 for x in xs) / len(xs))


def _describe_missing(missing: list[tuple[str, int]], expected: int) -> str:
    if len(missing) == expected:
        return "no runs"
    by_cam: dict[str, list[int]] = {}
    for cam, seed in missing:
        by_cam.setdefault(cam, []).append(seed)
    parts = [
        f"{cam} seed{'s' if len(s) > 1 else ''} {', '.join(map(str, sorted(s)))}"
        for cam, s in sorted(by_cam.items())
    ]
    return "missing: " + "; ".join(parts)


@dataclass
class Tables:
    """Per-task and group tables for ``best`` and ``last`` success, plus the runs behind."""

    methods: list[str]
    tasks: list[str]
    cameras: list[str]
    seeds: list[int]
    groups: dict[str, tuple[str, ...]]
    task_cells: dict[tuple[str, str, str], Cell]  # (metric, method, task)
    group_cells: dict[tuple[str, str, str], Cell]  # (metric, method, group | "Mean" | mean_key)
    runs: list[Run]
    suite_cameras: dict[str, list[str]] = field(default_factory=dict)  # expected per suite
    paper: dict[str, PaperRow] = field(default_factory=dict)  # our method -> paper row
    all_groups: bool = True  # False: tables leave out groups without a value for any method

    def has_data(self, group: str) -> bool:
        """True when some method has a value (a complete cell) for ``group``."""
        return any(self.group_cells[(metric, m, group)].value is not None
                   for metric in METRICS for m in self.methods
                   if (metric, m, group) in self.group_cells)

    @property
    def hidden_groups(self) -> list[str]:
        """The groups the tables leave out (none with ``all_groups``)."""
        return [] if self.all_groups else [g for g in self.groups if not self.has_data(g)]

    def paper_value(self, method: str, key: str) -> float | None:
        """The paper's number (%) for a task or group cell key of ``method`` (None: none).

        Computed like our cells: a group is the mean of the paper's per-task numbers over
        the whole group (Table 4's number), a mean over the table's tasks (of its suite).
        """
        row = self.paper.get(method)
        if row is None:
            return None
        if key in self.tasks:
            return row.success.get(key)
        if key in self.groups:
            members = list(self.groups[key])
        elif key == "Mean":
            members = list(self.tasks)
        elif key.startswith(_MEAN_PREFIX):
            members = [t for t in self.tasks if suite_of(t) == key[len(_MEAN_PREFIX):]]
        else:
            return None
        vals = [row.success[t] for t in members if t in row.success]
        return sum(vals) / len(vals) if vals and len(vals) == len(members) else None

    def evals_text(self, method: str) -> str:
        """How many evaluations the method's "best" numbers are maxima of (e.g. ``10``)."""
        counts = sorted({r.num_evals for r in self.runs
                         if r.method == method and r.finished and r.num_evals is not None})
        if not counts:
            return "?"
        return str(counts[0]) if len(counts) == 1 else f"{counts[0]}-{counts[-1]}"

    def paper_rows(self, kind: str) -> tuple[list[str], list[list[str]]]:
        """``(header, rows)`` of the against-the-paper table (``kind``: groups | tasks)."""
        cols = self.columns(kind)
        body = []
        for m in self.methods:
            if m not in self.paper:
                continue
            ours = [(self.task_cells if src == "task" else self.group_cells)[("best", m, k)]
                    for _, src, k in cols]
            theirs = [self.paper_value(m, k) for _, _, k in cols]
            body.append([f"{m} (ours, best)", self.evals_text(m), *(c.text() for c in ours)])
            body.append([f"{self.paper[m].name} (paper)", "",
                         *("" if v is None else f"{v:.1f}" for v in theirs)])
            body.append(["ours - paper", "", *(
                "" if c.value is None or v is None else f"{c.value - v:+.1f}"
                for c, v in zip(ours, theirs, strict=True))])
        return ["Method", "Evals", *(h for h, _, _ in cols)], body

    @property
    def suites(self) -> list[str]:
        """The suites of the table's tasks, in the paper's Table 4 order."""
        return suite_order({suite_of(t) for t in self.tasks}, OVERVIEW_ORDER)

    def _header(self) -> str:
        cams = "; ".join(
            f"{s}: {{{', '.join(self.suite_cameras.get(s, self.cameras))}}}" for s in self.suites
        ) if len(self.suites) > 1 else f"{{{', '.join(self.cameras)}}}"
        n = len(self.cameras) * len(self.seeds)
        per_cell = f" (n = {n} runs per task cell)" if len(self.suites) == 1 else ""
        return (
            f"{len(self.runs)} runs. Success rate (%) per cell: mean over cameras {cams} x "
            f"seeds {{{', '.join(map(str, self.seeds))}}}{per_cell}; a cell with a missing "
            "run is n/a. Group means and Mean average the per-task cells (Mean over all "
            "tasks of the table, or of the suite when the table has several)."
        )

    def _mean_column(self, suite: str) -> tuple[str, str, str]:
        if len(self.suites) == 1:
            return ("Mean S.R.", "group", "Mean")
        title = load_benchmark(suite)["title"]
        return (f"{title} Mean S.R.", "group", mean_key(suite))

    def columns(self, kind: str) -> list[tuple[str, str, str]]:
        """``(header, "task" | "group", cell key)`` of each column of one table.

        ``kind="groups"``: per suite (Table 4 order), its group means (``table: groups``
        suites) or its tasks (``table: tasks``), then its mean. ``kind="tasks"``: per suite
        (Table 6 order), its tasks, then its mean.
        """
        order = OVERVIEW_ORDER if kind == "groups" else PER_TASK_ORDER
        cols: list[tuple[str, str, str]] = []
        for suite in suite_order(self.suites, order):
            tasks = [t for t in self.tasks if suite_of(t) == suite]
            hidden = set(self.hidden_groups)
            groups = [g for g, members in self.groups.items()
                      if members and all(suite_of(t) == suite for t in members)
                      and g not in hidden]
            if kind == "groups" and load_benchmark(suite)["table"] == "groups" and groups:
                cols += [(f"{g} ({len(self.groups[g])})", "group", g) for g in groups]
            else:
                cols += [(t, "task", t) for t in tasks]
            cols.append(self._mean_column(suite))
        return cols

    def rows(self, metric: str, kind: str) -> tuple[list[str], list[list[str]]]:
        """``(header, rows)`` of one table; ``kind`` is ``"groups"`` or ``"tasks"``."""
        cols = self.columns(kind)
        body = []
        for m in self.methods:
            seeds = sorted({r.seed for r in self.runs if r.method == m and r.finished})
            cells = [(self.task_cells if src == "task" else self.group_cells)[(metric, m, k)]
                     for _, src, k in cols]
            body.append([m, str(len(seeds)), *(c.text() for c in cells)])
        return ["Method", "Seeds", *(h for h, _, _ in cols)], body

    def _has_overview(self) -> bool:
        return len(self.groups) > len(self.hidden_groups) or len(self.suites) > 1

    def markdown(self) -> str:
        """The tables as Markdown (groups then per-task, for best then last success)."""
        out = ["# Results", "", self._header(), ""]
        if self.hidden_groups:
            out += [f"Groups without a complete cell are left out ({', '.join(self.hidden_groups)}"
                    "); `--all-groups` shows them.", ""]
        several = len(self.suites) > 1
        names = {
            "groups": "suites (the paper's Table 4 layout)" if several else "MetaWorld groups",
            "tasks": "per task (the paper's Table 6 layout)" if several else "per task",
        }
        for metric in METRICS:
            title = "max over evaluations" if metric == "best" else "last evaluation"
            for kind in ("groups", "tasks") if self._has_overview() else ("tasks",):
                header, body = self.rows(metric, kind)
                out += [f"## {metric.capitalize()} success rate ({title}), {names[kind]}", ""]
                out.append("| " + " | ".join(header) + " |")
                out.append("|" + "|".join(["---"] * len(header)) + "|")
                out += ["| " + " | ".join(r) + " |" for r in body]
                out.append("")
        if any(m in self.paper for m in self.methods):
            out += ["## Against the paper (Table 6): best success rate", "",
                    "Ours: best of `Evals` evaluations (25 rollouts each) per run, averaged as "
                    "above; paper: Table 6 (mean over corner and corner2), its groups are "
                    "Table 4's and its means are over this table's tasks.", ""]
            for kind in ("groups", "tasks") if self._has_overview() else ("tasks",):
                header, body = self.paper_rows(kind)
                out.append("| " + " | ".join(header) + " |")
                out.append("|" + "|".join(["---"] * len(header)) + "|")
                out += ["| " + " | ".join(r) + " |" for r in body]
                out.append("")
        unfinished = [r for r in self.runs if not r.finished]
        if unfinished:
            out += ["## Unfinished runs (no summary.json; counted as missing)", ""]
            out += [
                f"- {r.method} / {r.task} / {r.camera} / seed {r.seed}: {r.path}"
                for r in unfinished
            ]
            out.append("")
        return "\n".join(out)

    def csv_text(self) -> str:
        """Long-format CSV: one row per (metric, method, column)."""
        buf = io.StringIO()
        w = csv.writer(buf)
        w.writerow(
            [
                "metric",
                "method",
                "kind",
                "column",
                "success_rate",
                "std",
                "runs",
                "expected_runs",
                "missing",
            ]
        )
        for (metric, method, task), c in self.task_cells.items():
            w.writerow(_csv_row(metric, method, "task", task, c))
        for (metric, method, group), c in self.group_cells.items():
            kind = "mean" if group == "Mean" or group.startswith(_MEAN_PREFIX) else "group"
            w.writerow(_csv_row(metric, method, kind, group, c))
        for method in (m for m in self.methods if m in self.paper):
            keys = [*self.tasks, *self.groups, "Mean"]
            for key in keys:
                kind = "task" if key in self.tasks else "group" if key != "Mean" else "mean"
                v = self.paper_value(method, key)
                w.writerow(["paper", method, kind, key, "" if v is None else f"{v:.4f}", "",
                            "", "", self.paper[method].name])
        return buf.getvalue()


_MEAN_PREFIX = "Mean "


def mean_key(suite: str) -> str:
    """The group-cell key of a suite's mean (e.g. ``"Mean adroit"``)."""
    return f"{_MEAN_PREFIX}{suite}"


def _csv_row(metric: str, method: str, kind: str, column: str, c: Cell) -> list[Any]:
    value = "" if c.value is None else f"{c.value:.4f}"
    std = "" if c.std is None else f"{c.std:.4f}"
    return [metric, method, kind, column, value, std, c.n, c.expected, c.missing]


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
                task_cells[(metric, m, t)] = _task_cell(
                    [index.get((m, t, c, s)) for c, s in expected], expected, metric
                )
            for g, members in [*groups.items(), *means]:
                group_cells[(metric, m, g)] = _group_cell(
                    [task_cells.get((metric, m, t)) for t in members], members
                )
    if paper is None:
        paper = paper_rows(sorted(suites))
    named = {m for m in methods if all(r.method_name == m for r in runs if r.method == m)}
    return Tables(methods, tasks, all_cameras, seeds, groups, task_cells, group_cells,
                  list(runs), suite_cameras, {m: row for m, row in paper.items() if m in named},
                  all_groups)


def _task_cell(got: list[Run | None], expected: list[tuple[str, int]], metric: str) -> Cell:
    missing = [cs for cs, r in zip(expected, got, strict=True) if r is None]
    vals = [100.0 * getattr(r, metric) for r in got if r is not None]
    if missing:
        return Cell(None, None, len(vals), len(expected),
                    _describe_missing(missing, len(expected)))
    return Cell(*_mean_std(vals), len(vals), len(expected))


def _group_cell(cells: list[Cell | None], members: Sequence[str]) -> Cell:
    """Mean of per-task means; ``n/a`` naming the incomplete tasks if any."""
    bad = [t for t, c in zip(members, cells, strict=True) if c is None or c.value is None]
    n = sum(c.n for c in cells if c is not None)
    expected = sum(c.expected for c in cells if c is not None)
    if bad:
        return Cell(
            None,
            None,
            n,
            expected,
            f"{len(bad)}/{len(members)} tasks incomplete: {', '.join(bad[:3])}"
            + (", ..." if len(bad) > 3 else ""),
        )
    vals = [c.value for c in cells if c is not None and c.value is not None]
    return Cell(sum(vals) / len(vals), None, n, expected)


def plot_curves(tables: Tables, path: str | os.PathLike) -> Path:
    """Success-rate curves per method, one panel per task (mean over the cell's runs).

    A method's curve in a panel uses only the epochs every one of its finished runs
    evaluated; the legend gives runs found / expected. Written as PNG (temp file + rename).
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    n = len(tables.tasks)
    cols = min(n, 4)
    rows_ = math.ceil(n / cols)
    fig, axes = plt.subplots(rows_, cols, figsize=(4 * cols, 3 * rows_), squeeze=False, dpi=100)
    for ax, task in zip(axes.flat, tables.tasks, strict=False):
        cams = tables.suite_cameras.get(suite_of(task), tables.cameras)
        expected = len(cams) * len(tables.seeds)
        for m in tables.methods:
            curves = [
                dict(r.curve) for r in tables.runs if r.method == m and r.task == task and r.curve
            ]
            if not curves:
                continue
            xs = sorted(set.intersection(*(set(c) for c in curves)))
            ys = [100.0 * sum(c[x] for c in curves) / len(curves) for x in xs]
            ax.plot(xs, ys, "o-", ms=3, label=f"{m} ({len(curves)}/{expected} runs)")
        ax.set_title(task)
        ax.set_xlabel(RUN_FORMAT.curve_x)
        ax.set_ylabel("success rate (%)")
        ax.set_ylim(-2, 102)
        ax.grid(alpha=0.3)
        if ax.lines:
            ax.legend(fontsize=7)
    for ax in list(axes.flat)[n:]:
        ax.axis("off")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    path = Path(path)
    with atomic_path(path) as tmp:
        tmp.write_bytes(buf.getvalue())
    return path


def write_outputs(tables: Tables, out_dir: str | os.PathLike, plot: bool = True) -> list[Path]:
    """Write ``results.md``, ``results.csv`` and (optionally) ``success_curves.png``."""
    out = Path(out_dir)
    written = [out / "results.md", out / "results.csv"]
    write_text_atomic(tables.markdown(), written[0])
    write_text_atomic(tables.csv_text(), written[1])
    if plot:
        written.append(plot_curves(tables, out / "success_curves.png"))
    return written
