"""One policy on several tasks (``env.task=[a,b]``): config checks, data, metrics, resume."""

from __future__ import annotations

import dataclasses
import json

import pytest
import torch
from tensordict import TensorDict
from test_training_toys import (
    make_toy_env,
    tiny_bc_config,
    toy_data_factory,
    toy_policy_factory,
)

from lift3d_rl import keys
from lift3d_rl import metrics as M
from lift3d_rl.checks import ConfigError
from lift3d_rl.config import EnvConfig
from lift3d_rl.envs.task_list import (
    normalize_tasks,
    resolve_tasks,
    settle_task_list,
    task_configs,
    task_label,
    task_problems,
)
from lift3d_rl.reporting import build_tables, load_run, load_runs
from lift3d_rl.runs import RunDir, load_checkpoint
from lift3d_rl.runs.policy import policy_env
from lift3d_rl.training import train
from lift3d_rl.training.logger import read_metrics_csv
from lift3d_rl.training.multitask import concat_task_demos

TASKS = ["reach", "button-press"]
TOYS = dict(env_factory=make_toy_env, policy_factory=toy_policy_factory)
SEEN: list[str] = []


def task_data_factory(env_cfg, data_cfg):
    """The toy demos, recording which task each call was for (one task per call)."""
    assert isinstance(env_cfg.task, str)
    SEEN.append(env_cfg.task)
    train_td, val_td = toy_data_factory(env_cfg, data_cfg)
    for td, n in ((train_td, data_cfg.train_episodes), (val_td, data_cfg.val_episodes)):
        td[keys.EPISODE] = torch.arange(n).repeat_interleave(env_cfg.max_episode_steps)[:, None]
    return train_td, val_td


def multi_cfg(tmp_path, **over):
    return tiny_bc_config(tmp_path, **{"env.task": list(TASKS), "eval.videos": 1, **over})


@pytest.mark.parametrize(("task", "match"), [
    ([], r"env.task=\[\]: name at least one task"),
    (["reach", "reach"], r"\['reach'\] listed more than once"),
    (["reach", "no-such-task"], r"unknown MetaWorld task 'no-such-task'; expected one of \["),
    (["reach", "door"], r"'door' is a task of suite 'adroit'.*one suite"),
    ("reach,assembly", r"'env.task=\[reach,assembly\]'.*-m env.task=reach,assembly"),
    (["reach", 3], r"every entry must be a task name"),
])
def test_bad_task_lists_are_refused_before_any_work(tmp_path, task, match):
    assert task_problems(EnvConfig(task=task))
    cfg = tiny_bc_config(tmp_path, **{"env.task": task})
    with pytest.raises(ConfigError, match=match):
        train(cfg, **TOYS, data_factory=task_data_factory)
    assert not (tmp_path / "run").exists()  # refused before the run dir was claimed


def test_task_list_helpers():
    assert normalize_tasks(EnvConfig(task=["reach"])).task == "reach"  # one task: as before
    cfg = EnvConfig(task=("reach", "assembly"))
    assert normalize_tasks(cfg).task == ["reach", "assembly"]
    assert task_label(cfg) == "reach+assembly"
    resolved = resolve_tasks(normalize_tasks(cfg))
    assert resolved.crop_low is not None and resolved.max_episode_steps is not None
    assert [c.task for c in task_configs(resolved)] == ["reach", "assembly"]
    assert task_problems(EnvConfig(task="reach")) == []


def test_the_task_union_is_read_once_as_a_tuple():
    """``EnvConfig.tasks`` is the one reading of ``task`` (a name or a list)."""
    assert EnvConfig(task="reach").tasks == ("reach",)
    assert EnvConfig(task=["reach", "assembly"]).tasks == ("reach", "assembly")
    from omegaconf import OmegaConf  # what hydra hands over before to_object

    assert EnvConfig(task=OmegaConf.create(["reach", "assembly"])).tasks == ("reach", "assembly")
    assert normalize_tasks(EnvConfig(task=["reach"])).tasks == ("reach",)
    assert "tasks" not in {f.name for f in dataclasses.fields(EnvConfig)}


