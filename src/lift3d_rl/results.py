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
from lift3d_rl.envs.benchmark import (  # (envs first: it fixes MuJoCo's GL)
    BENCHMARKS,
    load_benchmark,
)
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
        "lifting",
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
# Ablation fields appended to a method preset's name (``lift3d_clip num_planes=2``) when
# they differ from the defaults, so that an ablation run of a preset is not taken for
# the preset itself (nor compared with the paper's row of it).
# Lift3D presets only: values are the reference (``None``: the EncoderConfig default).
_ABLATION_FIELDS: dict[str, Any] = {
    "num_planes": None, "lifting": None, "positional_embedding": None,
    "tokenizer_stages": None, "num_tokens": None, "update": "lora"}


def metaworld_groups() -> dict[str, tuple[str, ...]]:
    """The paper's MetaWorld difficulty groups, from the env package's benchmark definition.

    Group names are shown as in the paper's Table 4: ``Easy``, ``Medium``, ``Hard``,
    ``Very hard`` (7, 5, 2 and 1 tasks).
    """
    return suite_groups("metaworld")


DEFAULT_SUITE = "metaworld"  # its tasks keep their bare names in the tables
OVERVIEW_ORDER = ("metaworld", "adroit")  # the paper's Table 4: MetaWorld, then Adroit
PER_TASK_ORDER = ("adroit", "metaworld")  # the paper's Table 6: Adroit, then MetaWorld


def task_id(suite: str, task: str) -> str:
    """The table name of a task: ``task`` for MetaWorld, ``<suite>/<task>`` otherwise."""
    return task if suite == DEFAULT_SUITE else f"{suite}/{task}"


def suite_of(tid: str) -> str:
    """The suite of a table task name (see :func:`task_id`)."""
    return tid.split("/", 1)[0] if "/" in tid else DEFAULT_SUITE


def suite_groups(suite: str) -> dict[str, tuple[str, ...]]:
    """A suite's groups from its benchmark definition, as table task names.

    MetaWorld's difficulty groups are shown as in the paper's Table 4 (``Easy``,
    ``Medium``, ``Hard``, ``Very hard``: 7, 5, 2 and 1 tasks); Adroit's one group is the
    paper's three tasks (hammer, door, pen).
    """
    groups = load_benchmark(suite)["groups"]
    return {
        str(k).replace("_", " ").capitalize(): tuple(task_id(suite, t) for t in v)
        for k, v in groups.items()
    }


def suite_tasks(suite: str) -> list[str]:
    """The tasks of a suite's groups (the paper's tasks), as table task names."""
    return [t for group in suite_groups(suite).values() for t in group]


def _suite_order(suites: Iterable[str], order: Sequence[str]) -> list[str]:
    suites = set(suites)
    return [s for s in order if s in suites] + sorted(suites - set(order))


@dataclass(frozen=True)
class PaperRow:
    """One method's row of the paper's results table (success in percent)."""

    name: str  # the paper's name, e.g. "PointNet"
    method: str  # our method preset
    success: dict[str, float]  # table task name -> success (%)


def paper_rows(suite: str | Sequence[str] = DEFAULT_SUITE) -> dict[str, PaperRow]:
    """The paper's rows shipped with the benchmark definitions, by our method name.

    Args:
        suite: one suite or several; the rows of several suites are merged per method
            (MetaWorld's and Adroit's numbers of the same method form one row).

    Rows without a method preset (``method: null``) are left out; a benchmark without
    ``paper`` numbers gives ``{}``.
    """
    out: dict[str, PaperRow] = {}
    for s in [suite] if isinstance(suite, str) else list(suite):
        data = load_benchmark(s).get("paper") or {}
        for name, row in (data.get("rows") or {}).items():
            if not row.get("method"):
                continue
            method = str(row["method"])
            success = {task_id(s, str(t)): float(v) for t, v in row["success"].items()}
            if method in out:
                success = {**out[method].success, **success}
            out[method] = PaperRow(str(name), method, success)
    return out


