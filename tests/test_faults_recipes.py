"""Hostile-trial findings of the recipes and the training loop: bad options refused before
anything is written, outputs only where the command says, interrupts and faults that keep
what was already computed (toy env, no simulator)."""

from __future__ import annotations

import dataclasses
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf
from test_training_offline import _cfg, dataset  # noqa: F401 (the imported-dataset fixture)
from test_training_toys import make_toy_env, tiny_bc_config, toy_data_factory, toy_policy_factory
from torchrl.envs.transforms import Transform

from lift3d_rl.checks import ConfigError
from lift3d_rl.config import CameraShiftConfig, EvalConfig, PerturbConfig, register_configs
from lift3d_rl.runs import RunDir, load_checkpoint
from lift3d_rl.training import train
from lift3d_rl.training.checks import check_eval_config, eval_problems
from lift3d_rl.training.offline import check_offline_config, train_offline

ROOT = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT / "src"), str(ROOT / "tests")])}


def _eval_cfg(overrides: list[str]):
    register_configs()
    with initialize_config_dir(str(ROOT / "recipes" / "conf"), version_base="1.3"):
        return OmegaConf.to_object(compose("eval", overrides=["checkpoint=x.pt", *overrides]))


@pytest.mark.parametrize("option, value, limits", [
    ("azimuth", [-400, 400], "[-180, 180]"),
    ("azimuth", [0, 181], "[-180, 180]"),
    ("elevation", [-100, 0], "[-90, 90]"),
    ("distance", [float("nan"), 0.1], "finite"),
])
def test_camera_offsets_beyond_a_real_viewpoint_change_are_refused(option, value, limits):
    problems = eval_problems(EvalConfig(perturb=PerturbConfig(
        camera=CameraShiftConfig(**{option: value}))))
    assert len(problems) == 1 and f"eval.perturb.camera.{option}=" in problems[0]
    assert limits in problems[0], problems[0]


def test_camera_offsets_at_the_limits_are_accepted():
    ok = CameraShiftConfig(azimuth=[-180, 180], elevation=[-90, 90], distance=[-0.1, 0.3])
    assert eval_problems(EvalConfig(perturb=PerturbConfig(camera=ok))) == []


def test_the_recipe_refuses_azimuth_400_before_playing(tmp_path):
    cfg = _eval_cfg(["eval.perturb.camera.azimuth=[-400,400]"])
    with pytest.raises(ConfigError, match=r"eval\.perturb\.camera\.azimuth=\[-400.*-180, 180"):
        check_eval_config(cfg.eval, cfg.device)


@pytest.mark.parametrize("override, name", [
    ("+eval.perturb.blur=3", "eval.perturb.blur"),
    ("+eval.perturb.camera.roll=5", "eval.perturb.camera.roll"),
])
def test_an_unknown_perturbation_factor_is_refused_naming_the_valid_ones(override, name):
    """``+eval.perturb.blur=3`` composed fine and ran unperturbed, recording nothing."""
    cfg = _eval_cfg([override])
    with pytest.raises(ConfigError) as err:
        check_eval_config(cfg.eval, cfg.device)
    text = str(err.value)
    assert f"{name}: unknown option" in text, text
    if name == "eval.perturb.blur":
        for factor in ("camera", "noise", "lighting", "distractors", "layout"):
            assert f"'{factor}'" in text, factor


def _offline_cfg(overrides: list[str]):
    register_configs()
    with initialize_config_dir(str(ROOT / "recipes" / "conf"), version_base="1.3"):
        return OmegaConf.to_object(compose("offline", overrides=overrides))


def test_the_offline_presets_pass_the_up_front_checks():
    check_offline_config(_offline_cfg(["dataset=x"]))
    check_offline_config(_offline_cfg(["dataset=x", "+method=pointnet_lite"]))