def test_settle_task_list_is_the_boundary_of_a_written_list():
    name = EnvConfig(task="reach")
    assert settle_task_list(name) == (name, [])  # a name: the env's checks
    one, problems = settle_task_list(EnvConfig(task=["reach"]))
    assert problems == [] and one.task == "reach" and one.max_episode_steps is not None
    both, problems = settle_task_list(EnvConfig(task=["reach", "assembly"]))
    assert problems == [] and both.tasks == ("reach", "assembly") and both.crop_low is not None
    bad = EnvConfig(task=["reach", "reach"])
    assert settle_task_list(bad) == (bad, task_problems(bad))
    _, problems = settle_task_list(EnvConfig(suite="adroit", task=["door", "pen"]))
    assert len(problems) == 1 and "robot states differ in size" in problems[0]


def test_adroit_tasks_with_different_state_sizes_are_refused():
    with pytest.raises(ValueError, match=r"robot states differ in size.*-m env.task=door,pen"):
        resolve_tasks(EnvConfig(suite="adroit", task=["door", "pen"]))


def test_different_action_sizes_are_refused(tmp_path):
    def factory(cfg, **kw):  # the second task's env has a 3-D action
        env = make_toy_env(cfg, **kw)
        if cfg.task == TASKS[1]:
            from torchrl.data import Bounded

            env.base_env.action_spec = Bounded(-1.0, 1.0, (3,))
        return env

    with pytest.raises(ValueError, match=r"action sizes differ .*\(4,\).*\(3,\)"):
        policy_env(EnvConfig(task=list(TASKS), num_points=8, max_episode_steps=20), factory)


def test_concatenation_offsets_episodes_and_names_layout_differences():
    a = TensorDict({keys.EPISODE: torch.tensor([[0], [0], [1]]), "x": torch.zeros(3, 2)}, [3])
    b = TensorDict({keys.EPISODE: torch.tensor([[0], [1], [1]]), "x": torch.ones(3, 2)}, [3])
    td = concat_task_demos([a, b], ["p", "q"])
    assert td[keys.EPISODE].view(-1).tolist() == [0, 0, 1, 2, 3, 3]
    assert a[keys.EPISODE].view(-1).tolist() == [0, 0, 1]  # inputs untouched
    c = TensorDict({keys.EPISODE: torch.tensor([[0]]), "x": torch.ones(1, 5)}, [1])
    with pytest.raises(ValueError, match=r"'p' and 'q' differ in x: p \(\(2,\), torch.float32\)"):
        concat_task_demos([a, c], ["p", "q"])


def test_multitask_run_logs_per_task_and_resumes(tmp_path):
    SEEN.clear()
    part = multi_cfg(tmp_path, **{"optim.max_steps": 8, "optim.epochs": 4})
    first = train(part, **TOYS, data_factory=task_data_factory)
    assert SEEN == TASKS  # each task's demos, through the single-task data path
    run = RunDir(part.run_dir)
    rows = read_metrics_csv(run.metrics)
    per_task = {t: M.task_metric(t, M.EVAL_SUCCESS_RATE) for t in TASKS}
    assert per_task["reach"] == "eval/reach/success_rate"
    for row in rows:
        assert row[M.EVAL_SUCCESS_RATE] == pytest.approx(
            sum(row[k] for k in per_task.values()) / len(TASKS))
        assert all(row[M.task_metric(t, M.EVAL_NUM_EPISODES)] == 4 for t in TASKS)
        assert row[M.EVAL_NUM_EPISODES] == 4 * len(TASKS)
    assert first["task"] == TASKS and set(first["tasks"]) == set(TASKS)
    for t in TASKS:
        res = first["tasks"][t]
        assert res["num_evals"] == len(rows)
        assert res["last_success_rate"] == rows[-1][per_task[t]]
        assert res["best_success_rate"] == max(r[per_task[t]] for r in rows)
        best_row = next(r for r in rows if r[M.EPOCH] == first["best_epoch"])
        assert res["checkpoint_success_rate"] == best_row[per_task[t]]
    assert sorted(p.split("/")[1] for p in first["videos"]) == sorted(TASKS)
    assert all((run.root / p).is_file() for p in first["videos"])
    # 2 tasks x 3 episodes x 20 steps = 120 steps; batch 8: 15 steps per epoch
    assert first["steps"] == 8
    assert load_checkpoint(run.last)["config"]["env"]["task"] == TASKS

    part.optim.max_steps, part.resume = 30, part.run_dir
    second = train(part, **TOYS, data_factory=task_data_factory)
    assert second["steps"] == 30 and second["epochs_completed"] == 2
    assert [r[M.STEP] for r in read_metrics_csv(run.metrics)] == [8, 15, 30]
    summary = json.loads(run.summary.read_text())
    assert summary["tasks"].keys() == set(TASKS)

    # the summarizer: one row per task, with that task's numbers and curve
    single = tiny_bc_config(tmp_path / "single", **{"env.task": "reach", "optim.max_steps": 2,
                                                     "eval.episodes": 1, "eval.videos": 0})
    train(single, **TOYS, data_factory=task_data_factory)
    runs = {(r.method, r.task): r for r in load_runs([tmp_path])}
    assert len(runs) == 3  # the single-task run keeps its own row
    method = next(m for m, _ in runs if "multi-task" in m)
    assert method.endswith("[multi-task reach+button-press]")
    for t in TASKS:
        r = runs[(method, t)]
        assert (r.best, r.last) == (summary["tasks"][t]["best_success_rate"],
                                    summary["tasks"][t]["last_success_rate"])
        assert [y for _, y in r.curve] == [row[per_task[t]] for row in
                                           read_metrics_csv(run.metrics)]
        assert r.finished
    with pytest.raises(ValueError, match="multi-task run"):
        load_run(run.root)
    assert "reach" in build_tables(list(runs.values())).markdown()


