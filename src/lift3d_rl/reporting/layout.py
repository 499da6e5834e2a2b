"""The results tables as the paper lays them out (Table 4's overview, Table 6's per-task
table, the against-the-paper table) and their Markdown and CSV text."""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass, field
from typing import Any

from lift3d_rl.envs.benchmark import load_benchmark
from lift3d_rl.reporting.cells import Cell, mean_key, mean_suite
from lift3d_rl.reporting.runs import (
    METRICS,
    OVERVIEW_ORDER,
    PER_TASK_ORDER,
    PaperRow,
    Run,
    suite_of,
    suite_order,
)

__all__ = ["Tables"]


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
        elif mean_suite(key) is not None:
            members = [t for t in self.tasks if suite_of(t) == mean_suite(key)]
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
            kind = "mean" if group == "Mean" or mean_suite(group) is not None else "group"
            w.writerow(_csv_row(metric, method, kind, group, c))
        for method in (m for m in self.methods if m in self.paper):
            keys = [*self.tasks, *self.groups, "Mean"]
            for key in keys:
                kind = "task" if key in self.tasks else "group" if key != "Mean" else "mean"
                v = self.paper_value(method, key)
                w.writerow(["paper", method, kind, key, "" if v is None else f"{v:.4f}", "",
                            "", "", self.paper[method].name])
        return buf.getvalue()


def _csv_row(metric: str, method: str, kind: str, column: str, c: Cell) -> list[Any]:
    value = "" if c.value is None else f"{c.value:.4f}"
    std = "" if c.std is None else f"{c.std:.4f}"
    return [metric, method, kind, column, value, std, c.n, c.expected, c.missing]
