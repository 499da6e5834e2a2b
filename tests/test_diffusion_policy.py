"""DP3 as a method: U-Net and encoder layouts, normalisers, EMA, sampling, chunk execution,
observation histories at episode boundaries (online == offline), and training through the
BC loop on the toy env.

Parameter counts are the source's (DP3's ``ConditionalUnet1D`` and ``DP3Encoder`` with
``config/dp3.yaml``), counted by instantiating the source code.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs import SerialEnv

from lift3d_rl import keys
from lift3d_rl.config import EnvConfig, PolicyConfig
from lift3d_rl.data.sequences import episode_windows, sequence_samples
from lift3d_rl.envs.transforms import ObservationHistory
from lift3d_rl.models import make_policy
from lift3d_rl.models.diffusion import EMA, LimitsNormalizer
from lift3d_rl.models.unet1d import ConditionalUnet1D
from lift3d_rl.threads import torch_threads

ROOT = Path(__file__).resolve().parents[1]
N = 16  # points per cloud


def _toys():
    spec = importlib.util.spec_from_file_location("toys", ROOT / "tests" / "test_training_toys.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


toys = _toys()


@pytest.fixture(autouse=True)
def _one_thread():
    """One intra-op thread: small convolutions stall badly on shared cores with more."""
    with torch_threads(1):
        yield


def tiny(**over) -> PolicyConfig:
    cfg = PolicyConfig(name="diffusion")
    cfg.encoder.name = "dp3_encoder"
    d = cfg.diffusion
    d.down_dims, d.step_embed_dim, d.kernel_size, d.groups = [16, 32], 16, 3, 4
    d.horizon, d.action_steps = 8, 4
    for k, v in over.items():
        setattr(d, k, v)
    return cfg


def build(**over):
    torch.manual_seed(0)
    return make_policy(tiny(**over), EnvConfig(num_points=N), action_dim=4, state_dim=4)


def windows_batch(b: int = 6, horizon: int = 8, seed: int = 0) -> TensorDict:
    g = torch.Generator().manual_seed(seed)
    return TensorDict({
        keys.HISTORY_POINT_CLOUD: torch.rand(b, 2, N, 3, generator=g) * 0.4,
        keys.HISTORY_ROBOT_STATE: torch.rand(b, 2, 4, generator=g),
        keys.ACTION_HORIZON: torch.rand(b, horizon, 4, generator=g) * 2 - 1,
    }, [b])


def _count(m: torch.nn.Module) -> int:
    return sum(p.numel() for p in m.parameters())


# --- layouts ----------------------------------------------------------------------------


def test_unet_matches_the_dp3_source_layout():
    with torch.device("meta"):  # 255 M parameters: count without allocating them
        unet = ConditionalUnet1D(4, 2 * 128, (512, 1024, 2048), 128, 5, 8)
    assert _count(unet) == 255_074_436
    blocks = {"step_encoder": 131_712, "down": 107_815_936, "mid": 87_064_576,
              "up": 58_747_904, "out": 1_314_308}
    assert {k: _count(getattr(unet, k)) for k in blocks} == blocks
    small = ConditionalUnet1D(4, 16, (16, 32), 16, 3, 4)
    assert _count(small) == 51_236


def test_dp3_policy_matches_the_source_parameter_count():
    with torch.device("meta"):
        policy = make_policy(PolicyConfig(name="diffusion", encoder=_dp3_encoder_cfg()),
                             EnvConfig(), action_dim=4, state_dim=4)
    nets = policy.diffusion.nets
    assert _count(nets["encoder"]) + _count(nets["state_mlp"]) == 63_552  # DP3Encoder, 4-d state
    assert _count(policy) == 63_552 + 255_074_436  # the EMA copy holds buffers, not parameters
    assert [m.out_features for m in nets["state_mlp"] if hasattr(m, "out_features")] == [64, 64]


def _dp3_encoder_cfg():
    from lift3d_rl.config import EncoderConfig

    return EncoderConfig(name="dp3_encoder")


def test_unet_shapes_gradients_and_bad_horizon():
    unet = ConditionalUnet1D(4, 10, (16, 32, 64), 16, 3, 4)
    x = torch.randn(3, 8, 4, requires_grad=True)
    out = unet(x, torch.tensor([0, 5, 99]), torch.randn(3, 10))
    assert out.shape == (3, 8, 4)
    out.square().mean().backward()
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in unet.parameters())
    with pytest.raises(ValueError, match="divisible by 4"):
        unet(torch.randn(2, 6, 4), 1, torch.randn(2, 10))


# --- normalisation and EMA -----------------------------------------------------------------


def test_limits_normalizer_maps_the_data_range_to_unit_box():
    data = torch.tensor([[0.0, 5.0, 2.0], [4.0, 7.0, 2.0], [2.0, 6.0, 2.0]])
    norm = LimitsNormalizer(3).fit(data)
    out = norm.normalize(data)
    torch.testing.assert_close(out[:, :2], torch.tensor([[-1.0, -1], [1, 1], [0, 0]]))
    torch.testing.assert_close(out[:, 2], torch.zeros(3))  # a constant dimension maps to 0
    torch.testing.assert_close(norm.unnormalize(out), data)
    with pytest.raises(ValueError, match=r"\(\.\.\., 3\)"):
        norm.fit(torch.zeros(2, 4))


def test_ema_schedule_and_what_evaluation_runs():
    policy = build()
    diffusion = policy.diffusion
    ema = diffusion.ema
    assert isinstance(ema, EMA) and not list(ema.parameters())
    assert ema.decay() == 0.0
    diffusion.after_optimizer_step()  # the first two updates copy (DP3's EMAModel)
    assert ema.decay() == 0.0
    for _ in range(9):
        diffusion.after_optimizer_step()
    assert ema.decay() == pytest.approx(1 - 10 ** -0.75)
    unet = diffusion.nets["unet"]
    torch.testing.assert_close(dict(ema.averaged.named_buffers())["unet.out.1.weight"],
                               unet.out[1].weight.detach())
    batch = windows_batch()
    pts, state = batch[keys.HISTORY_POINT_CLOUD], batch[keys.HISTORY_ROBOT_STATE]
    policy.eval()
    torch.manual_seed(1)
    before = diffusion(pts, state)
    with torch.no_grad():
        unet.out[1].bias.add_(1.0)  # an online update the average has not seen
    torch.manual_seed(1)
    torch.testing.assert_close(diffusion(pts, state), before)  # eval runs the EMA weights
    policy.train()
    torch.manual_seed(1)
    assert not torch.allclose(diffusion(pts, state), before)


# --- sampling ---------------------------------------------------------------------------


def test_sampling_is_deterministic_under_a_seed():
    policy = build().eval()
    batch = windows_batch(b=3)
    pts, state = batch[keys.HISTORY_POINT_CLOUD], batch[keys.HISTORY_ROBOT_STATE]
    torch.manual_seed(7)
    a = policy.diffusion(pts, state)
    torch.manual_seed(7)
    b = policy.diffusion(pts, state)
    torch.manual_seed(8)
    c = policy.diffusion(pts, state)
    assert a.shape == (3, 4, 4)  # (B, action_steps, A)
    torch.testing.assert_close(a, b)
    assert not torch.allclose(a, c)
    policy.diffusion.generator = torch.Generator().manual_seed(7)
    d = policy.diffusion(pts, state)
    policy.diffusion.generator = torch.Generator().manual_seed(7)
    torch.testing.assert_close(policy.diffusion(pts, state), d)


def test_executed_actions_are_the_predicted_sequence_from_the_current_step():
    policy = build(obs_steps=2, horizon=8, action_steps=4).eval()
    seq = torch.arange(8.0).view(1, 8, 1).expand(2, 8, 4)
    policy.diffusion.sample = lambda points, state: seq[: points.shape[0]]
    batch = windows_batch(b=2)
    chunk = policy.diffusion(batch[keys.HISTORY_POINT_CLOUD], batch[keys.HISTORY_ROBOT_STATE])
    torch.testing.assert_close(chunk[..., 0], torch.tensor([[1.0, 2, 3, 4]] * 2))  # t_o - 1 on


def _history_env(seeds, max_steps=9, policy=None):
    from lift3d_rl.training.evaluate import with_policy_transforms

    env = toys.make_toy_env(EnvConfig(num_points=N, max_episode_steps=max_steps),
                            episode_seeds=seeds)
    return with_policy_transforms(env, policy)


class _CountingSampler:
    """Stands in for the denoiser: chunk k of a run is ``k * 10 + [0, 1, ...]`` in dim 0."""

    def __init__(self, horizon: int) -> None:
        self.calls, self.horizon, self.histories = 0, horizon, []

    def __call__(self, points, state):
        self.histories.append(state[:, :, 0].clone())
        seq = torch.zeros(points.shape[0], self.horizon, 4)
        seq[..., 0] = self.calls * 10 + torch.arange(self.horizon) - 1.0  # step t_o - 1 = 0
        self.calls += 1
        return seq / 100  # small actions keep the toy env far from success


@pytest.mark.parametrize("batched", [False, True])
def test_action_chunks_execute_in_order_and_restart_at_episode_boundaries(batched):
    from torchrl.envs import ExplorationType, set_exploration_type

    policy = build(horizon=8, action_steps=4).eval()
    sampler = _CountingSampler(8)
    policy.diffusion.sample = sampler
    if batched:
        env = SerialEnv(2, [lambda: _history_env([1, 2], policy=policy),
                            lambda: _history_env([3, 4], policy=policy)])
    else:
        env = _history_env([1, 2], policy=policy)
    with set_exploration_type(ExplorationType.DETERMINISTIC), torch.no_grad():
        td = env.rollout(18, policy, break_when_any_done=False)  # two 9-step episodes
    first = td[0] if batched else td
    executed = (first[keys.ACTION][:, 0] * 100).round().tolist()
    # chunks of 4 from calls 0, 1, 2 (step 8 starts chunk 2), then a reset restarts a chunk
    assert executed == [0, 1, 2, 3, 10, 11, 12, 13, 20, 30, 31, 32, 33, 40, 41, 42, 43, 50]
    assert first[keys.IS_INIT][:, 0].tolist() == [True] + [False] * 8 + [True] + [False] * 8


def test_chunks_restart_per_env_when_batched_episodes_end_at_different_steps():
    from torchrl.envs import ExplorationType, set_exploration_type

    policy = build(horizon=8, action_steps=4).eval()
    seq = (torch.arange(8.0) - 1).view(1, 8, 1).expand(-1, 8, 4) / 100  # position in chunk

    def sample(points, state):
        return seq.expand(points.shape[0], 8, 4)

    policy.diffusion.sample = sample

    def env_of(steps):
        env = toys.make_toy_env(EnvConfig(num_points=N, max_episode_steps=steps))
        from lift3d_rl.training.evaluate import with_policy_transforms

        return with_policy_transforms(env, policy)

    env = SerialEnv(2, [lambda: env_of(5), lambda: env_of(7)])
    with set_exploration_type(ExplorationType.DETERMINISTIC), torch.no_grad():
        td = env.rollout(14, policy, break_when_any_done=False)
    executed = (td[keys.ACTION][..., 0] * 100).round().int().tolist()
    assert executed[0] == [0, 1, 2, 3, 0, 0, 1, 2, 3, 0, 0, 1, 2, 3]  # 5-step episodes
    assert executed[1] == [0, 1, 2, 3, 0, 1, 2, 0, 1, 2, 3, 0, 1, 2]  # 7-step episodes


def test_observation_history_at_episode_boundaries_matches_the_training_windows():
    env = toys.make_toy_env(EnvConfig(num_points=N, max_episode_steps=6), episode_seeds=[3, 4])
    env.append_transform(ObservationHistory(3))
    policy = toys.always_right_policy()
    td = env.rollout(12, policy, break_when_any_done=False)  # two 6-step episodes
    state = td[keys.ROBOT_STATE][:, 0]
    hist = td[keys.HISTORY_ROBOT_STATE][..., 0]
    assert hist.shape == (12, 3)
    torch.testing.assert_close(hist[0], state[0].expand(3))  # first step repeats itself
    torch.testing.assert_close(hist[6], state[6].expand(3))  # no carry-over after the reset
    torch.testing.assert_close(hist[7], torch.stack([state[6], state[6], state[7]]))
    assert td[keys.HISTORY_POINT_CLOUD].shape == (12, 3, N, 3)
    steps = td.select(keys.POINT_CLOUD, keys.ROBOT_STATE, keys.ACTION).clone()
    steps[keys.EPISODE] = torch.tensor([0] * 6 + [1] * 6).unsqueeze(-1)
    offline = sequence_samples(steps, [keys.ROBOT_STATE, keys.POINT_CLOUD],
                               [keys.HISTORY_ROBOT_STATE, keys.HISTORY_POINT_CLOUD],
                               obs_steps=3, horizon=4, action_steps=2)
    current = torch.tensor([0, 1, 2, 3, 4, 6, 7, 8, 9, 10])  # L - action_steps + 1 per episode
    torch.testing.assert_close(offline[keys.HISTORY_ROBOT_STATE][..., 0], hist[current])
    torch.testing.assert_close(offline[keys.HISTORY_POINT_CLOUD],
                               td[keys.HISTORY_POINT_CLOUD][current])
    actions = offline[keys.ACTION_HORIZON][..., 0]
    torch.testing.assert_close(actions[4], td[keys.ACTION][[2, 3, 4, 5], 0])  # runs to the end
    torch.testing.assert_close(actions[5], td[keys.ACTION][[6, 6, 6, 7], 0])  # starts padded


def test_windows_per_episode_and_errors():
    ep = torch.tensor([0] * 200 + [1] * 200)
    w = episode_windows(ep, obs_steps=2, horizon=16, action_steps=8)
    assert w.current.numel() == 2 * 193  # DP3's SequenceSampler gives 193 per 200-step episode
    assert w.history.shape == (386, 2) and w.actions.shape == (386, 16)
    assert (ep[w.actions] == ep[w.current, None]).all()  # never across an episode
    with pytest.raises(ValueError, match="contiguous"):
        episode_windows(torch.tensor([0, 1, 0]), 2, 16, 8)
    with pytest.raises(ValueError, match="horizon"):
        episode_windows(ep, 2, 8, 8)
    with pytest.raises(KeyError, match="recollect"):
        sequence_samples(TensorDict({keys.ACTION: torch.zeros(4, 4)}, [4]), [keys.POINT_CLOUD],
                         [keys.HISTORY_POINT_CLOUD], 2, 16, 8)


def test_bad_settings_are_clear_errors():
    with pytest.raises(ValueError, match="policy.name"):
        make_policy(PolicyConfig(name="transformer"), EnvConfig(), action_dim=4, state_dim=4)
    with pytest.raises(ValueError, match="policy.diffusion.scheduler"):
        build(scheduler="euler")
    with pytest.raises(ValueError, match="horizon=8 cannot cover"):
        build(action_steps=8)
    with pytest.raises(ValueError, match=r"\(B, 2, N, 3\)"):
        build().diffusion.loss(torch.zeros(2, N, 3), None, torch.zeros(2, 8, 4))


def test_the_config_validation_names_bad_diffusion_and_optimiser_options():
    from lift3d_rl.checks import ConfigError
    from lift3d_rl.config import BCConfig
    from lift3d_rl.training.checks import check_bc_config

    cfg = BCConfig()
    cfg.policy.name, cfg.policy.encoder.name = "diffusion", "dp3_encoder"
    d = cfg.policy.diffusion
    d.scheduler, d.horizon, d.kernel_size = "euler", 14, 4
    cfg.optim.optimizer, cfg.optim.warmup_steps = "sgd", -1
    with pytest.raises(ConfigError) as err:
        check_bc_config(cfg)
    msg = str(err.value)
    for option in ("policy.diffusion.scheduler='euler'", "optim.optimizer='sgd'",
                   "optim.warmup_steps=-1"):
        assert option in msg, msg
    d.scheduler = "ddim"
    with pytest.raises(ConfigError) as err:
        check_bc_config(cfg)
    assert "policy.diffusion.horizon=14: must be divisible by 4" in str(err.value)
    assert "policy.diffusion.kernel_size=4: must be odd" in str(err.value)
    cfg.policy.name = "transformer"
    with pytest.raises(ConfigError, match="policy.name='transformer'"):
        check_bc_config(cfg)


# --- training ---------------------------------------------------------------------------


def toy_episode_data(env_cfg, data_cfg):
    """Toy expert demos with episode ids, as the real datasets store them."""

    def demos(first, n):
        td = toys.toy_demos(env_cfg, range(first, first + n))
        length = env_cfg.max_episode_steps
        td[keys.EPISODE] = torch.arange(n).repeat_interleave(length)[:, None]
        td[keys.STEP] = torch.arange(length).repeat(n)[:, None]
        return td

    return (demos(data_cfg.train_seed_start, data_cfg.train_episodes),
            demos(data_cfg.val_seed_start, data_cfg.val_episodes))


def test_dp3_trains_with_its_diffusion_loss_through_the_bc_loop(tmp_path):
    from lift3d_rl.runs.checkpoint import load_checkpoint
    from lift3d_rl.training import train

    cfg = toys.tiny_bc_config(tmp_path, **{"policy.name": "diffusion", "torch_threads": 1,
                                           "policy.encoder.name": "dp3_encoder",
                                           "optim.epochs": 2, "optim.optimizer": "adamw"})
    cfg.policy.diffusion = tiny().diffusion
    cfg.eval.episodes, cfg.eval.num_envs, cfg.eval.videos = 2, 2, 1
    summary = train(cfg, env_factory=toys.make_toy_env, data_factory=toy_episode_data)
    # 3 episodes x (20 - 4 + 1) windows = 51 samples -> 7 batches of <= 8 per epoch
    assert summary["steps"] == 14 and summary["num_evals"] == 2
    assert summary["parameters_trainable"] == summary["parameters_total"]
    state = load_checkpoint(Path(cfg.run_dir) / "checkpoints" / "last.pt")["model"]
    norm = {k: v for k, v in state.items() if "action_norm" in k}
    assert torch.equal(norm["actor.module.action_norm.scale"][1:], torch.ones(3))  # toy: x only
    assert int(state["actor.module.ema.updates"]) == 14  # one EMA update per optimiser step
    assert (Path(cfg.run_dir) / "videos" / "seed_100000.mp4").is_file()


@pytest.mark.slow
def test_dp3_fits_demonstrated_chunks():
    """600 steps on toy windows bring the sampled (EMA) chunks close to the expert's."""
    env_cfg = EnvConfig(num_points=8, max_episode_steps=20)
    steps, _ = toy_episode_data(env_cfg, type("D", (), dict(train_seed_start=0,
                                                            train_episodes=10,
                                                            val_seed_start=0,
                                                            val_episodes=1))())
    torch.manual_seed(0)
    policy = make_policy(tiny(down_dims=[32, 64]), env_cfg, action_dim=4, state_dim=4)
    samples = policy.training_samples(steps, fit=True)
    loss = policy.make_loss()
    opt = torch.optim.AdamW(policy.parameters(), lr=1e-3)
    opt.register_step_post_hook(lambda *_: policy.after_optimizer_step())
    g = torch.Generator().manual_seed(0)
    for _ in range(600):
        batch = samples[torch.randint(0, samples.batch_size[0], (32,), generator=g)]
        opt.zero_grad()
        loss(batch)["loss_bc"].backward()
        opt.step()
    policy.eval()
    first = samples[keys.STEP][:, 0] == 0  # episode starts: the expert's largest actions
    sub = samples[first]
    torch.manual_seed(0)
    with torch.no_grad():
        pred = policy.diffusion(sub[keys.HISTORY_POINT_CLOUD], sub[keys.HISTORY_ROBOT_STATE])
    target = sub[keys.ACTION_HORIZON][:, 1:5]
    err = (pred - target)[..., 0].abs().mean()
    spread = (target[..., 0] - target[..., 0].mean()).abs().mean()
    assert err < 0.5 * spread, (err, spread)