@pytest.mark.parametrize("optim, field", [
    ({"epochs": 0}, "optim.epochs=0"),  # exited 0 with no checkpoint, best_val_loss NaN
    ({"lr": -1.0}, "optim.lr=-1.0"),  # failed only after the run directory was claimed
    ({"schedule": "cosine_typo"}, "optim.schedule='cosine_typo'"),
])
def test_offline_bc_refuses_bad_optim_options_before_writing(dataset, tmp_path, optim,  # noqa: F811
                                                             field):
    cfg = _cfg(dataset, tmp_path / "run")
    cfg.optim = dataclasses.replace(cfg.optim, **optim)
    with pytest.raises(ConfigError, match="nothing was run") as err:
        train_offline(cfg)
    assert field in str(err.value), str(err.value)
    assert not (tmp_path / "run").exists()  # no run directory claimed


class InterruptAtEvaluation:
    """``make_env`` stand-in that raises ``KeyboardInterrupt`` (a Ctrl-C) when the env of
    evaluation number ``at`` is built (one build per evaluation: no kept workers)."""

    def __init__(self, at: int) -> None:
        self.at, self.calls = at, 0

    def __call__(self, cfg, **kw):
        self.calls += 1
        if self.calls == self.at:
            raise KeyboardInterrupt
        return make_toy_env(cfg, **kw)


def _toy_run(tmp_path: Path, name: str, **over):
    cfg = tiny_bc_config(tmp_path / name, **{"optim.epochs": 3, "eval.episodes": 2,
                                             "eval.num_envs": 1, "eval.videos": 0,
                                             "eval.persistent_workers": False, **over})
    cfg.run_dir = str(tmp_path / name)
    return cfg


def test_ctrl_c_in_an_evaluation_keeps_the_epoch_and_resume_evaluates_it(tmp_path, capsys):
    """The epoch's last.pt came after its evaluation: a Ctrl-C there lost the epoch."""
    cfg = _toy_run(tmp_path, "run")
    with pytest.raises(KeyboardInterrupt):
        train(cfg, env_factory=InterruptAtEvaluation(at=2), policy_factory=toy_policy_factory,
              data_factory=toy_data_factory)
    run = RunDir(cfg.run_dir)
    counters = load_checkpoint(run.last)["counters"]
    assert counters["epoch"] == 2 and counters["num_evals"] == 1  # epoch 2 trained, kept
    assert counters["pending_row"]["epoch"] == 2
    assert f"resume with: resume={run.root}" in capsys.readouterr().err
    resumed = train(dataclasses.replace(cfg, resume=str(run.root)), env_factory=make_toy_env,
                    policy_factory=toy_policy_factory, data_factory=toy_data_factory)
    whole = train(_toy_run(tmp_path, "whole"), env_factory=make_toy_env,
                  policy_factory=toy_policy_factory, data_factory=toy_data_factory)
    for key in ("best_success_rate", "best_epoch", "last_success_rate", "num_evals",
                "epochs_completed", "steps"):
        assert resumed[key] == whole[key], key
    assert [r["epoch"] for r in load_checkpoint(run.last)["counters"]["rows"]] == [1, 2, 3]
    a = load_checkpoint(run.last)["model"]
    b = load_checkpoint(RunDir(tmp_path / "whole").last)["model"]
    assert all(torch.equal(a[k], b[k]) for k in a)  # the same weights as without the Ctrl-C


def test_the_success_rate_is_saved_before_the_videos(tmp_path, monkeypatch):
    """A full disk while the videos are written lost summary.json (the success rate)."""
    import errno

    from lift3d_rl.training import run as run_module

    def no_space(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(run_module, "record_videos", no_space)
    cfg = _toy_run(tmp_path, "run", **{"optim.epochs": 1, "eval.videos": 1})
    with pytest.raises(OSError, match="results are saved in .*summary.json") as err:
        train(cfg, env_factory=make_toy_env, policy_factory=toy_policy_factory,
              data_factory=toy_data_factory)
    assert err.value.errno == errno.ENOSPC
    summary = RunDir(cfg.run_dir).read_summary()
    assert summary["best_success_rate"] is not None and summary["epochs_completed"] == 1
    assert (tmp_path / "run" / "metrics.csv").is_file()


def _recipe(name: str, args: list[str], cwd: Path) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, str(ROOT / "recipes" / name), *args], cwd=cwd,
                            env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