def test_resume_with_other_tasks_is_refused(tmp_path):
    from lift3d_rl.weights import CheckpointMismatchError

    cfg = multi_cfg(tmp_path, **{"optim.max_steps": 2, "eval.episodes": 1, "eval.videos": 0})
    train(cfg, **TOYS, data_factory=task_data_factory)
    cfg.env.task, cfg.resume, cfg.optim.max_steps = ["reach", "assembly"], cfg.run_dir, 4
    with pytest.raises(CheckpointMismatchError, match="task"):
        train(cfg, **TOYS, data_factory=task_data_factory)


def _compose(overrides):
    from pathlib import Path

    from hydra import compose, initialize_config_dir

    from lift3d_rl.config import register_configs

    register_configs()
    conf = str(Path(__file__).resolve().parents[1] / "recipes" / "conf")
    with initialize_config_dir(conf, version_base="1.3"):
        return compose("quickstart", overrides=overrides)


def test_command_line_forms_of_a_task_list():
    from hydra.errors import ConfigCompositionException

    from lift3d_rl.training.run import as_bc_config

    cfg = as_bc_config(_compose(["env.task=[reach,assembly]"]))
    assert cfg.env.task == ["reach", "assembly"] and type(cfg.env.task) is list
    assert cfg.env.crop_low is not None and cfg.env.max_episode_steps == 200  # shared defaults
    single = as_bc_config(_compose(["env.task=reach"]))
    assert single.env.task == "reach"  # one task: a string, as before
    assert as_bc_config(_compose(["env.task=[reach]"])).env == single.env
    with pytest.raises(ConfigCompositionException, match="--multirun"):  # hydra's own hint
        _compose(["env.task=reach,assembly"])


MW_TINY = [
    "env.image_size=128", "env.num_points=256", "env.max_episode_steps=40",
    "data.train_episodes=2", "data.val_episodes=1", "data.min_success_steps=0",
    "policy.encoder.num_tokens=16", "policy.encoder.knn=8", "policy.head.hidden=[32]",
    "optim.max_steps=6", "optim.epochs=1", "optim.batch_size=8",
    "eval.episodes=2", "eval.videos=1", "logger.backend=none",
]


