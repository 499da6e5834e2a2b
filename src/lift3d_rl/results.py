"""Turn run directories into the paper's results tables (Markdown, CSV) and curves (PNG).

A run directory is what :func:`lift3d_rl.training.train` writes; the fields read here are
named once in :data:`RUN_FORMAT`. Runs are grouped by *method* (see :func:`method_label`),
task, camera and seed. A table cell is the mean over the expected cameras x seeds; a
cell with any expected run missing shows ``n/a (missing: corner2 seed 1)`` instead of a
mean over whatever happens to be there, and a group mean over an incomplete cell is
``n/a`` too. Success rates are printed in percent.

Where the benchmark definition ships the paper's numbers (``envs/metaworld.yaml``:
``paper``, Table 6 per task), a method whose name matches a paper row's ``method`` (the
method presets set ``policy.method``) also gets an "against the paper" table: our best
success next to the paper's per task and group, the difference, and how many evaluations
our "best" is the maximum of.

Examples:
    >>> from lift3d_rl.results import load_runs, build_tables  # doctest: +SKIP
    >>> tables = build_tables(load_runs(["runs/sweep"]))  # doctest: +SKIP
    >>> print(tables.markdown())  # doctest: +SKIP
"""

from __future__ import annotations

import csv
import glob
import io
import json
import math
import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from lift3d_rl.atomic import atomic_path, write_text_atomic
from lift3d_rl.config import EncoderConfig
from lift3d_rl.envs.benchmark import load_benchmark  # (envs first: it fixes MuJoCo's GL)
from lift3d_rl.training import metrics as M
from lift3d_rl.training.rundir import RunDir

_RUN = RunDir(".")  # the training package's file names


@dataclass(frozen=True)
class RunFormat:
    """File and field names of a run directory (the training recipe's output)."""

    config: str = _RUN.config.name  # config.yaml: the resolved BCConfig
    summary: str = _RUN.summary.name  # summary.json: written when the run finishes
    metrics: str = _RUN.metrics.name  # metrics.csv: one row per logged epoch
    best: str = "best_success_rate"  # summary.json: max over evaluations, fraction in [0, 1]
    last: str = "last_success_rate"  # summary.json: the last evaluation, fraction in [0, 1]
    num_evals: str = "num_evals"  # summary.json: evaluations that "best" is the maximum of
    curve_x: str = M.EPOCH  # metrics.csv column for the x axis
    curve_y: str = M.EVAL_SUCCESS_RATE  # metrics.csv column, fraction in [0, 1]


RUN_FORMAT = RunFormat()

METRICS = ("best", "last")

# Encoder fields that name a method, per encoder (shown when they differ from defaults).
_METHOD_FIELDS: dict[str, tuple[str, ...]] = {
    "lift3d": (
        "backbone",
        "pretrained",
        "num_planes",
        "positional_embedding",
        "tokenizer_stages",
        "update",
        "num_tokens",
    ),
    "image_vit": ("backbone", "pretrained", "update", "pooling"),
    "r3m": ("backbone", "pretrained", "update"),
    "vc1": ("backbone", "pretrained", "update"),
    "pointnet": ("normalize",),
    "pointnet_lite": ("normalize",),
    "pointnet2": ("normalize",),
    "dp3_encoder": ("normalize",),
}
_ALWAYS_SHOWN = ("backbone",)


def metaworld_groups() -> dict[str, tuple[str, ...]]:
    """The paper's MetaWorld difficulty groups, from the env package's benchmark definition.

    Group names are shown as in the paper's Table 4: ``Easy``, ``Medium``, ``Hard``,
    ``Very hard`` (7, 5, 2 and 1 tasks).
    """
    groups = load_benchmark("metaworld")["groups"]
    return {str(k).replace("_", " ").capitalize(): tuple(v) for k, v in groups.items()}