@pytest.mark.slow  # about 20 s: the recipe's imports, the dataset check, an epoch
def test_bc_offline_writes_only_into_run_dir_and_ctrl_c_exits_130_quietly(dataset,  # noqa: F811
                                                                          tmp_path):
    """hydra's .hydra/ and log went to runs/offline/<date>/ in the current directory, and a
    Ctrl-C printed a 66-line traceback after the resume line."""
    cwd, run = tmp_path / "cwd", tmp_path / "elsewhere" / "run"
    cwd.mkdir()
    proc = _recipe("bc_offline.py", [f"dataset={dataset}", "+method=pointnet_lite",
                                     "optim.epochs=100000", "optim.batch_size=8",
                                     "eval.every_epochs=1", f"run_dir={run}"], cwd)
    deadline = time.monotonic() + 120
    while not (run / "checkpoints" / "last.pt").is_file():  # an epoch is done: training
        assert proc.poll() is None, proc.communicate()[1][-3000:]
        assert time.monotonic() < deadline, "no checkpoint within 120 s"
        time.sleep(0.2)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    lines = [line for line in err.splitlines() if line.strip()]
    assert proc.returncode == 130, err[-3000:]
    assert "Traceback" not in err and lines, err[-3000:]
    assert lines[-1].startswith("[lift3d_rl] interrupted; the last checkpoint is"), lines[-3:]
    assert f"resume={run}" in lines[-1]
    assert list(cwd.iterdir()) == []  # nothing where the command was started
    assert (run / ".hydra" / "config.yaml").is_file() and (run / "bc_offline.log").is_file()


def test_bc_metaworld_puts_hydras_files_into_run_dir(tmp_path):
    """Even a run refused up front leaves nothing in the current directory."""
    cwd, run = tmp_path / "cwd", tmp_path / "elsewhere"
    cwd.mkdir()
    proc = _recipe("bc_metaworld.py", [f"run_dir={run}", "optim.epochs=0"], cwd)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 1 and "optim.epochs=0: must be >= 1" in err, err[-3000:]
    assert list(cwd.iterdir()) == []
    assert (run / ".hydra" / "overrides.yaml").is_file()


TOY_RECIPE = """
import os, signal, sys
from pathlib import Path
from test_training_toys import make_toy_env, tiny_bc_config, toy_data_factory, toy_policy_factory
from torchrl.envs.transforms import Transform
from lift3d_rl.training import train
from lift3d_rl.training.recipe import run_recipe

builds = []

def env_factory(cfg, **kw):  # Ctrl-C while the second evaluation starts
    builds.append(1)
    if len(builds) == 2:
        os.kill(os.getpid(), signal.SIGINT)
    return make_toy_env(cfg, **kw)

def main():
    cfg = tiny_bc_config(Path(sys.argv[1]), **{
        "optim.epochs": 3, "eval.episodes": 2, "eval.num_envs": 1, "eval.videos": 0,
        "eval.persistent_workers": False})
    train(cfg, env_factory=env_factory, policy_factory=toy_policy_factory,
          data_factory=toy_data_factory)

run_recipe(main)
"""


def test_ctrl_c_prints_the_resume_line_and_exits_130_without_a_traceback(tmp_path):
    script = tmp_path / "toy_recipe.py"
    script.write_text(TOY_RECIPE)
    done = subprocess.run([sys.executable, str(script), str(tmp_path)], env=ENV,
                          capture_output=True, text=True, timeout=300)
    lines = [line for line in done.stderr.splitlines() if line.strip()]
    assert done.returncode == 130, done.stderr[-3000:]
    assert "Traceback" not in done.stderr and lines, done.stderr[-3000:]
    assert lines[-1] == (f"[lift3d_rl] interrupted; the last checkpoint is "
                         f"{tmp_path / 'run' / 'checkpoints' / 'last.pt'}; resume with: "
                         f"resume={tmp_path / 'run'} (add checkpoint_every_steps=N for resume "
                         "points inside an epoch)")


