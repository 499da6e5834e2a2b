"""The perturbed-evaluation table (the paper's Table 3, in simulation) from evaluation JSONs.

Every ``recipes/eval_metaworld.py`` result records the perturbation it ran under
(``perturbation.factor``; absent: the original scene). :func:`load_evaluations` reads the
JSONs, labels each with its run's method (the run's ``config.yaml``) and task, and
:func:`robustness_table` lays out, per method and task, the success on the original scene
and under each factor, with the absolute drop (points) and the relative drop (% of the
original). ``python recipes/summarize.py --robustness <dirs>`` prints it and writes
``robustness.md``, ``robustness.csv`` and ``robustness.png``.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import os
from collections.abc import Iterable, Sequence
from pathlib import Path

from lift3d_rl import metrics as M
from lift3d_rl.atomic import atomic_path
from lift3d_rl.reporting.runs import method_label

__all__ = ["Evaluation", "RobustnessTable", "load_evaluations", "robustness_table"]

ORIGINAL = "original"
FACTOR_ORDER = ("original", "camera", "camera_nominal", "noise", "lighting", "distractors",
                "layout")


@dataclasses.dataclass(frozen=True)
class Evaluation:
    """One evaluation JSON: who, where, under what, how well."""

    method: str
    task: str
    factor: str
    successes: float  # success rate x episodes
    episodes: int
    path: str


def _method(checkpoint: str) -> str:
    import yaml

    config = Path(checkpoint).parent.parent / "config.yaml"
    if not config.is_file():
        return Path(checkpoint).parent.parent.name
    return method_label(yaml.safe_load(config.read_text()))


def load_evaluations(paths: Iterable[str | os.PathLike]) -> list[Evaluation]:
    """Every evaluation JSON under ``paths`` (files or directories, searched recursively).

    Raises:
        FileNotFoundError: no evaluation JSON found.
    """
    files: list[Path] = []
    for p in map(Path, paths):
        files += [p] if p.is_file() else sorted(p.rglob("*.json"))
    out = []
    for f in files:
        try:
            d = json.loads(f.read_text())
        except (OSError, json.JSONDecodeError):
            continue
        if not isinstance(d, dict) or M.EVAL_SUCCESS_RATE not in d or "evaluated_on" not in d:
            continue
        factor = (d.get("perturbation") or {}).get("factor", ORIGINAL)
        n = int(d.get(M.EVAL_NUM_EPISODES, len(d.get("episodes", [])) or 1))
        task = str(d["evaluated_on"].get("task"))
        out.append(Evaluation(_method(d.get("checkpoint", str(f))), task, factor,
                              float(d[M.EVAL_SUCCESS_RATE]) * n, n, str(f)))
    if not out:
        raise FileNotFoundError(f"no evaluation results (eval_metaworld.py JSONs) under "
                                f"{[str(p) for p in paths]}")
    return out


@dataclasses.dataclass
class RobustnessTable:
    """Success per (method, task) and factor, pooled over the JSONs of one cell."""

    factors: list[str]
    rows: dict[tuple[str, str], dict[str, tuple[float, int]]]  # -> factor -> (rate, episodes)

    def cells(self) -> Iterable[tuple[str, str, str, float, int, float | None, float | None]]:
        """``(method, task, factor, rate, episodes, abs drop, rel drop)`` rows (drops in
        points and % of the original; None without an original)."""
        for (method, task), per in self.rows.items():
            base = per.get(ORIGINAL)
            for factor in self.factors:
                if factor not in per:
                    continue
                rate, n = per[factor]
                drop = rel = None
                if base is not None and factor != ORIGINAL:
                    drop = 100 * (base[0] - rate)
                    rel = 100 * (base[0] - rate) / base[0] if base[0] > 0 else None
                yield method, task, factor, rate, n, drop, rel

    def markdown(self) -> str:
        """One row per method and task (plus each method's mean over tasks when it has
        several); each factor's cell: success %, then (absolute drop, relative drop)."""
        head = "| method | task | " + " | ".join(self.factors) + " |"
        lines = ["### Perturbed evaluation: success % (drop in points, relative drop)", "",
                 head, "|" + "---|" * (len(self.factors) + 2)]
        for (method, task), per in self._with_means().items():
            base = per.get(ORIGINAL)
            cells = []
            for factor in self.factors:
                if factor not in per:
                    cells.append("n/a")
                    continue
                rate, n = per[factor]
                text = f"{100 * rate:.0f}"
                if factor != ORIGINAL and base is not None:
                    rel = (f", {100 * (base[0] - rate) / base[0]:+.0f}%" if base[0] > 0 else "")
                    text += f" ({100 * (base[0] - rate):+.0f}{rel})"
                cells.append(text)
            lines.append(f"| {method} | {task} | " + " | ".join(cells) + " |")
        counts = sorted({n for per in self.rows.values() for _, n in per.values()})
        lines += ["", f"Episodes per cell: {', '.join(map(str, counts))}. A positive drop is a "
                  "loss."]
        return "\n".join(lines)

    def _with_means(self) -> dict[tuple[str, str], dict[str, tuple[float, int]]]:
        out = dict(self.rows)
        methods = sorted({m for m, _ in self.rows})
        for method in methods:
            tasks = [per for (m, _), per in self.rows.items() if m == method]
            if len(tasks) < 2:
                continue
            mean = {}
            for factor in self.factors:
                got = [per[factor] for per in tasks if factor in per]
                if len(got) == len(tasks):
                    mean[factor] = (sum(r for r, _ in got) / len(got), sum(n for _, n in got))
            out[(method, "mean")] = mean
        return dict(sorted(out.items(), key=lambda kv: (kv[0][0], kv[0][1] == "mean", kv[0][1])))

    def write_csv(self, path: str | os.PathLike) -> Path:
        path = Path(path)
        with atomic_path(path) as tmp, tmp.open("w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["method", "task", "factor", "success_rate", "episodes", "drop_points",
                        "relative_drop_percent"])
            for row in self.cells():
                w.writerow(["" if v is None else v for v in row])
        return path

    def plot(self, path: str | os.PathLike) -> Path:
        """Grouped bars: each method's mean success over its tasks, per factor."""
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        means = {k: v for k, v in self._with_means().items()}
        methods = sorted({m for m, _ in self.rows})
        fig, ax = plt.subplots(figsize=(1.6 + 1.2 * len(self.factors), 3.6))
        width = 0.8 / max(len(methods), 1)
        for i, method in enumerate(methods):
            tasks = [t for m, t in self.rows if m == method]
            per = means.get((method, "mean")) if len(tasks) > 1 else self.rows[(method, tasks[0])]
            ys = [100 * per[f][0] if per and f in per else float("nan") for f in self.factors]
            xs = [j + (i - (len(methods) - 1) / 2) * width for j in range(len(self.factors))]
            ax.bar(xs, ys, width, label=method)
        ax.set_xticks(range(len(self.factors)), self.factors, rotation=20)
        ax.set_ylabel("success %")
        ax.set_ylim(0, 100)
        ax.legend(fontsize=8)
        ax.set_title("Perturbed evaluation (mean over tasks)")
        fig.tight_layout()
        path = Path(path)
        with atomic_path(path) as tmp:
            fig.savefig(tmp, format="png", dpi=120)
        plt.close(fig)
        return path


def robustness_table(evaluations: Sequence[Evaluation]) -> RobustnessTable:
    """Pool the evaluations per (method, task, factor) (episode-weighted)."""
    pooled: dict[tuple[str, str], dict[str, list[float]]] = {}
    for e in evaluations:
        cell = pooled.setdefault((e.method, e.task), {}).setdefault(e.factor, [0.0, 0])
        cell[0] += e.successes
        cell[1] += e.episodes
    seen = {f for per in pooled.values() for f in per}
    factors = [f for f in FACTOR_ORDER if f in seen] + sorted(seen - set(FACTOR_ORDER))
    rows = {k: {f: (s / n, int(n)) for f, (s, n) in per.items()}
            for k, per in sorted(pooled.items())}
    return RobustnessTable(factors, rows)