@dataclass
class Run:
    """One run directory: identity, outcome (``None`` if unfinished) and its curve."""

    path: Path
    method: str
    task: str  # table name (:func:`task_id`): ``reach``, ``adroit/door``
    camera: str
    seed: int
    suite: str = DEFAULT_SUITE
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
    enc = _get(config, "policy.encoder")
    defaults = {f.name: f.default for f in fields(EncoderConfig)}
    if policy.get("method"):
        extras = [] if enc.get("name") != "lift3d" else [
            f"{k}={enc[k]}" for k, ref in _ABLATION_FIELDS.items()
            if k in enc and enc[k] != (defaults.get(k) if ref is None else ref)]
        return " ".join([str(policy["method"]), *extras])
    name = str(enc["name"])
    shown = _METHOD_FIELDS.get(name, tuple(k for k in defaults if k != "name"))
    if policy.get("name", "feedforward") != "feedforward":
        name = f"{policy['name']}/{name}"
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
    """Read one single-task run directory (an unfinished run has ``best = last = None``).

    Raises:
        ValueError: a multi-task run (one row per task: :func:`load_run_tasks`).
    """
    runs = load_run_tasks(path, method_key)
    if len(runs) != 1:
        raise ValueError(f"{path} is a multi-task run ({len(runs)} tasks); read it with "
                         "load_run_tasks (one Run per task)")
    return runs[0]


def load_run_tasks(path: str | os.PathLike, method_key: str = "auto") -> list[Run]:
    """Read one run directory as table rows: one :class:`Run`, or one per task.

    A multi-task run (``env.task`` a list: one policy on several tasks) gives a row per
    task: its ``best``/``last`` from ``summary.json``'s ``tasks`` entry, its curve from the
    ``eval/<task>/success_rate`` column; the method is labelled ``<method> [multi-task
    a+b]`` so it never mixes with single-task runs (nor with the paper's single-task rows).
    """
    import yaml

    path = Path(path)
    config = yaml.safe_load((path / RUN_FORMAT.config).read_text())
    suite = str(config.get("env", {}).get("suite") or DEFAULT_SUITE)  # older runs: MetaWorld
    tasks = _get(config, "env.task")
    multi = isinstance(tasks, list)
    names = [str(t) for t in tasks] if multi else [str(tasks)]
    method = method_label(config, method_key)
    if multi:
        method += f" [multi-task {'+'.join(names)}]"
    summary_path, metrics_path = path / RUN_FORMAT.summary, path / RUN_FORMAT.metrics
    summary = json.loads(summary_path.read_text()) if summary_path.is_file() else None
    rows = []
    if metrics_path.is_file():
        with open(metrics_path, newline="") as f:
            rows = list(csv.DictReader(f))
    runs = []
    for name in names:
        run = Run(
            path=path,
            method=method,
            task=task_id(suite, name),
            camera=str(_get(config, "env.camera")),
            seed=int(_get(config, "seed")),
            suite=suite,
            method_name=None if multi else (config.get("policy") or {}).get("method"),
        )
        result = ((summary or {}).get("tasks") or {}).get(name) if multi else summary
        if result:
            best, last = result.get(RUN_FORMAT.best), result.get(RUN_FORMAT.last)
            if best is not None and last is not None:
                run.best, run.last = float(best), float(last)
            if result.get(RUN_FORMAT.num_evals) is not None:
                run.num_evals = int(result[RUN_FORMAT.num_evals])
        y = M.task_metric(name, RUN_FORMAT.curve_y) if multi else RUN_FORMAT.curve_y
        run.curve = [(float(r[RUN_FORMAT.curve_x]), float(r[y]))
                     for r in rows if r.get(y, "") not in ("", None)]
        runs.append(run)
    return runs


def load_runs(paths: Iterable[str | os.PathLike], method_key: str = "auto") -> list[Run]:
    """:func:`find_run_dirs` + :func:`load_run_tasks` (a multi-task run: one row per task);
    duplicate (method, task, camera, seed) raise."""
    runs = []
    for p in find_run_dirs(paths):
        try:
            runs += load_run_tasks(p, method_key)
        except (ValueError, OSError, TypeError, KeyError) as err:  # a truncated summary.json
            import warnings  # (JSONDecodeError is a ValueError), an unreadable config.yaml

            warnings.warn(f"skipped run {p}: unreadable ({type(err).__name__}: "
                          f"{str(err)[:120]}); fix or delete its summary.json/config.yaml",
                          RuntimeWarning, stacklevel=2)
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
        return _suite_order({suite_of(t) for t in self.tasks}, OVERVIEW_ORDER)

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
        for suite in _suite_order(self.suites, order):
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
    for suite in _suite_order({suite_of(t) for t in tasks}, OVERVIEW_ORDER):
        mine = {t for t in tasks if suite_of(t) == suite}
        out += [t for t in bench if t in mine] + sorted(mine - set(bench))
    return out


def _default_groups(tasks: Iterable[str]) -> dict[str, tuple[str, ...]]:
    """The groups of every suite the tasks belong to."""
    out: dict[str, tuple[str, ...]] = {}
    for suite in _suite_order({suite_of(t) for t in tasks}, OVERVIEW_ORDER):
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
