"""Run directories as the results tables read them: the fields a run writes
(:data:`RUN_FORMAT`), method labels, the paper's rows, and loading runs.

A run directory is what :func:`lift3d_rl.training.train` writes; the fields read here are
named once in :data:`RUN_FORMAT`. Runs are grouped by *method* (see :func:`method_label`),
task, camera and seed. Tasks of suites other than MetaWorld are named ``<suite>/<task>``
(MetaWorld and Adroit both have a ``hammer``).
"""

from __future__ import annotations

import csv
import glob
import json
import os
import warnings
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from lift3d_rl import metrics as M
from lift3d_rl.config import EncoderConfig
from lift3d_rl.envs.benchmark import load_benchmark
from lift3d_rl.runs.rundir import RunDir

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


def suite_order(suites: Iterable[str], order: Sequence[str]) -> list[str]:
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
            # (JSONDecodeError is a ValueError), an unreadable config.yaml
            warnings.warn(f"skipped run {p}: unreadable ({type(err).__name__}: "
                          f"{str(err)[:120]}); fix its summary.json/config.yaml, or leave that run "
                          "out of the paths given",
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