@dataclass(frozen=True)
class PaperRow:
    """One method's row of the paper's results table (success in percent)."""

    name: str  # the paper's name, e.g. "PointNet"
    method: str  # our method preset
    success: dict[str, float]  # task -> success (%)


def paper_rows(benchmark: str = "metaworld") -> dict[str, PaperRow]:
    """The paper's rows shipped with a benchmark definition, keyed by our method name.

    Rows without a method preset (``method: null``) are left out; a benchmark without
    ``paper`` numbers gives ``{}``.
    """
    data = load_benchmark(benchmark).get("paper") or {}
    return {
        str(row["method"]): PaperRow(str(name), str(row["method"]),
                                     {str(t): float(v) for t, v in row["success"].items()})
        for name, row in (data.get("rows") or {}).items()
        if row.get("method")
    }


@dataclass
class Run:
    """One run directory: identity, outcome (``None`` if unfinished) and its curve."""

    path: Path
    method: str
    task: str
    camera: str
    seed: int
    best: float | None = None  # fraction in [0, 1]
    last: float | None = None
    curve: list[tuple[float, float]] = field(default_factory=list)  # (epoch, fraction)
    num_evals: int | None = None  # evaluations behind ``best`` (summary.json)
    method_name: str | None = None  # ``policy.method`` of the config (method presets set it)

    @property
    def finished(self) -> bool:
        return self.best is not None and self.last is not None


def _get(d: dict[str, Any], dotted: str) -> Any:
    for part in dotted.split("."):
        if not isinstance(d, dict) or part not in d:
            raise KeyError(dotted)
        d = d[part]
    return d


def method_label(config: dict[str, Any], method_key: str = "auto") -> str:
    """Name the method of a run from its resolved config.

    Args:
        config: the run's ``config.yaml`` as a dict.
        method_key: ``"auto"``: the encoder name, its backbone, and the encoder fields
            that define a method (ablations: ``num_planes``, ``positional_embedding``,
            ``tokenizer_stages``, ``update``, ...) where they differ from the defaults;
            ``"exp_name"``: ``logger.exp_name``; otherwise comma-separated dotted config
            paths, e.g. ``"policy.encoder.name,policy.encoder.num_planes"``. In ``"auto"``
            mode a run whose config names its method (``policy.method``, set by the
            method presets) is labelled with that name alone, and a non-default policy
            (``policy.name``, e.g. ``diffusion``) prefixes the encoder name.

    Returns:
        A label such as ``"lift3d/clip_vit_b32 num_planes=1"`` or ``"pointnet"``.
    """
    if method_key == "exp_name":
        return str(_get(config, "logger.exp_name"))
    if method_key != "auto":
        try:
            return " ".join(
                f"{k.rsplit('.', 1)[-1]}={_get(config, k)}" for k in method_key.split(",")
            )
        except KeyError as err:
            raise ValueError(f"--method-key: no config field {err.args[0]!r} in the run") from err
    policy = _get(config, "policy")
    if policy.get("method"):
        return str(policy["method"])
    enc = _get(config, "policy.encoder")
    name = str(enc["name"])
    if policy.get("name", "feedforward") != "feedforward":
        name = f"{policy['name']}/{name}"
    defaults = {f.name: f.default for f in fields(EncoderConfig)}
    shown = _METHOD_FIELDS.get(str(enc["name"]), tuple(k for k in defaults if k != "name"))
    label = name
    if "backbone" in shown:
        label += f"/{enc.get('backbone')}"
    extras = [
        f"{k}={enc[k]}"
        for k in shown
        if k not in _ALWAYS_SHOWN and k in enc and enc[k] != defaults.get(k)
    ]
    return " ".join([label, *extras])


