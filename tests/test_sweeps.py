"""Sweeps on hydra's launcher plugins: shipped configs, restartable jobs, partial summaries.

The end-to-end tests run ``tests/toy_sweep_app.py`` (the recipe's presets on the toy env)
as a real ``-m`` command in a subprocess.
"""

from __future__ import annotations

import csv
import dataclasses
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from lift3d_rl.config import BCConfig, register_configs
from lift3d_rl.launchers import (
    LAUNCHER_PLUGINS,
    LauncherPluginMissing,
    check_launcher_config,
    quiet_schema_matching_warning,
)
from lift3d_rl.runs import RunDir
from lift3d_rl.training.logger import read_metrics_csv
from lift3d_rl.training.resume_checks import RESUMABLE_KEYS, flatten_config

ROOT = Path(__file__).resolve().parents[1]
CONF = ROOT / "recipes" / "conf"
APP = ROOT / "tests" / "toy_sweep_app.py"
CAMERAS = ("corner", "corner2")


def _compose(name: str, overrides: list[str]):
    register_configs()
    quiet_schema_matching_warning()
    with initialize_config_dir(str(CONF), version_base="1.3"):
        return compose(name, overrides=overrides, return_hydra_config=True)


@pytest.mark.parametrize("name", sorted(LAUNCHER_PLUGINS))
def test_shipped_launcher_configs_compose(name):
    cfg = _compose("sweep_quick", [f"hydra/launcher={name}"])
    launcher = cfg.hydra.launcher
    assert launcher._target_.startswith(LAUNCHER_PLUGINS[name].module + ".")
    assert (cfg.hydra.callbacks.require_launcher_plugin._target_
            == "lift3d_rl.launchers.require_launcher_plugin")
    if name == "submitit_slurm":
        assert (launcher.gpus_per_node, launcher.cpus_per_task, launcher.timeout_min) == (1, 16,
                                                                                        120)
        assert launcher.partition is None and launcher.max_num_timeout >= 1
        over = _compose("sweep_quick", [f"hydra/launcher={name}", "hydra.launcher.partition=gpu",
                                        "hydra.launcher.timeout_min=30"]).hydra.launcher
        assert (over.partition, over.timeout_min) == ("gpu", 30)
    if name == "joblib":
        assert _compose("sweep_quick", [f"hydra/launcher={name}", "hydra.launcher.n_jobs=7"]
                        ).hydra.launcher.n_jobs == 7


def test_sweep_presets_are_restartable():
    for preset in sorted(p.stem for p in CONF.glob("sweep_*.yaml")):
        cfg = _compose(preset, [])
        sweep = OmegaConf.to_container(cfg.hydra.sweep)  # unresolved
        assert cfg.resume == "auto", preset
        assert sweep["subdir"] == "${hydra.job.override_dirname}", preset
        assert "${now:" not in sweep["dir"], preset  # the same directory on re-launch


def test_job_dirs_ignore_exactly_the_resumable_keys():
    """A re-launch may change a resumable key (device, eval.num_envs, ...) without moving
    the job to a new directory; any other key names a different run."""
    layout = yaml.safe_load((CONF / "sweep" / "restartable.yaml").read_text())
    excluded = set(layout["hydra"]["job"]["config"]["override_dirname"]["exclude_keys"])
    leaves = flatten_config(dataclasses.asdict(BCConfig()))
    resumable = {k for k in leaves if any(k == p or k.startswith(p + ".") for p in RESUMABLE_KEYS)}
    assert excluded == resumable


def test_missing_plugin_error_names_the_extra(monkeypatch):
    monkeypatch.setattr("importlib.util.find_spec", lambda name: None)
    target = "hydra_plugins.hydra_submitit_launcher.submitit_launcher.SlurmLauncher"
    with pytest.raises(LauncherPluginMissing, match=r"lift3d_rl\[submitit\].*hydra-submitit"):
        check_launcher_config({"_target_": target})
    check_launcher_config({"_target_": "hydra._internal.core_plugins.basic_launcher.X"})


def _env(**extra: str) -> dict[str, str]:
    env = dict(os.environ, LIFT3D_RECIPES_CONF=str(CONF), **extra)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT / "src"), str(ROOT / "tests"),
                                         env.get("PYTHONPATH", "")])
    return env


def _sweep(sweep_dir: Path, *overrides: str, env: dict[str, str] | None = None,
           check: bool = True) -> subprocess.CompletedProcess:
    cmd = [sys.executable, str(APP), "-m", f"hydra.sweep.dir={sweep_dir}", *overrides]
    out = subprocess.run(cmd, env=env or _env(), capture_output=True, text=True, timeout=600,
                         cwd=sweep_dir.parent)
    if check and out.returncode != 0:
        raise AssertionError(f"sweep failed ({out.returncode}):\n{out.stdout}\n{out.stderr}")
    return out


def _job_dirs(sweep_dir: Path) -> dict[str, RunDir]:
    runs = {c: [d for d in sweep_dir.iterdir() if f"env.camera={c}," in d.name] for c in CAMERAS}
    assert all(len(v) == 1 for v in runs.values()), runs  # one directory per job, no duplicates
    return {c: RunDir(v[0]) for c, v in runs.items()}