@pytest.mark.slow
@pytest.mark.mujoco
def test_metaworld_recipe_with_two_tasks(tmp_path):
    """``bc_metaworld.py 'env.task=[reach,button-press]'``: demos of both collected, one
    policy, per-task evaluation and videos (about 60 s on 2 busy cores)."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "recipes" / "bc_metaworld.py"
    spec = importlib.util.spec_from_file_location("bc_metaworld", path)
    recipe = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(recipe)
    cfg = _compose([*MW_TINY, "env.task=[reach,button-press]", f"data.root={tmp_path}/demos",
                    f"run_dir={tmp_path}/run"])
    summary = recipe.main(cfg)
    assert sorted(p.name for p in (tmp_path / "demos").iterdir()) == [
        "button-press_corner_256pts_128px", "reach_corner_256pts_128px"]
    (row,) = read_metrics_csv(RunDir(tmp_path / "run").metrics)
    for t in TASKS:
        assert row[M.task_metric(t, M.EVAL_NUM_EPISODES)] == 2
        assert row[M.task_metric(t, M.EVAL_EPISODE_LENGTH)] <= 40
    assert row[M.EVAL_NUM_EPISODES] == 4 and summary["steps"] == 6
    assert sorted(summary["tasks"]) == sorted(TASKS)
    assert sorted(summary["videos"]) == ["videos/button-press/seed_100000.mp4",
                                         "videos/reach/seed_100000.mp4"]


def test_validation_counts_every_tasks_steps_and_collection_takes_one_task(tmp_path):
    from lift3d_rl.config import CollectConfig
    from lift3d_rl.data.checks import check_collect_config
    from lift3d_rl.training.checks import check_bc_config

    cfg = multi_cfg(tmp_path, **{"optim.batch_size": 121})  # 3 episodes x (20 + 20) steps
    with pytest.raises(ConfigError, match=r"env.max_episode_steps=\(20 \+ 20\) = 120 steps"):
        check_bc_config(cfg)
    cfg.optim.batch_size = 120
    check_bc_config(cfg)
    with pytest.raises(ConfigError, match=r"collection takes one task; for several use tasks="):
        check_collect_config(CollectConfig(env=EnvConfig(task=list(TASKS))))


def _ddp_worker(rank: int, world: int, port: int, tmp: str) -> None:
    import os
    from pathlib import Path

    os.environ.update(RANK=str(rank), WORLD_SIZE=str(world), LOCAL_RANK=str(rank),
                      MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port))
    torch.set_num_threads(1)
    from lift3d_rl.training import distributed

    cfg = multi_cfg(Path(tmp), **{"eval.episodes": 5, "eval.videos": 0})
    summary = train(cfg, **TOYS, data_factory=task_data_factory)
    torch.save({"summary": summary}, os.path.join(tmp, f"rank{rank}.pt"))
    distributed.shutdown()


@pytest.mark.slow
def test_multitask_under_ddp_gathers_every_tasks_episodes(tmp_path):
    import socket

    import torch.multiprocessing as mp

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    mp.spawn(_ddp_worker, args=(2, port, str(tmp_path)), nprocs=2, join=True)
    r0, r1 = (torch.load(tmp_path / f"rank{r}.pt", weights_only=False) for r in (0, 1))
    assert r0["summary"] == r1["summary"] and r0["summary"]["world_size"] == 2
    for row in read_metrics_csv(RunDir(tmp_path / "run").metrics):
        assert all(row[M.task_metric(t, M.EVAL_NUM_EPISODES)] == 5 for t in TASKS)


def test_multitask_checkpoint_evaluates_per_task_with_videos(tmp_path, capsys):
    from pathlib import Path

    from lift3d_rl.config import EvalRunConfig
    from lift3d_rl.training.evaluate_checkpoint import evaluate_checkpoint

    cfg = multi_cfg(tmp_path, **{"optim.max_steps": 4, "optim.epochs": 1})
    train(cfg, **TOYS, data_factory=task_data_factory)
    ev = EvalRunConfig(checkpoint=str(cfg.run_dir), output=str(tmp_path / "e.json"))
    ev.eval.episodes, ev.eval.videos = 2, 1
    result = evaluate_checkpoint(ev, **TOYS)
    assert "trained on metaworld/reach+button-press" in capsys.readouterr().out
    assert result["trained_on"]["task"] == TASKS == result["evaluated_on"]["task"]
    assert sorted(Path(v).parent.name for v in result["videos"]) == sorted(TASKS)
    assert all(Path(v).is_file() for v in result["videos"])
    per_task = {t: M.task_metric(t, M.EVAL_NUM_EPISODES) for t in TASKS}
    assert all(result[k] == 2 for k in per_task.values()), result.keys()