def find_run_dirs(paths: Iterable[str | os.PathLike]) -> list[Path]:
    """Expand globs; a directory with a ``config.yaml`` is a run, others are searched
    (skipping hidden folders such as hydra's ``.hydra``).

    Raises:
        FileNotFoundError: a path or glob matches nothing, or holds no run.
    """
    found: list[Path] = []
    for pattern in paths:
        matches = sorted(glob.glob(str(pattern))) or []
        if not matches:
            raise FileNotFoundError(f"no such run directory or glob: {str(pattern)!r}")
        for m in map(Path, matches):
            if (m / RUN_FORMAT.config).is_file():
                found.append(m)
                continue
            nested = sorted(
                p.parent
                for p in m.rglob(RUN_FORMAT.config)
                if not any(part.startswith(".") for part in p.relative_to(m).parts)
            )  # hidden folders (hydra's ``.hydra/config.yaml``) are not runs
            if not nested:
                raise FileNotFoundError(f"{str(m)!r} holds no run ({RUN_FORMAT.config} missing)")
            found.extend(nested)
    return sorted(set(found))


def load_run(path: str | os.PathLike, method_key: str = "auto") -> Run:
    """Read one run directory (an unfinished run has ``best = last = None``)."""
    import yaml

    path = Path(path)
    config = yaml.safe_load((path / RUN_FORMAT.config).read_text())
    run = Run(
        path=path,
        method=method_label(config, method_key),
        task=str(_get(config, "env.task")),
        camera=str(_get(config, "env.camera")),
        seed=int(_get(config, "seed")),
        method_name=(config.get("policy") or {}).get("method"),
    )
    summary_path = path / RUN_FORMAT.summary
    if summary_path.is_file():
        summary = json.loads(summary_path.read_text())
        best, last = summary.get(RUN_FORMAT.best), summary.get(RUN_FORMAT.last)
        if best is not None and last is not None:
            run.best, run.last = float(best), float(last)
        if summary.get(RUN_FORMAT.num_evals) is not None:
            run.num_evals = int(summary[RUN_FORMAT.num_evals])
    metrics_path = path / RUN_FORMAT.metrics
    if metrics_path.is_file():
        with open(metrics_path, newline="") as f:
            run.curve = [
                (float(r[RUN_FORMAT.curve_x]), float(r[RUN_FORMAT.curve_y]))
                for r in csv.DictReader(f)
                if r.get(RUN_FORMAT.curve_y, "") not in ("", None)
            ]
    return run