def _summarize(sweep_dir: Path, out: Path) -> list[dict[str, str]]:
    res = subprocess.run([sys.executable, str(ROOT / "recipes" / "summarize.py"), str(sweep_dir),
                          "--out", str(out), "--no-plot"], env=_env(), capture_output=True,
                         text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    with open(out / "results.csv", newline="") as f:
        return list(csv.DictReader(f))


def _task_rows(rows: list[dict[str, str]]) -> list[dict[str, str]]:
    return [r for r in rows if r["kind"] == "task"]


@pytest.mark.slow
def test_missing_plugin_stops_the_sweep_before_any_job(tmp_path):
    shadow = tmp_path / "shadow" / "hydra_plugins"  # a regular package hides the plugins
    shadow.mkdir(parents=True)
    (shadow / "__init__.py").write_text("")
    env = _env()
    env["PYTHONPATH"] = os.pathsep.join([str(shadow.parent), env["PYTHONPATH"]])
    out = _sweep(tmp_path / "sweep", "hydra/launcher=joblib", env=env, check=False)
    assert out.returncode != 0
    assert "pip install 'lift3d_rl[joblib]'" in out.stderr + out.stdout
    assert not any((tmp_path / "sweep").glob("*/config.yaml"))  # no job ran


def test_killed_sweep_relaunched_skips_finished_and_resumes_unfinished(tmp_path):
    """Basic launcher, killed (SIGKILL) in its second job after epoch 1's checkpoint; the
    re-launch on joblib (2 jobs at once) must leave the finished job alone and finish
    the other from its last.pt; summarize reads the sweep before and after."""
    sweep = tmp_path / "sweep"
    marker = tmp_path / "killed"
    first = _sweep(sweep, env=_env(TOY_KILL=f"corner2:{marker}"), check=False)
    assert first.returncode == -signal.SIGKILL and marker.exists(), first.stderr
    jobs = _job_dirs(sweep)
    done, killed = jobs["corner"], jobs["corner2"]
    assert done.is_finished() and not killed.is_finished() and killed.last.is_file()
    assert [r["epoch"] for r in read_metrics_csv(killed.metrics)] == [1]
    frozen = {p: (p.stat().st_mtime_ns, p.read_bytes()) for p in
              (done.summary, done.last, done.metrics)}
    epoch1 = read_metrics_csv(killed.metrics)[0]

    partial = _task_rows(_summarize(sweep, tmp_path / "partial"))
    assert partial and all((r["runs"], r["expected_runs"]) == ("1", "2") and "corner2" in
                           r["missing"] and not r["success_rate"] for r in partial)

    _sweep(sweep, "hydra/launcher=joblib", "hydra.launcher.n_jobs=2")
    jobs = _job_dirs(sweep)
    assert all(j.is_finished() for j in jobs.values())
    assert {p: (p.stat().st_mtime_ns, p.read_bytes()) for p in frozen} == frozen  # not redone
    rows = read_metrics_csv(jobs["corner2"].metrics)
    assert [r["epoch"] for r in rows] == [1, 2] and rows[0] == epoch1  # resumed, not restarted
    assert jobs["corner2"].read_summary()["epochs_completed"] == 2

    complete = _task_rows(_summarize(sweep, tmp_path / "complete"))
    assert complete and all(r["runs"] == "2" and not r["missing"] and r["success_rate"]
                            for r in complete)


@pytest.mark.slow
def test_fresh_joblib_sweep_of_two_jobs_finishes_and_summarises(tmp_path):
    sweep = tmp_path / "sweep"
    out = _sweep(sweep, "hydra/launcher=joblib", "hydra.launcher.n_jobs=2")
    assert "Joblib" in out.stdout + out.stderr  # hydra names the launcher it used
    jobs = _job_dirs(sweep)
    assert all(j.is_finished() for j in jobs.values())
    assert {j.read_summary()["camera"] for j in jobs.values()} == set(CAMERAS)
    rows = _task_rows(_summarize(sweep, tmp_path / "results"))
    assert rows and all(r["runs"] == "2" and not r["missing"] for r in rows)


@pytest.mark.slow
def test_submitit_local_sweep_finishes_and_summarises(tmp_path):
    sweep = tmp_path / "sweep"
    _sweep(sweep, "hydra/launcher=submitit_local")
    jobs = _job_dirs(sweep)
    assert all(j.is_finished() for j in jobs.values())
    assert {j.read_summary()["camera"] for j in jobs.values()} == set(CAMERAS)
    assert (sweep / ".submitit").is_dir()  # went through submitit's executor
    rows = _task_rows(_summarize(sweep, tmp_path / "results"))
    assert rows and all(r["runs"] == "2" and not r["missing"] for r in rows)


def test_resume_auto_restarts_a_job_killed_before_its_first_checkpoint(tmp_path):
    from lift3d_rl.training import claim_run_dir

    run = RunDir(tmp_path / "job")
    run.checkpoints.mkdir(parents=True)
    run.best.write_bytes(b"partial")  # best.pt and a metrics row precede the first last.pt
    run.metrics.write_text("epoch\n1\n")
    claimed, mode = claim_run_dir("auto", str(run.root), False, "x")
    try:
        assert mode == "fresh" and not run.results()  # starts again, nothing half-kept
    finally:
        claimed.release()
