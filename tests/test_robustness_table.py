"""The perturbed-evaluation table (recipes/summarize.py --robustness)."""

from __future__ import annotations

import csv
import importlib.util
import json
from pathlib import Path

import pytest
import yaml

from lift3d_rl.reporting.robustness import load_evaluations, robustness_table

ROOT = Path(__file__).resolve().parents[1]


def _summarize():
    spec = importlib.util.spec_from_file_location("summarize", ROOT / "recipes" / "summarize.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _eval(run: Path, task: str, factor: str | None, rate: float, n: int = 10) -> None:
    (run / "checkpoints").mkdir(parents=True, exist_ok=True)
    d = {"eval/success_rate": rate, "eval/num_episodes": n, "checkpoint":
         str(run / "checkpoints" / "best.pt"), "evaluated_on": {"suite": "metaworld",
                                                                  "task": task}}
    if factor:
        d["perturbation"] = {"factor": factor, "factors": [factor], "config": {}}
    (run / "robustness").mkdir(exist_ok=True)
    (run / "robustness" / f"{task}_{factor or 'original'}.json").write_text(json.dumps(d))


def _runs(tmp_path: Path) -> Path:
    for method, rates in (("lift3d", (0.8, 0.6, 0.4)), ("pointnet", (0.5, 0.5, 0.0))):
        run = tmp_path / method
        run.mkdir()
        (run / "config.yaml").write_text(yaml.safe_dump(
            {"policy": {"method": method, "encoder": {"name": method}}}))
        for task in ("reach", "push"):
            _eval(run, task, None, rates[0])
            _eval(run, task, "camera", rates[1])
            _eval(run, task, "noise", rates[2])
    (tmp_path / "unrelated.json").write_text("[1, 2]")
    return tmp_path


def test_table_has_original_each_factor_and_the_drops(tmp_path):
    table = robustness_table(load_evaluations([_runs(tmp_path)]))
    assert table.factors == ["original", "camera", "noise"]
    cells = {(m, t, f): (r, d, rel) for m, t, f, r, _, d, rel in table.cells()}
    assert cells[("lift3d", "reach", "original")] == (0.8, None, None)
    rate, drop, rel = cells[("lift3d", "reach", "noise")]
    assert rate == 0.4 and drop == pytest.approx(40) and rel == pytest.approx(50)
    assert cells[("pointnet", "push", "camera")][1:] == (pytest.approx(0), pytest.approx(0))
    md = table.markdown()
    assert "| lift3d | reach | 80 | 60 (+20, +25%) | 40 (+40, +50%) |" in md
    assert "| lift3d | mean | 80 |" in md  # each method's mean over its tasks


def test_summarize_writes_the_table_csv_and_plot(tmp_path, capsys):
    out, runs = tmp_path / "out", tmp_path / "runs"
    runs.mkdir()
    assert _summarize().main([str(_runs(runs)), "--robustness", "--out", str(out)]) == 0
    assert "Perturbed evaluation" in capsys.readouterr().out
    rows = list(csv.DictReader((out / "robustness.csv").open()))
    assert len(rows) == 12 and {r["factor"] for r in rows} == {"original", "camera", "noise"}
    assert (out / "robustness.png").stat().st_size > 1000
    assert (out / "robustness.md").read_text().startswith("### Perturbed evaluation")
    with pytest.raises(FileNotFoundError, match="no evaluation results"):
        load_evaluations([tmp_path / "out"])


def test_summarize_robustness_without_out_writes_beside_the_runs(tmp_path, capsys):
    """No ``--out``: the default ``<first runs argument>/results`` (was a TypeError)."""
    runs = tmp_path / "runs"
    runs.mkdir()
    assert _summarize().main([str(_runs(runs)), "--robustness", "--no-plot"]) == 0
    out = runs / "results"
    assert (out / "robustness.md").read_text().startswith("### Perturbed evaluation")
    assert len(list(csv.DictReader((out / "robustness.csv").open()))) == 12
    assert sorted(p.name for p in out.iterdir()) == ["robustness.csv", "robustness.md"]
    assert f"wrote {out / 'robustness.md'}" in capsys.readouterr().out
