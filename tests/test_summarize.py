"""The results summarizer on synthetic run directories with known numbers."""

from __future__ import annotations

import csv
import dataclasses
import importlib.util
import io
import json
from pathlib import Path

import pytest
import yaml

from lift3d_rl.config import BCConfig
from lift3d_rl.envs import load_benchmark
from lift3d_rl.reporting import (
    RUN_FORMAT,
    build_tables,
    find_run_dirs,
    load_runs,
    method_label,
    paper_rows,
    write_outputs,
)

REPO = Path(__file__).resolve().parents[1]


def make_run(
    root: Path,
    encoder: str,
    task: str,
    camera: str,
    seed: int,
    best: float | None,
    last: float | None,
    curve=(),
    exp_name: str = "bc",
    method: str | None = None,
    num_evals: int | None = None,
    **encoder_fields,
) -> Path:
    """A run directory as the recipe writes it (``summary.json`` only if ``best`` given)."""
    cfg = BCConfig()
    cfg.env.task, cfg.env.camera, cfg.seed = task, camera, seed
    cfg.policy.encoder.name = encoder
    cfg.policy.method = method
    cfg.logger.exp_name = exp_name
    for k, v in encoder_fields.items():
        setattr(cfg.policy.encoder, k, v)
    suffix = "_".join(f"{k}{v}" for k, v in encoder_fields.items())
    path = root / f"{method or encoder}{suffix}_{exp_name}" / task / camera / f"seed{seed}"
    path.mkdir(parents=True)
    (path / RUN_FORMAT.config).write_text(yaml.safe_dump(dataclasses.asdict(cfg)))
    if best is not None:
        summary = {RUN_FORMAT.best: best, RUN_FORMAT.last: last, "task": task}
        if num_evals is not None:
            summary[RUN_FORMAT.num_evals] = num_evals
        (path / RUN_FORMAT.summary).write_text(json.dumps(summary))
    with open(path / RUN_FORMAT.metrics, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow([RUN_FORMAT.curve_x, "step", RUN_FORMAT.curve_y, "train/loss"])
        for epoch, rate in curve:
            w.writerow([epoch, epoch * 10, rate, 0.1])
        w.writerow([99, 990, "", 0.05])  # a training-only row: no evaluation
    return path


# (encoder, task) -> [(camera, seed, best, last)], cameras corner/corner2 x seeds 0/1
KNOWN = {
    ("pointnet", "button-press"): [
        ("corner", 0, 1.0, 0.8),
        ("corner", 1, 0.8, 0.8),
        ("corner2", 0, 0.6, 0.4),
        ("corner2", 1, 0.4, 0.4),
    ],
    ("pointnet", "shelf-place"): [
        ("corner", 0, 0.2, 0.0),
        ("corner", 1, 0.4, 0.4),
        ("corner2", 0, 0.0, 0.0),
        ("corner2", 1, 0.2, 0.0),
    ],
    ("dp3_encoder", "button-press"): [
        ("corner", 0, 1.0, 1.0),
        ("corner", 1, 1.0, 1.0),
        ("corner2", 0, 1.0, 0.96),
        ("corner2", 1, 0.92, 0.92),
    ],
    # corner2 seed 1 is missing
    ("dp3_encoder", "shelf-place"): [
        ("corner", 0, 0.5, 0.5),
        ("corner", 1, 0.5, 0.5),
        ("corner2", 0, 0.5, 0.5),
    ],
}


@pytest.fixture
def sweep(tmp_path: Path) -> Path:
    for (enc, task), rows in KNOWN.items():
        for cam, seed, best, last in rows:
            make_run(tmp_path, enc, task, cam, seed, best, last, curve=[(0, best / 2), (5, best)])
    return tmp_path


def test_known_numbers(sweep: Path) -> None:
    t = build_tables(load_runs([sweep]))
    assert t.methods == ["dp3_encoder", "pointnet"]
    assert t.tasks == ["button-press", "shelf-place"]  # benchmark order
    assert t.cameras == ["corner", "corner2"] and t.seeds == [0, 1]
    cell = t.task_cells[("best", "pointnet", "button-press")]
    assert cell.value == pytest.approx(70.0) and cell.n == 4 and cell.expected == 4
    assert cell.std == pytest.approx(22.3607, abs=1e-3)
    assert t.task_cells[("last", "pointnet", "button-press")].value == pytest.approx(60.0)
    assert t.task_cells[("best", "dp3_encoder", "button-press")].value == pytest.approx(98.0)
    assert t.task_cells[("last", "dp3_encoder", "button-press")].value == pytest.approx(97.0)
    # Very hard (1) is shelf-place alone; Mean is over the table's two tasks.
    assert t.group_cells[("best", "pointnet", "Very hard")].value == pytest.approx(20.0)
    assert t.group_cells[("best", "pointnet", "Mean")].value == pytest.approx(45.0)
    assert t.group_cells[("last", "pointnet", "Mean")].value == pytest.approx(35.0)
    # Easy (7) has only one of its seven tasks here: incomplete, not a mean of one task.
    easy = t.group_cells[("best", "pointnet", "Easy")]
    assert easy.value is None and "6/7" in easy.missing


def test_missing_run_is_reported_not_averaged(sweep: Path) -> None:
    t = build_tables(load_runs([sweep]))
    cell = t.task_cells[("best", "dp3_encoder", "shelf-place")]
    assert cell.value is None and cell.n == 3 and cell.expected == 4
    assert cell.text() == "n/a (missing: corner2 seed 1)"
    assert t.group_cells[("best", "dp3_encoder", "Very hard")].value is None
    mean = t.group_cells[("best", "dp3_encoder", "Mean")]
    assert mean.value is None and "shelf-place" in mean.missing
    md = t.markdown()
    assert "n/a (missing: corner2 seed 1)" in md
    rows = list(csv.DictReader(io.StringIO(t.csv_text())))
    row = next(
        r
        for r in rows
        if r["metric"] == "best" and r["method"] == "dp3_encoder" and r["column"] == "shelf-place"
    )
    assert row["success_rate"] == "" and row["runs"] == "3" and "corner2 seed 1" in row["missing"]
    ok = next(
        r
        for r in rows
        if r["metric"] == "best" and r["method"] == "pointnet" and r["column"] == "button-press"
    )
    assert float(ok["success_rate"]) == pytest.approx(70.0)


def test_unfinished_run_counts_as_missing(sweep: Path) -> None:
    make_run(sweep, "dp3_encoder", "shelf-place", "corner2", 1, None, None)  # no summary.json
    t = build_tables(load_runs([sweep]))
    cell = t.task_cells[("best", "dp3_encoder", "shelf-place")]
    assert cell.text() == "n/a (missing: corner2 seed 1)"
    assert "Unfinished runs" in t.markdown()
    make_run(sweep / "more", "pointnet", "shelf-place", "corner2", 2, 1.0, 1.0)
    t = build_tables(load_runs([sweep]))
    assert t.seeds == [0, 1, 2]  # a new seed is expected in every cell
    assert "seeds 1, 2" in t.task_cells[("best", "dp3_encoder", "shelf-place")].missing


def test_expected_sets_and_benchmark_tasks(sweep: Path) -> None:
    runs = load_runs([sweep])
    t = build_tables(runs, seeds=[0], cameras=["corner"])
    assert t.task_cells[("best", "dp3_encoder", "shelf-place")].value == pytest.approx(50.0)
    assert t.group_cells[("best", "pointnet", "Mean")].value == pytest.approx(60.0)
    t = build_tables(runs, tasks=["button-press", "reach"])
    assert t.task_cells[("best", "pointnet", "reach")].text() == "n/a (no runs)"
    t = build_tables(runs, groups={})
    assert "MetaWorld groups" not in t.markdown()


def test_hydra_folders_are_not_runs(sweep: Path) -> None:
    run = next(p.parent for p in sweep.rglob(RUN_FORMAT.config))
    (run / ".hydra").mkdir()
    (run / ".hydra" / RUN_FORMAT.config).write_text((run / RUN_FORMAT.config).read_text())
    assert len(find_run_dirs([sweep])) == 15
    assert len(load_runs([sweep])) == 15


def test_duplicates_and_bad_paths(sweep: Path, tmp_path: Path) -> None:
    make_run(sweep / "copy", "pointnet", "button-press", "corner", 0, 0.1, 0.1)
    with pytest.raises(ValueError, match="two runs for method 'pointnet'"):
        load_runs([sweep])
    with pytest.raises(FileNotFoundError, match="no such run directory"):
        find_run_dirs([tmp_path / "nope"])
    (tmp_path / "empty").mkdir()
    with pytest.raises(FileNotFoundError, match="holds no run"):
        find_run_dirs([tmp_path / "empty"])


def test_method_labels(tmp_path: Path) -> None:
    base = yaml.safe_load(yaml.safe_dump(dataclasses.asdict(BCConfig())))
    assert method_label(base) == "lift3d/tiny"
    base["policy"]["encoder"]["num_planes"] = 1
    base["policy"]["encoder"]["update"] = "frozen"
    assert method_label(base) == "lift3d/tiny num_planes=1 update=frozen"
    base["policy"]["encoder"]["name"] = "pointnet"
    assert method_label(base) == "pointnet"  # ViT fields do not name a PointNet
    assert method_label(base, "exp_name") == "bc"
    assert method_label(base, "policy.encoder.name,seed") == "name=pointnet seed=0"
    with pytest.raises(ValueError, match="no config field 'policy.nope'"):
        method_label(base, "policy.nope")
    make_run(tmp_path, "lift3d", "reach", "corner", 0, 1.0, 1.0, num_planes=1)
    make_run(tmp_path, "lift3d", "reach", "corner", 0, 0.5, 0.5)
    t = build_tables(load_runs([tmp_path]))
    assert t.methods == ["lift3d/tiny", "lift3d/tiny num_planes=1"]


def test_cli_writes_markdown_csv_png(sweep: Path, tmp_path: Path, capsys) -> None:
    spec = importlib.util.spec_from_file_location("summarize", REPO / "recipes" / "summarize.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    out = tmp_path / "out"
    assert mod.main([str(sweep / "*"), "--out", str(out), "--tasks", "metaworld"]) == 0
    printed = capsys.readouterr().out
    assert (
        "| Method | Seeds | Easy (7) | Medium (5) | Hard (2) | Very hard (1) | Mean S.R. |"
        in printed
    )
    md = (out / "results.md").read_text()
    assert "| dp3_encoder | 2 |" in md and "n/a (no runs)" in md  # 13 of the 15 tasks never ran
    assert (out / "results.csv").read_text().startswith("metric,method,")
    assert (out / "success_curves.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not [p for p in out.iterdir() if p.name.startswith(".")]  # no temp files left


def test_write_outputs_without_plot(sweep: Path, tmp_path: Path) -> None:
    paths = write_outputs(build_tables(load_runs([sweep])), tmp_path / "o", plot=False)
    assert [p.name for p in paths] == ["results.md", "results.csv"]


def test_ours_next_to_the_papers_table6(tmp_path: Path, capsys) -> None:
    """Runs of a method preset (policy.method) are printed beside the paper's numbers."""
    for task, best in (("reach", 0.6), ("handle-pull", 0.3)):
        for camera in ("corner", "corner2"):
            make_run(tmp_path / "sweep", "pointnet", task, camera, 0, best, best / 2,
                     method="pointnet", num_evals=10)
    # the encoder alone (no method preset) is not the paper's row
    make_run(tmp_path / "sweep", "pointnet_lite", "reach", "corner", 0, 0.9, 0.9)
    t = build_tables(load_runs([tmp_path / "sweep"]))
    assert set(t.paper) == {"pointnet"} and t.paper["pointnet"].name == "PointNet"
    assert t.paper_value("pointnet", "reach") == 52.0
    assert t.paper_value("pointnet", "handle-pull") == 4.0
    assert t.paper_value("pointnet", "Easy") == pytest.approx(72.0)  # Table 4: all 7 tasks
    assert t.paper_value("pointnet", "Mean") == pytest.approx(28.0)  # this table's 2 tasks
    assert t.evals_text("pointnet") == "10"
    header, rows = t.paper_rows("tasks")
    assert header == ["Method", "Evals", "reach", "handle-pull", "Mean S.R."]
    assert rows == [["pointnet (ours, best)", "10", "60.0", "30.0", "45.0"],
                    ["PointNet (paper)", "", "52.0", "4.0", "28.0"],
                    ["ours - paper", "", "+8.0", "+26.0", "+17.0"]]
    md = t.markdown()
    assert "## Against the paper (Table 6)" in md
    assert "| PointNet (paper) |  | 72.0 | 37.6 | 66.0 | 14.0 | 28.0 |" in md  # Table 4, Mean
    paper_csv = [r for r in csv.DictReader(io.StringIO(t.csv_text())) if r["metric"] == "paper"]
    assert {(r["column"], r["success_rate"]) for r in paper_csv if r["kind"] == "task"} == {
        ("reach", "52.0000"), ("handle-pull", "4.0000")}
    assert "Against the paper" not in build_tables(load_runs([tmp_path / "sweep"]),
                                                   paper={}).markdown()


def _adroit_run(root: Path, encoder: str, task: str, seed: int, best: float) -> Path:
    path = make_run(root / "adroit", encoder, task, "vil_camera", seed, best, best)
    cfg = yaml.safe_load((path / RUN_FORMAT.config).read_text())
    cfg["env"]["suite"] = "adroit"
    (path / RUN_FORMAT.config).write_text(yaml.safe_dump(cfg))
    return path


ADROIT = {"pointnet": {"hammer": 0.6, "door": 1.0, "pen": 0.48}, "dp3_encoder": {
    "hammer": 0.88, "door": 1.0}}


def test_adroit_next_to_metaworld_as_in_tables_4_and_6(sweep: Path, tmp_path: Path, capsys):
    for enc, tasks in ADROIT.items():
        for task, best in tasks.items():
            for seed in (0, 1):
                _adroit_run(sweep, enc, task, seed, best)
    make_run(sweep, "pointnet", "hammer", "corner", 0, 0.3, 0.3)  # MetaWorld's hammer
    t = build_tables(load_runs([sweep]))
    assert t.tasks == ["button-press", "hammer", "shelf-place",
                       "adroit/hammer", "adroit/door", "adroit/pen"]
    assert t.suite_cameras == {"metaworld": ["corner", "corner2"], "adroit": ["vil_camera"]}
    # Adroit cells expect vil_camera x seeds {0, 1} only; the two hammers are apart
    assert t.task_cells[("best", "pointnet", "adroit/hammer")].value == pytest.approx(60.0)
    assert t.task_cells[("best", "pointnet", "adroit/hammer")].expected == 2
    assert t.task_cells[("best", "pointnet", "hammer")].missing.startswith("missing:")
    adroit_mean = t.group_cells[("best", "pointnet", "Mean adroit")]
    assert adroit_mean.value == pytest.approx((60 + 100 + 48) / 3)
    dp3_mean = t.group_cells[("best", "dp3_encoder", "Mean adroit")]
    assert "adroit/pen" in dp3_mean.missing  # no pen runs
    overview = [h for h, _, _ in t.columns("groups")]
    assert overview == ["Easy (7)", "Medium (5)", "Hard (2)", "Very hard (1)",
                        "MetaWorld Mean S.R.", "adroit/hammer", "adroit/door", "adroit/pen",
                        "Adroit Mean S.R."]  # Table 4
    per_task = [h for h, _, _ in t.columns("tasks")]
    assert per_task[:4] == ["adroit/hammer", "adroit/door", "adroit/pen", "Adroit Mean S.R."]
    assert per_task[4:] == ["button-press", "hammer", "shelf-place", "MetaWorld Mean S.R."]
    spec = importlib.util.spec_from_file_location("summarize", REPO / "recipes" / "summarize.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    assert mod.main([str(sweep), "--out", str(tmp_path / "o"), "--tasks", "metaworld,adroit",
                     "--no-plot"]) == 0
    printed = capsys.readouterr().out
    assert ("| Easy (7) | Medium (5) | Hard (2) | Very hard (1) | MetaWorld Mean S.R. | "
            "adroit/hammer | adroit/door | adroit/pen | Adroit Mean S.R. |") in printed
    assert "| pointnet | 2 | n/a (6/7 tasks incomplete" in printed
    assert "| 60.0 | 100.0 | 48.0 | 69.3 |" in printed  # pointnet's Adroit block


def test_adroit_runs_next_to_the_papers_adroit_numbers(tmp_path: Path) -> None:
    """The Adroit rows of Tables 4/6 ship with envs/adroit.yaml and merge with MetaWorld's."""
    rows = paper_rows(["metaworld", "adroit"])
    assert rows["lift3d_clip"].name == "Lift3D (CLIP)"
    assert rows["lift3d_clip"].success["adroit/pen"] == 64.0
    assert rows["lift3d_clip"].success["reach"] == 74.0  # MetaWorld's numbers kept
    assert rows["dp3"].success["adroit/pen"] == 12.0
    bench = load_benchmark("adroit")
    for name, row in bench["paper"]["rows"].items():  # the Mean S.R. column of Table 4
        assert set(row["success"]) == set(bench["groups"]["adroit"]), name
        mean = sum(row["success"].values()) / 3
        assert abs(mean - row["groups"]["adroit"]) < 0.051, (name, mean)
    for task, best in {"hammer": 1.0, "door": 0.96, "pen": 0.6}.items():
        path = _adroit_run(tmp_path, "lift3d", task, 0, best)
        cfg = yaml.safe_load((path / RUN_FORMAT.config).read_text())
        cfg["policy"]["method"] = "lift3d_clip"
        cfg["policy"]["encoder"]["update"] = "lora"  # as the preset sets it
        (path / RUN_FORMAT.config).write_text(yaml.safe_dump(cfg))
    t = build_tables(load_runs([tmp_path]))
    assert t.methods == ["lift3d_clip"] and t.paper["lift3d_clip"].name == "Lift3D (CLIP)"
    assert t.paper_value("lift3d_clip", "adroit/pen") == 64.0
    assert t.paper_value("lift3d_clip", "Mean") == pytest.approx(88.0)
    header, body = t.paper_rows("tasks")
    assert body[1][:2] == ["Lift3D (CLIP) (paper)", ""] and body[2][0] == "ours - paper"


def test_an_ablation_of_a_method_preset_is_not_the_preset(tmp_path: Path) -> None:
    base = yaml.safe_load(yaml.safe_dump(dataclasses.asdict(BCConfig())))
    base["policy"]["method"] = "lift3d_clip"
    base["policy"]["encoder"]["update"] = "lora"
    assert method_label(base) == "lift3d_clip"
    base["policy"]["encoder"]["num_planes"] = 2
    base["policy"]["encoder"]["update"] = "full"
    assert method_label(base) == "lift3d_clip num_planes=2 update=full"
    base["policy"]["encoder"]["name"] = "pointnet"  # baselines: the preset name alone
    base["policy"]["method"] = "pointnet"
    assert method_label(base) == "pointnet"


def test_one_task_run_prints_no_table_of_empty_groups(tmp_path: Path, capsys) -> None:
    for seed in (0, 1):
        make_run(tmp_path / "runs", "pointnet", "button-press", "corner", seed, 0.8, 0.6)
    spec = importlib.util.spec_from_file_location("summarize", REPO / "recipes" / "summarize.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    assert mod.main([str(tmp_path / "runs"), "--out", str(tmp_path / "o"), "--no-plot"]) == 0
    printed = capsys.readouterr().out
    assert "n/a (" not in printed and "Easy (7)" not in printed
    assert "MetaWorld groups" not in printed
    assert "| pointnet | 2 | 80.0 | 80.0 |" in printed  # per task: button-press, Mean
    assert "`--all-groups` shows them" in printed
    # asked for: every group, incomplete ones as n/a
    assert mod.main([str(tmp_path / "runs"), "--out", str(tmp_path / "o"), "--no-plot",
                     "--all-groups"]) == 0
    printed = capsys.readouterr().out
    assert "| Easy (7) | Medium (5) |" in printed and "n/a (6/7 tasks incomplete" in printed
    # a group with data stays: shelf-place alone is Very hard (1)
    make_run(tmp_path / "runs", "pointnet", "shelf-place", "corner", 0, 0.2, 0.2)
    make_run(tmp_path / "runs", "pointnet", "shelf-place", "corner", 1, 0.4, 0.2)
    tables = build_tables(load_runs([tmp_path / "runs"]), all_groups=False)
    assert [h for h, _, _ in tables.columns("groups")] == ["Very hard (1)", "Mean S.R."]
    assert tables.hidden_groups == ["Easy", "Medium", "Hard"]