class _KillAtStep(Transform):
    """SIGKILLs the worker process that steps it for the ``at``-th time (an OOM kill)."""

    def __init__(self, at: int) -> None:
        super().__init__()
        self.at, self.steps = at, 0

    def _step(self, tensordict, next_tensordict):
        self.steps += 1
        if self.steps == self.at:
            os.kill(os.getpid(), signal.SIGKILL)
        return next_tensordict


def killed_worker_env(cfg, **kw):
    """A toy env; in worker 0 of a ``ParallelEnv`` (seed 40 first) it is killed mid-episode."""
    import multiprocessing

    env = make_toy_env(cfg, **kw)
    if multiprocessing.parent_process() is not None and (kw.get("episode_seeds") or [0])[0] == 40:
        env = env.append_transform(_KillAtStep(3))
    return env


@pytest.mark.slow  # ParallelEnv workers
def test_a_killed_evaluation_worker_is_named_in_one_clear_error():
    """A SIGKILLed worker surfaced as a bare ``EOFError``."""
    from test_training_toys import always_right_policy

    from lift3d_rl.config import EnvConfig
    from lift3d_rl.training.evaluate import EvalWorkerError, evaluate

    cfg = EvalConfig(episodes=4, seed_start=40, num_envs=2, parallel=True)
    with pytest.raises(EvalWorkerError) as err:
        evaluate(always_right_policy(), EnvConfig(num_points=8, max_episode_steps=20), cfg,
                 env_factory=killed_worker_env)
    text = str(err.value)
    assert "\n" not in text and re.search(r"worker 0 \(pid \d+, exit code -9\)", text), text
    assert "task 'button-press' on seeds 40..43" in text and "eval.num_envs" in text, text


PARALLEL_EVAL = """
import sys, time
from test_training_toys import always_right_policy, make_toy_env
from lift3d_rl.config import EnvConfig, EvalConfig
from lift3d_rl.training.evaluate import evaluate
from lift3d_rl.training.recipe import run_recipe

def slow_env(cfg, **kw):
    time.sleep(0.5)  # workers up: the parent's marker below comes after them
    return make_toy_env(cfg, **kw)

def main():
    cfg = EvalConfig(episodes=4, seed_start=40, num_envs=2, parallel=True)
    evaluate(always_right_policy(), EnvConfig(num_points=8, max_episode_steps=20), cfg,
             env_factory=slow_env)
    print("evaluated", flush=True)
    while True:
        evaluate(always_right_policy(), EnvConfig(num_points=8, max_episode_steps=20), cfg,
                 env_factory=slow_env)

if __name__ == "__main__":  # the workers are spawned: they import this file
    run_recipe(main)
"""


@pytest.mark.slow  # ParallelEnv workers in a subprocess
def test_ctrl_c_with_parallel_evaluation_workers_prints_no_worker_tracebacks(tmp_path):
    """Ctrl-C reaches the terminal's whole process group: 190 lines of worker tracebacks."""
    script = tmp_path / "parallel_eval.py"
    script.write_text(PARALLEL_EVAL)
    proc = subprocess.Popen([sys.executable, str(script)], env=ENV, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    assert proc.stdout.readline().strip() == "evaluated", proc.communicate()[1][-3000:]
    time.sleep(1.5)  # inside the next evaluation (its workers starting or stepping)
    os.killpg(proc.pid, signal.SIGINT)  # what Ctrl-C in a terminal does: the whole group
    sent = time.monotonic()
    try:
        _, err = proc.communicate(timeout=60)
    except subprocess.TimeoutExpired:  # a hang: never leave it running
        os.killpg(proc.pid, signal.SIGKILL)
        proc.communicate()
        pytest.fail("the interrupted evaluation did not exit within 60 s")
    took = time.monotonic() - sent
    assert proc.returncode == 130, err[-3000:]
    # workers printed their own KeyboardInterrupt (while importing, or stepping), then
    # ConnectionResetError/BrokenPipeError once the main process was gone: 96-120 lines
    assert "Traceback" not in err and "KeyboardInterrupt" not in err, err[-3000:]
    assert took < 20, f"{took:.1f} s from Ctrl-C to exit: the workers were not stopped"
