"""Task conditioning (``policy.conditioning``): the instruction as data, and what it does."""

from __future__ import annotations

import dataclasses
import functools
import json
import warnings

import pytest
import torch
from tensordict import TensorDict
from test_training_toys import make_toy_env, tiny_bc_config, toy_data_factory
from torchrl.envs import SerialEnv

from lift3d_rl import keys
from lift3d_rl.config import EncoderConfig, EnvConfig, HeadConfig, PolicyConfig
from lift3d_rl.envs.instructions import task_instruction
from lift3d_rl.envs.transforms import LanguageInstruction
from lift3d_rl.models import make_policy
from lift3d_rl.models.conditioning import (
    Conditioner,
    TaskIdEmbedding,
    TextEmbedding,
    UnknownInstructionError,
    instruction_list,
    text_embeddings,
)

TASKS = ["plate-slide", "plate-slide-back"]
TEXTS = [task_instruction("metaworld", t) for t in TASKS]


@pytest.fixture(scope="module")
def clip_dir(tmp_path_factory):
    """The random tiny CLIP of the stage-1 tests (no hub here)."""
    from test_mae_model import _tiny_clip

    return str(_tiny_clip(tmp_path_factory.mktemp("clip") / "tiny-clip"))


def tiny_policy(conditioning="task_id", at="film", text_model=None, tasks=TASKS,
                encoder="lift3d"):
    enc = (EncoderConfig(name="lift3d", backbone="tiny", pretrained=False, num_tokens=8, knn=8,
                         update="full") if encoder == "lift3d"
           else EncoderConfig(name=encoder))
    cfg = PolicyConfig(encoder=enc, head=HeadConfig(name="mlp", hidden=[32]),
                       conditioning=conditioning, condition_at=at,
                       text_model=text_model or PolicyConfig.text_model)
    env = EnvConfig(task=tasks[0], num_points=64, crop_low=[-1.0, -1.0, -1.0],
                    crop_high=[1.0, 1.0, 1.0])
    return make_policy(cfg, env, action_dim=4, state_dim=4, tasks=tasks)


def obs(instruction, batch=3, seed=0):
    g = torch.Generator().manual_seed(seed)
    td = TensorDict({keys.POINT_CLOUD: torch.rand(batch, 64, 3, generator=g) - 0.5,
                     keys.ROBOT_STATE: torch.rand(batch, 4, generator=g)}, [batch])
    td.set_non_tensor(keys.LANGUAGE_INSTRUCTION, instruction)
    return td


def _act(policy, td):
    with torch.no_grad():
        return policy.eval()(td.clone())[keys.ACTION]


@pytest.mark.parametrize("conditioning", ["task_id", "text"])
@pytest.mark.parametrize("at", ["film", "concat", "token"])
def test_changing_only_the_instruction_changes_the_action(conditioning, at, clip_dir):
    policy = tiny_policy(conditioning, at, text_model=clip_dir)
    assert keys.LANGUAGE_INSTRUCTION in policy.in_keys
    cond = next(m for m in policy.modules() if isinstance(m, Conditioner))
    torch.nn.init.normal_(cond.proj.weight)  # film starts as the identity: a trained stand-in
    a, b = _act(policy, obs(TEXTS[0])), _act(policy, obs(TEXTS[1]))
    assert (a - b).abs().min() > 1e-6  # every sample's action moved
    torch.testing.assert_close(_act(policy, obs(TEXTS[0])), a)  # and nothing else did
    # a batch of mixed instructions (a NonTensorStack, not a palindrome) acts as each
    # sample alone
    mixed = torch.stack([obs(TEXTS[0])[0], obs(TEXTS[1])[1], obs(TEXTS[1])[2]])
    expected = torch.stack([a[0], b[1], b[2]])
    torch.testing.assert_close(_act(policy, mixed), expected, atol=1e-5, rtol=1e-5)
    one = obs(TEXTS[1])[1]  # a single env step, batch_size []
    torch.testing.assert_close(_act(policy, one), b[1], atol=1e-5, rtol=1e-5)


def test_film_starts_as_the_unconditioned_policy_and_paper_presets_are_unconditioned():
    torch.manual_seed(0)
    film = tiny_policy("task_id", "film")
    torch.manual_seed(0)
    plain = tiny_policy("none")
    assert keys.LANGUAGE_INSTRUCTION not in plain.in_keys
    plain.encoder.load_state_dict(film.encoder.state_dict())
    plain.head.load_state_dict(film.head.state_dict())
    torch.testing.assert_close(_act(film, obs(TEXTS[0])), _act(plain, obs(TEXTS[0])))
    assert PolicyConfig().conditioning == "none"