def load_runs(paths: Iterable[str | os.PathLike], method_key: str = "auto") -> list[Run]:
    """:func:`find_run_dirs` + :func:`load_run`; duplicate (method, task, camera, seed) raise."""
    runs = [load_run(p, method_key) for p in find_run_dirs(paths)]
    seen: dict[tuple[str, str, str, int], Path] = {}
    for r in runs:
        key = (r.method, r.task, r.camera, r.seed)
        if key in seen:
            raise ValueError(
                f"two runs for method {r.method!r}, task {r.task}, camera {r.camera}, seed "
                f"{r.seed}: {seen[key]} and {r.path}; pass one of them, or tell the methods "
                "apart with --method-key (e.g. exp_name)"
            )
        seen[key] = r.path
    return runs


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
    group_cells: dict[tuple[str, str, str], Cell]  # (metric, method, group | "Mean")
    runs: list[Run]
    paper: dict[str, PaperRow] = field(default_factory=dict)  # our method -> paper row

    def paper_value(self, method: str, column: str) -> float | None:
        """The paper's number (%) for a task or group column of ``method`` (None: none).

        Computed like our cells: a group is the mean of the paper's per-task numbers over
        the whole group (Table 4's number), ``"Mean"`` the mean over this table's tasks.
        """
        row = self.paper.get(method)
        if row is None:
            return None
        if column in self.tasks:
            return row.success.get(column)
        members = self.tasks if column == "Mean" else list(self.groups.get(column, ()))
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
        """``(header, rows)`` of the against-the-paper table (``kind``: tasks | groups)."""
        keys = self.tasks if kind == "tasks" else [*self.groups, "Mean"]
        shown = self.tasks if kind == "tasks" else self._group_columns()
        header = ["Method", "Evals", *shown]
        body = []
        for m in self.methods:
            if m not in self.paper:
                continue
            ours = [self._cell(kind, m, k) for k in keys]
            theirs = [self.paper_value(m, k) for k in keys]
            body.append([f"{m} (ours, best)", self.evals_text(m), *(c.text() for c in ours)])
            body.append([f"{self.paper[m].name} (paper)", "",
                         *("" if v is None else f"{v:.1f}" for v in theirs)])
            body.append(["ours - paper", "", *(
                "" if c.value is None or v is None else f"{c.value - v:+.1f}"
                for c, v in zip(ours, theirs, strict=True))])
        return header, body

    def _cell(self, kind: str, method: str, key: str) -> Cell:
        cells = self.task_cells if kind == "tasks" else self.group_cells
        return cells[("best", method, key)]

    def _header(self) -> str:
        n = len(self.cameras) * len(self.seeds)
        return (
            f"{len(self.runs)} runs. Success rate (%) per cell: mean over cameras "
            f"{{{', '.join(self.cameras)}}} x seeds {{{', '.join(map(str, self.seeds))}}} "
            f"(n = {n} runs per task cell); a cell with a missing run is n/a. Group means "
            "and Mean average the per-task cells (Mean over all tasks of the table)."
        )

    def _group_columns(self) -> list[str]:
        return [f"{g} ({len(t)})" for g, t in self.groups.items()] + ["Mean S.R."]

    def rows(self, metric: str, kind: str) -> tuple[list[str], list[list[str]]]:
        """``(header, rows)`` of one table; ``kind`` is ``"groups"`` or ``"tasks"``."""
        if kind == "groups":
            header = ["Method", "Seeds", *self._group_columns()]
            keys = [*self.groups, "Mean"]
            cells = self.group_cells
        else:
            header = ["Method", "Seeds", *self.tasks]
            keys, cells = self.tasks, self.task_cells
        body = []
        for m in self.methods:
            seeds = sorted({r.seed for r in self.runs if r.method == m and r.finished})
            body.append([m, str(len(seeds)), *(cells[(metric, m, k)].text() for k in keys)])
        return header, body

    def markdown(self) -> str:
        """The tables as Markdown (groups then per-task, for best then last success)."""
        out = ["# Results", "", self._header(), ""]
        for metric in METRICS:
            title = "max over evaluations" if metric == "best" else "last evaluation"
            for kind in ("groups", "tasks") if self.groups else ("tasks",):
                header, body = self.rows(metric, kind)
                what = "MetaWorld groups" if kind == "groups" else "per task"
                out += [f"## {metric.capitalize()} success rate ({title}), {what}", ""]
                out.append("| " + " | ".join(header) + " |")
                out.append("|" + "|".join(["---"] * len(header)) + "|")
                out += ["| " + " | ".join(r) + " |" for r in body]
                out.append("")
        if any(m in self.paper for m in self.methods):
            out += ["## Against the paper (Table 6): best success rate", "",
                    "Ours: best of `Evals` evaluations (25 rollouts each) per run, averaged as "
                    "above; paper: Table 6 (mean over corner and corner2), its groups are "
                    "Table 4's and its Mean S.R. is over this table's tasks.", ""]
            for kind in ("groups", "tasks") if self.groups else ("tasks",):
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
            w.writerow(_csv_row(metric, method, "group" if group != "Mean" else "mean", group, c))
        for method in (m for m in self.methods if m in self.paper):
            for column in [*self.tasks, *self.groups, "Mean"]:
                kind = "task" if column in self.tasks else "group" if column != "Mean" else "mean"
                v = self.paper_value(method, column)
                w.writerow(["paper", method, kind, column, "" if v is None else f"{v:.4f}", "",
                            "", "", self.paper[method].name])
        return buf.getvalue()