def test_cached_text_embedding_equals_a_fresh_one(clip_dir):
    from lift3d_rl.models.conditioning import _text_tower
    from lift3d_rl.models.mae.clip import ClipAttention

    fresh = ClipAttention.from_pretrained(clip_dir).text_embeddings(TEXTS)  # one batch
    first = text_embeddings(clip_dir, TEXTS)
    loads = _text_tower.cache_info().misses
    again = text_embeddings(clip_dir, list(reversed(TEXTS)))
    assert _text_tower.cache_info().misses == loads  # the tower is not loaded again
    torch.testing.assert_close(first, fresh, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(again, first.flip(0))
    table = TextEmbedding(TEXTS, clip_dir)
    torch.testing.assert_close(table.table, fresh, atol=1e-5, rtol=1e-5)
    assert torch.allclose(table.table.norm(dim=-1), torch.ones(2))
    # the policy's copy is in its state dict (checkpoints carry it)
    policy = tiny_policy("text", text_model=clip_dir)
    (name,) = [k for k in policy.state_dict() if k.endswith("encoder.table")]
    torch.testing.assert_close(policy.state_dict()[name], fresh, atol=1e-5, rtol=1e-5)


def test_unknown_instruction_is_an_error_for_task_id_and_works_for_text(clip_dir):
    emb = TaskIdEmbedding(TEXTS, 8, TASKS)
    with pytest.raises(UnknownInstructionError,
                       match=r"training tasks only: plate-slide \('slide the black plate.*"
                             r"'press the red button'.*policy.conditioning=text"):
        emb(["press the red button"])
    text = TextEmbedding(TEXTS, clip_dir)
    new = text(["press the red button", TEXTS[0]])
    torch.testing.assert_close(new[0], text_embeddings(clip_dir, ["press the red button"])[0])
    torch.testing.assert_close(new[1], text.table[0])
    with pytest.raises(ValueError, match="two tasks share an instruction"):
        TaskIdEmbedding([TEXTS[0], TEXTS[0]], 8)


def test_missing_instruction_and_bad_options_are_named():
    policy = tiny_policy("task_id", "concat")
    td = obs(TEXTS[0]).exclude(keys.LANGUAGE_INSTRUCTION)
    with pytest.raises(KeyError, match="policy.conditioning=task_id.*load_split puts it"):
        policy(td)
    with pytest.raises(ValueError, match="condition_at=token appends a token.*pointnet"):
        tiny_policy("task_id", "token", encoder="pointnet")
    with pytest.raises(ValueError, match=r"policy.conditioning='words': expected one of"):
        tiny_policy("words")


def test_toy_env_with_the_instruction_transform_in_a_serial_env():
    def make(text="reach the goal"):
        env = make_toy_env(EnvConfig(num_points=8, max_episode_steps=5))
        return env.append_transform(LanguageInstruction(text))

    env = make()
    td = env.rollout(3)
    assert list(td[keys.LANGUAGE_INSTRUCTION]) == ["reach the goal"] * 3
    assert list(td["next", keys.LANGUAGE_INSTRUCTION]) == ["reach the goal"] * 3
    assert env.observation_spec[keys.LANGUAGE_INSTRUCTION].shape == torch.Size([])
    # one instruction per worker, in worker order, as a stack of strings
    serial = SerialEnv(2, [make, functools.partial(make, "push the block")])
    try:
        out = serial.reset()
        got = out.get(keys.LANGUAGE_INSTRUCTION)
        assert got.batch_size == torch.Size([2])
        assert got.tolist() == ["reach the goal", "push the block"]
        assert instruction_list(got, 2) == ["reach the goal", "push the block"]
        rollout = serial.rollout(3)
        assert rollout.get(keys.LANGUAGE_INSTRUCTION).tolist() == [
            ["reach the goal"] * 3, ["push the block"] * 3]
    finally:
        serial.close()
    with pytest.raises(ValueError, match="non-empty string"):
        LanguageInstruction("")


@pytest.mark.mujoco
def test_metaworld_env_emits_the_task_description(tiny_env_cfg):
    from lift3d_rl.envs import make_env

    env = make_env(dataclasses.replace(tiny_env_cfg, task="plate-slide"), seed=0)
    try:
        text = "slide the black plate into the cabinet"
        assert task_instruction("metaworld", "plate-slide") == text
        assert env.reset()[keys.LANGUAGE_INSTRUCTION] == text
        td = env.rollout(2)
        assert list(td[keys.LANGUAGE_INSTRUCTION]) == list(td["next", keys.LANGUAGE_INSTRUCTION])
        assert list(td[keys.LANGUAGE_INSTRUCTION]) == [text] * 2
    finally:
        env.close()


# --- datasets ----------------------------------------------------------------------------
def test_datasets_round_trip_the_instruction_and_old_ones_still_load(tmp_path):
    from test_data_collect import configs, goal_expert
    from test_data_collect import make_toy_env as collect_toy_env

    from lift3d_rl.data import collect_demos, dataset_dir, load_split, read_metadata

    env_cfg, data_cfg = configs(tmp_path)
    env_cfg = dataclasses.replace(env_cfg, task="plate-slide")
    env = collect_toy_env().append_transform(LanguageInstruction(TEXTS[0]))
    path = collect_demos(env_cfg, data_cfg, env=env, expert=goal_expert(), progress=False)
    meta = read_metadata(path)
    assert meta["language_instruction"] == TEXTS[0]
    assert "language_instruction" not in meta["keys"]  # once per dataset, not per step
    train = load_split(env_cfg, data_cfg, "train")
    assert train[keys.LANGUAGE_INSTRUCTION] == TEXTS[0]
    assert train[:5][keys.LANGUAGE_INSTRUCTION] == TEXTS[0]
    # a dataset written before the field existed: the task's description
    del meta["language_instruction"]
    (dataset_dir(env_cfg, data_cfg) / "metadata.json").write_text(json.dumps(meta))
    old = load_split(env_cfg, data_cfg, "val")
    assert old[keys.LANGUAGE_INSTRUCTION] == TEXTS[0]
    assert old.batch_size[0] == meta["splits"]["val"]["steps"]


def test_task_concatenation_tags_steps_and_keeps_each_instruction():
    from lift3d_rl.training.multitask import concat_task_demos

    parts = []
    for n, text in ((3, TEXTS[0]), (2, TEXTS[1])):
        td = TensorDict({keys.ACTION: torch.zeros(n, 4)}, [n])
        td.set_non_tensor(keys.LANGUAGE_INSTRUCTION, text)
        parts.append(td)
    both = concat_task_demos(parts, TASKS)
    assert both[keys.TASK_INDEX].reshape(-1).tolist() == [0, 0, 0, 1, 1]
    assert both[keys.LANGUAGE_INSTRUCTION] == [TEXTS[0]] * 3 + [TEXTS[1]] * 2
    assert both[torch.tensor([4, 0])][keys.LANGUAGE_INSTRUCTION] == [TEXTS[1], TEXTS[0]]


# --- balanced sampling ---------------------------------------------------------------------
def test_balanced_sampler_draws_every_task_equally_and_replays_under_its_seed():
    from lift3d_rl.training.distributed import DistInfo
    from lift3d_rl.training.task_balance import TaskBalancedSampler

    tasks = torch.tensor([0] * 30 + [1] * 10)
    s = TaskBalancedSampler(tasks, 8, seed=3)
    perm = s.permutation(0)
    assert len(perm) == 60 and s.steps_per_epoch == 8  # 7 full batches + one of 4
    assert torch.bincount(tasks[perm]).tolist() == [30, 30]
    assert sorted(perm[tasks[perm] == 0].tolist()) == list(range(30))  # each once
    assert torch.bincount(perm[tasks[perm] == 1] - 30).tolist() == [3] * 10  # each thrice
    assert torch.equal(perm, TaskBalancedSampler(tasks, 8, seed=3).permutation(0))
    assert not torch.equal(perm, s.permutation(1))
    r0, r1 = (TaskBalancedSampler(tasks, 8, 3, DistInfo(rank=r, world_size=2)).permutation(0)
              for r in (0, 1))
    assert torch.equal(torch.sort(torch.cat([r0, r1])).values, torch.sort(perm).values)


# --- a conditioned multi-task run, its checkpoint, old checkpoints -------------------------
def instructed_toy_env(cfg, **kw):
    env = make_toy_env(cfg, **kw)
    return env.append_transform(LanguageInstruction(task_instruction(cfg.suite, cfg.task)))


def instructed_data(env_cfg, data_cfg):
    out = []
    for td, n in zip(toy_data_factory(env_cfg, data_cfg),
                     (data_cfg.train_episodes, data_cfg.val_episodes), strict=True):
        td[keys.EPISODE] = torch.arange(n).repeat_interleave(env_cfg.max_episode_steps)[:, None]
        td.set_non_tensor(keys.LANGUAGE_INSTRUCTION, task_instruction(env_cfg.suite,
                                                                      env_cfg.task))
        out.append(td)
    return tuple(out)


def _run(tmp_path, conditioning, clip_dir, **over):
    from lift3d_rl.training import train

    cfg = tiny_bc_config(tmp_path, **{
        "env.task": list(TASKS), "eval.videos": 0, "eval.episodes": 2, "optim.max_steps": 4,
        "optim.epochs": 1, "policy.encoder.name": "pointnet", "policy.conditioning":
        conditioning, "policy.condition_at": "concat",
        "policy.text_model": clip_dir or PolicyConfig.text_model,
        "data.balance_tasks": True, **over})
    summary = train(cfg, env_factory=instructed_toy_env, data_factory=instructed_data)
    return cfg, summary


@pytest.mark.parametrize("conditioning", ["task_id", "text"])
def test_conditioned_checkpoint_evaluates_per_task_and_on_a_new_task(tmp_path, conditioning,
                                                                     clip_dir):
    from lift3d_rl import metrics as M
    from lift3d_rl.checks import ConfigError
    from lift3d_rl.config import EvalRunConfig
    from lift3d_rl.runs import RunDir
    from lift3d_rl.training.evaluate_checkpoint import evaluate_checkpoint
    from lift3d_rl.training.logger import read_metrics_csv

    cfg, _ = _run(tmp_path, conditioning, clip_dir)
    (row,) = read_metrics_csv(RunDir(cfg.run_dir).metrics)
    for t in TASKS:  # the per-task validation loss
        assert row[M.task_metric(t, M.VAL_LOSS)] > 0
    ev = EvalRunConfig(checkpoint=str(cfg.run_dir), output=str(tmp_path / "e.json"))
    ev.eval.episodes, ev.eval.videos = 2, 0
    result = evaluate_checkpoint(ev, env_factory=instructed_toy_env)
    assert all(result[M.task_metric(t, M.EVAL_NUM_EPISODES)] == 2 for t in TASKS)
    ev.env.task = "button-press"  # not a training task
    ev.output = str(tmp_path / "new.json")
    if conditioning == "task_id":
        with pytest.raises(ConfigError, match=r"env.task=button-press: .*training tasks only: "
                                              r"plate-slide.*got \['press the red button"):
            evaluate_checkpoint(ev, env_factory=instructed_toy_env)
    else:
        result = evaluate_checkpoint(ev, env_factory=instructed_toy_env)
        assert result[M.EVAL_NUM_EPISODES] == 2


def test_old_checkpoints_without_the_fields_still_load(tmp_path):
    from lift3d_rl.runs import load_checkpoint
    from lift3d_rl.runs.checkpoint import load_model_state
    from lift3d_rl.runs.config import bc_config_from_dict
    from lift3d_rl.runs.policy import make_policy_default

    cfg, _ = _run(tmp_path, "none", None, **{"data.balance_tasks": False})
    payload = load_checkpoint(f"{cfg.run_dir}/checkpoints/best.pt")
    old = json.loads(json.dumps(payload["config"]))
    for f in ("conditioning", "condition_at", "condition_dim", "text_model"):
        old["policy"].pop(f)
    old["data"].pop("balance_tasks")
    rebuilt = bc_config_from_dict(old)
    assert rebuilt.policy.conditioning == "none" and not rebuilt.data.balance_tasks
    policy = make_policy_default(rebuilt, env_factory=instructed_toy_env)
    load_model_state(policy, payload["model"])  # the unconditioned layout is unchanged
    assert keys.LANGUAGE_INSTRUCTION not in policy.in_keys


def test_empty_instruction_warns_and_an_overlong_one_names_clips_token_limit(clip_dir):
    policy = tiny_policy("text", "film", text_model=clip_dir)
    with pytest.warns(UserWarning, match=r"empty language instruction.*policy.conditioning=text"):
        empty = _act(policy, obs(""))
    assert torch.isfinite(empty).all()
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a real instruction acts without a warning
        _act(policy, obs(TEXTS[0]))
    long = "slide the black plate " * 500  # 2,000 words
    with pytest.raises(ValueError, match=r"reads at most 77 tokens.*CLIP's limit is 77"):
        _act(policy, obs(long))
    with pytest.raises(ValueError, match="2000 words"):
        text_embeddings(clip_dir, [long])
    edge = "a " * 75  # 75 tokens + start + end: exactly the context
    assert text_embeddings(clip_dir, [edge]).shape[0] == 1
    with pytest.raises(ValueError, match="is 78 tokens"):
        text_embeddings(clip_dir, [edge + "a"])