def _csv_row(metric: str, method: str, kind: str, column: str, c: Cell) -> list[Any]:
    value = "" if c.value is None else f"{c.value:.4f}"
    std = "" if c.std is None else f"{c.std:.4f}"
    return [metric, method, kind, column, value, std, c.n, c.expected, c.missing]


def _task_order(tasks: Iterable[str], groups: dict[str, tuple[str, ...]]) -> list[str]:
    bench = [t for g in groups.values() for t in g]
    tasks = set(tasks)
    return [t for t in bench if t in tasks] + sorted(tasks - set(bench))


def build_tables(
    runs: Sequence[Run],
    *,
    tasks: Sequence[str] | None = None,
    cameras: Sequence[str] | None = None,
    seeds: Sequence[int] | None = None,
    groups: dict[str, tuple[str, ...]] | None = None,
    paper: dict[str, PaperRow] | None = None,
) -> Tables:
    """Aggregate runs into cells (in percent) without averaging over missing runs.

    Args:
        runs: loaded runs.
        tasks: the tasks of the table (default: every task seen, benchmark order first).
        cameras: expected cameras per cell (default: every camera seen).
        seeds: expected seeds per cell (default: every seed seen).
        groups: difficulty groups (default: :func:`metaworld_groups`, dropped when no table
            task belongs to them; ``{}`` disables the group table).
        paper: the paper's rows by our method name (default: :func:`paper_rows` of
            MetaWorld when the table has MetaWorld tasks; ``{}`` leaves the paper out).

    Returns:
        The :class:`Tables`.
    """
    if not runs:
        raise ValueError("no runs to summarise")
    groups = metaworld_groups() if groups is None else groups
    tasks = _task_order(tasks or {r.task for r in runs}, groups)
    if groups and not any(t in tasks for g in groups.values() for t in g):
        groups = {}
    if paper is None:
        metaworld = set(load_benchmark("metaworld")["tasks"])
        paper = paper_rows("metaworld") if metaworld & set(tasks) else {}
    cameras = sorted(cameras or {r.camera for r in runs})
    seeds = sorted(seeds or {r.seed for r in runs})
    methods = sorted({r.method for r in runs})
    index = {(r.method, r.task, r.camera, r.seed): r for r in runs if r.finished}
    expected = [(c, s) for c in cameras for s in seeds]
    task_cells: dict[tuple[str, str, str], Cell] = {}
    group_cells: dict[tuple[str, str, str], Cell] = {}
    for metric in METRICS:
        for m in methods:
            for t in tasks:
                got = [index.get((m, t, c, s)) for c, s in expected]
                missing = [cs for cs, r in zip(expected, got, strict=True) if r is None]
                vals = [100.0 * getattr(r, metric) for r in got if r is not None]
                if missing:
                    cell = Cell(
                        None,
                        None,
                        len(vals),
                        len(expected),
                        _describe_missing(missing, len(expected)),
                    )
                else:
                    cell = Cell(*_mean_std(vals), len(vals), len(expected))
                task_cells[(metric, m, t)] = cell
            for g, members in [*groups.items(), ("Mean", tuple(tasks))]:
                group_cells[(metric, m, g)] = _group_cell(
                    [task_cells.get((metric, m, t)) for t in members], members
                )
    named = {m for m in methods if all(r.method_name == m for r in runs if r.method == m)}
    return Tables(methods, tasks, cameras, seeds, groups, task_cells, group_cells, list(runs),
                  {m: row for m, row in paper.items() if m in named})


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
    expected = len(tables.cameras) * len(tables.seeds)
    cols = min(n, 4)
    rows_ = math.ceil(n / cols)
    fig, axes = plt.subplots(rows_, cols, figsize=(4 * cols, 3 * rows_), squeeze=False, dpi=100)
    for ax, task in zip(axes.flat, tables.tasks, strict=False):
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
