"""Baseline encoders (PointNet, PointNet++, DP3, 2D image ViT / R3M / VC-1) and ablations.

Point encoders are checked against the source layouts the paper ran (parameter counts per
block, counted from ``yanx27/Pointnet_Pointnet2_pytorch`` and DP3's ``pointnet_extractor``).

Every encoder: output shapes (any leading batch dims), gradients, batch independence in
eval mode, a BC training step through ``make_policy``; point encoders also through the
training loop on the toy env. Image encoders: weight loading from checkpoint files the
tests write, the offline-weights error, update strategies. Ablations and methods: each
override composes with hydra from ``recipes/conf`` and takes effect in the built policy.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from tensordict import TensorDict

from lift3d_rl import keys
from lift3d_rl.config import EncoderConfig, EnvConfig, PolicyConfig, register_configs
from lift3d_rl.envs import resolve_env_config
from lift3d_rl.geometry import normalize_points
from lift3d_rl.models.encoders import ENCODERS, build_encoder
from lift3d_rl.models.encoders.pointnet2 import ball_query
from lift3d_rl.models.policy import make_policy, make_policy_for_env
from lift3d_rl.threads import torch_threads

ROOT = Path(__file__).resolve().parents[1]
CONF = str(ROOT / "recipes" / "conf")
IMG = 64  # image side for the tiny image encoders (multiple of the tiny ViT's patch 32)
N = 128  # points per cloud in the point-encoder tests

# (registry name, EncoderConfig overrides, embed_dim)
CASES = {
    "pointnet": ("pointnet", {}, 256),
    "pointnet_lite": ("pointnet_lite", {}, 256),
    "pointnet2": ("pointnet2", {}, 256),
    "dp3_encoder": ("dp3_encoder", {}, 64),
    "image_vit": ("image_vit", dict(backbone="tiny", update="full"), 128),
    "image_vit_lora": ("image_vit", dict(backbone="tiny", update="lora"), 128),
    "r3m": ("r3m", dict(backbone="tiny", update="full"), 512),
    "vc1": ("vc1", dict(backbone="tiny", update="full"), 64),
}
POINT_ENCODERS = ("pointnet", "pointnet_lite", "pointnet2", "dp3_encoder")


@pytest.fixture(autouse=True)
def _one_thread():
    """One intra-op thread: on shared cores more threads stall (see lift3d_rl.threads)."""
    with torch_threads(1):
        yield


def env_cfg(**kw) -> EnvConfig:
    return EnvConfig(image_size=IMG, num_points=N, **kw)


def build(case: str, **over) -> torch.nn.Module:
    name, fields, _ = CASES[case]
    torch.manual_seed(0)
    return build_encoder(EncoderConfig(name=name, **{**fields, **over}), env_cfg())


def sample_input(enc: torch.nn.Module, batch: tuple[int, ...] = (4,), seed: int = 1):
    g = torch.Generator().manual_seed(seed)
    if enc.in_keys == [keys.PIXELS]:
        return torch.randint(0, 256, (*batch, IMG, IMG, 3), generator=g, dtype=torch.uint8)
    box = resolve_env_config(EnvConfig())
    low, high = torch.tensor(box.crop_low), torch.tensor(box.crop_high)
    return low + (high - low) * torch.rand(*batch, N, 3, generator=g)


def test_registry_lists_every_baseline():
    assert {"pointnet", "pointnet_lite", "pointnet2", "dp3_encoder", "image_vit", "r3m",
            "vc1"} <= set(ENCODERS)
    with pytest.raises(ValueError, match="expected one of .*'pointnet2'"):
        build_encoder(EncoderConfig(name="pointnet3"), env_cfg())


@pytest.mark.parametrize("case", list(CASES))
def test_shapes_and_leading_dims(case):
    enc = build(case).eval()
    _, _, dim = CASES[case]
    assert enc.embed_dim == dim
    x = sample_input(enc, (2, 3))
    with torch.no_grad():
        out = enc(x)
        single = enc(x[0, 0])
    assert out.shape == (2, 3, dim) and out.dtype == torch.float32
    assert single.shape == (dim,)
    torch.testing.assert_close(single, out[0, 0], atol=1e-5, rtol=1e-4)


@pytest.mark.parametrize("case", list(CASES))
def test_gradients_reach_every_trainable_parameter(case):
    enc = build(case).train()
    trainable = {n: p for n, p in enc.named_parameters() if p.requires_grad}
    assert trainable
    enc(sample_input(enc)).square().mean().backward()
    for name, p in trainable.items():
        assert p.grad is not None and torch.isfinite(p.grad).all(), name
    if case == "image_vit_lora":  # B starts at zero, so only B gets a gradient at step 0
        assert all(p.grad.abs().sum() > 0 for n, p in trainable.items() if "lora_B" in n)
    else:
        zero = [n for n, p in trainable.items() if not p.grad.abs().sum() > 0]
        if case == "r3m":  # timm zero-initialises each residual block's last BN gamma, so
            # the layers feeding it start without gradient; the gammas themselves have one.
            assert all(".bn2." in n or ".conv" in n or ".bn1." in n for n in zero), zero
            assert all(p.grad.abs().sum() > 0 for n, p in trainable.items() if "bn2.weight" in n)
        else:
            assert not zero


@pytest.mark.parametrize("case", list(CASES))
def test_batch_independence_in_eval_mode(case):
    enc = build(case).eval()
    x = sample_input(enc, (5,))
    with torch.no_grad():
        batched = enc(x)
        alone = torch.cat([enc(x[i : i + 1]) for i in range(5)])
        other = x.clone()
        other[1:] = sample_input(enc, (4,), seed=7)
        changed = enc(other)
    torch.testing.assert_close(batched, alone, atol=1e-5, rtol=1e-4)
    torch.testing.assert_close(changed[0], batched[0], atol=1e-5, rtol=1e-4)


@pytest.mark.parametrize("case", list(CASES))
def test_same_seed_same_model(case):
    a, b = build(case).eval(), build(case).eval()
    x = sample_input(a)
    with torch.no_grad():
        torch.testing.assert_close(a(x), b(x))


def hand_made_batch(enc_in_key, batch: int = 8) -> TensorDict:
    g = torch.Generator().manual_seed(3)
    obs = (
        torch.randint(0, 256, (batch, IMG, IMG, 3), generator=g, dtype=torch.uint8)
        if enc_in_key == keys.PIXELS
        else torch.rand(batch, N, 3, generator=g) * 0.5 + torch.tensor([-0.25, 0.4, 0.1])
    )
    return TensorDict(
        {
            enc_in_key: obs,
            keys.ROBOT_STATE: torch.rand(batch, 4, generator=g),
            keys.ACTION: torch.rand(batch, 4, generator=g) * 2 - 1,
        },
        batch_size=[batch],
    )


@pytest.mark.parametrize("case", list(CASES))
def test_training_step_through_make_policy(case):
    from lift3d_rl.training.bc import BCUpdater, make_loss

    name, fields, _ = CASES[case]
    torch.manual_seed(0)
    cfg = PolicyConfig(encoder=EncoderConfig(name=name, **fields))
    cfg.head.hidden = [64]
    policy = make_policy(cfg, env_cfg(), action_dim=4, state_dim=4)
    batch = hand_made_batch(policy.encoder.in_keys[0], batch=6)
    out = policy(batch.exclude(keys.ACTION))
    assert out[keys.ACTION].shape == (6, 4)
    assert keys.EMBEDDING not in out.keys(True)  # intermediates are not returned
    loss = make_loss(policy)
    params = [p for p in policy.parameters() if p.requires_grad]
    updater = BCUpdater(loss, torch.optim.Adam(params, lr=1e-3))
    before = [p.detach().clone() for p in params]
    losses = [float(updater.update(batch, step)["loss"]) for step in range(6)]
    assert all(torch.isfinite(torch.tensor(losses)))
    assert losses[-1] < losses[0]  # a fixed batch is fitted
    assert any(not torch.equal(b, p) for b, p in zip(before, params, strict=True))


# --- point encoders ------------------------------------------------------------------


def test_normalisations():
    box = resolve_env_config(EnvConfig())
    low, high = torch.tensor(box.crop_low), torch.tensor(box.crop_high)
    corners = torch.stack([low, high, (low + high) / 2])[None]
    torch.testing.assert_close(
        normalize_points(corners, "workspace", low, high)[0],
        torch.tensor([[-1.0, -1, -1], [1, 1, 1], [0, 0, 0]]),
    )
    pts = torch.randn(2, 50, 3) * 3 + 5
    unit = normalize_points(pts, "unit_sphere", low, high)
    torch.testing.assert_close(unit.mean(1), torch.zeros(2, 3), atol=1e-5, rtol=0)
    torch.testing.assert_close(unit.norm(dim=-1).amax(1), torch.ones(2))
    with pytest.raises(ValueError, match="unit_sphere"):
        normalize_points(pts, "minmax", low, high)
    with pytest.raises(ValueError, match="policy.encoder.normalize"):
        build("pointnet", normalize="minmax")


@pytest.mark.parametrize("case", POINT_ENCODERS)
def test_unit_sphere_mode_ignores_position_and_scale(case):
    enc = build(case, normalize="unit_sphere").eval()
    x = sample_input(enc, (2,))
    with torch.no_grad():
        torch.testing.assert_close(enc(x * 0.5 + 0.3), enc(x), atol=1e-4, rtol=1e-4)
        ws = build(case).eval()  # workspace mode: a moved object is a different scene
        assert not torch.allclose(ws(x + 0.1), ws(x), atol=1e-3)


@pytest.mark.parametrize("case", ["pointnet", "pointnet_lite", "dp3_encoder"])
def test_max_pool_encoders_ignore_order_and_repeated_points(case):
    enc = build(case).eval()
    x = sample_input(enc, (2,))
    perm = torch.randperm(N, generator=torch.Generator().manual_seed(0))
    padded = torch.cat([x, x[:, :10]], dim=1)  # padding by repeating real points
    with torch.no_grad():
        torch.testing.assert_close(enc(x[:, perm]), enc(x), atol=1e-5, rtol=1e-5)
        torch.testing.assert_close(enc(padded), enc(x), atol=1e-5, rtol=1e-5)


def test_ball_query_takes_the_first_points_inside_the_radius():
    g = torch.Generator().manual_seed(0)
    xyz = torch.rand(2, 200, 3, generator=g) * 2 - 1
    centres = xyz[:, :10]
    idx = ball_query(centres, xyz, radius=0.3, k=16)
    assert idx.shape == (2, 10, 16)
    d = torch.cdist(centres, xyz)
    for b in range(2):
        for m in range(10):
            inside = (d[b, m] <= 0.3).nonzero().flatten().tolist()  # ascending indices
            first = inside[:16]
            got = idx[b, m].tolist()
            assert got[: len(first)] == first  # the source's rule: index order, not distance
            assert got[len(first) :] == [first[0]] * (16 - len(first))  # padded with the first
            assert m in got  # a centre is always in its own ball


# Parameter counts of the source modules (the classifiers' fc3 excluded, as the official
# baselines never call it), counted by instantiating the source code.
SOURCE_PARAMETERS = {
    "pointnet": {"total": 3_461_193, "input_transform": 803_081,
                 "feature_transform": 1_857_344},
    "pointnet2": {"total": 1_465_408, "levels.0": 13_248, "levels.1": 67_456,
                  "global_mlp": 727_040, "fc": 657_664},
    "dp3_encoder": {"total": 59_072},
    "pointnet_lite": {"total": 42_496},
}


def _count(module: torch.nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())


@pytest.mark.parametrize("case", list(SOURCE_PARAMETERS))
def test_parameter_counts_match_the_source_layouts(case):
    enc = build(case)
    for block, expected in SOURCE_PARAMETERS[case].items():
        module = enc if block == "total" else enc.get_submodule(block)
        assert _count(module) == expected, (case, block)


def test_pointnet_transform_nets_and_unactivated_global_feature():
    from lift3d_rl.models.encoders.pointnet import TransformNet

    tnet = TransformNet(64).eval()
    torch.nn.init.zeros_(tnet.out.weight)
    torch.nn.init.zeros_(tnet.out.bias)
    with torch.no_grad():
        torch.testing.assert_close(tnet(torch.randn(3, 20, 64)), torch.eye(64).expand(3, 64, 64))
    enc = build("pointnet").eval()
    pooled = {}
    enc.mlp2.register_forward_hook(lambda m, i, o: pooled.update(x=o.amax(dim=1)))
    with torch.no_grad():
        enc(sample_input(enc, (4,)))
    assert pooled["x"].shape == (4, 1024)
    assert (pooled["x"] < 0).any()  # BN without ReLU before the max-pool, as in the source


def test_pointnet2_levels_follow_the_source_layout():
    enc = build("pointnet2").eval()
    layout = [(lv.level.centres, lv.level.radius, lv.level.k, lv.level.widths)
              for lv in enc.levels]
    assert layout == [(512, 0.2, 32, (64, 64, 128)), (128, 0.4, 64, (128, 128, 256))]
    shapes = []
    enc.levels[1].register_forward_hook(lambda m, i, o: shapes.append(tuple(o[1].shape)) and None)
    x = torch.rand(2, 600, 3)
    with torch.no_grad():
        assert enc(x).shape == (2, 256)
    assert shapes == [(2, 128, 256)]  # 512 centres of 600 points, then 128


@pytest.mark.parametrize("case", POINT_ENCODERS)
def test_point_encoders_reject_bad_shapes(case):
    enc = build(case)
    with pytest.raises(ValueError, match=r"\(\*batch, N, 3\)"):
        enc(torch.zeros(2, N, 6))
    with pytest.raises(ValueError, match=r"\(\*batch, N, 3\)"):
        enc(torch.zeros(3))


# --- image encoders ------------------------------------------------------------------


def test_image_input_checks_and_scaling():
    enc = build("image_vit").eval()
    x = sample_input(enc, (2,))
    with torch.no_grad():
        torch.testing.assert_close(enc(x), enc(x.float() / 255.0))
    with pytest.raises(ValueError, match="env.image_size=64"):
        enc(torch.zeros(2, 32, 32, 3, dtype=torch.uint8))
    with pytest.raises(ValueError, match="not a multiple"):
        build_encoder(EncoderConfig(name="image_vit", backbone="tiny"), EnvConfig(image_size=48))
    with pytest.raises(ValueError, match="expected one of .*clip_vit_b16"):
        build("image_vit", backbone="vit_huge")
    with pytest.raises(ValueError, match="expected one of .*resnet50"):
        build("r3m", backbone="resnet9000")


def test_update_strategies_for_image_encoders():
    frozen = build("r3m", update="frozen").train()
    assert not any(p.requires_grad for p in frozen.parameters())
    assert not frozen.backbone.training  # BatchNorm statistics stay fixed
    stats = frozen.backbone.bn1.running_mean.clone()
    frozen(sample_input(frozen))
    torch.testing.assert_close(frozen.backbone.bn1.running_mean, stats)
    lora = build("image_vit", update="lora")
    names = [n for n, p in lora.named_parameters() if p.requires_grad]
    assert names and all("lora_" in n for n in names)
    full = build("vc1", update="full")
    assert all(p.requires_grad for p in full.parameters())
    with pytest.raises(ValueError, match="update=frozen or full"):
        build("r3m", update="lora")
    with pytest.raises(ValueError, match="policy.encoder.update"):
        build("vc1", update="partial")


def test_pretrained_without_local_weights_is_a_clear_error(stand_in_hub, monkeypatch):
    from lift3d_rl.models.hub import WeightsUnavailableError
    from lift3d_rl.testing.hub import reload_hub_settings

    monkeypatch.setenv("HF_HUB_OFFLINE", "1")  # empty cache, offline: fails before any build
    reload_hub_settings()
    cases = [
        ("image_vit", "clip_vit_b32"),
        ("image_vit", "dinov2_vit_b14"),
        ("r3m", "resnet50"),
        ("vc1", "vit_b16"),
    ]
    for name, backbone in cases:
        cfg = EncoderConfig(name=name, backbone=backbone, pretrained=True, update="frozen")
        with pytest.raises(WeightsUnavailableError) as err:
            build_encoder(cfg, EnvConfig())
        msg = str(err.value)
        assert "policy.encoder.pretrained=false" in msg, name
        assert "policy.encoder.checkpoint=" in msg, name
    assert stand_in_hub.requests == []
    with pytest.raises(ValueError, match="no pretrained weights"):
        build("image_vit", pretrained=True)  # the tiny ViT has none


def _save(obj, path: Path) -> str:
    torch.save(obj, path)
    return str(path)


def test_r3m_loads_the_official_checkpoint_layout(tmp_path):
    src = build("r3m").eval()
    state = {f"module.convnet.{k}": v for k, v in src.backbone.state_dict().items()}
    state["module.lang_enc.weight"] = torch.zeros(3)  # R3M's language parts are skipped
    path = _save({"r3m": state}, tmp_path / "model.pt")
    torch.manual_seed(123)  # a different random init, overwritten by the file
    enc = build_encoder(
        EncoderConfig(name="r3m", backbone="tiny", checkpoint=path, update="frozen"), env_cfg()
    ).eval()
    x = sample_input(enc)
    with torch.no_grad():
        torch.testing.assert_close(enc(x), src(x))
    del state["module.convnet.layer1.0.conv1.weight"]
    path = _save({"r3m": state}, tmp_path / "broken.pt")
    with pytest.raises(RuntimeError, match="lacks 1 of"):
        build("r3m", checkpoint=path)
    with pytest.raises(FileNotFoundError, match="policy.encoder.checkpoint"):
        build("r3m", checkpoint=str(tmp_path / "absent.pt"))


def test_vc1_loads_an_mae_checkpoint_and_ignores_the_decoder(tmp_path):
    src = build("vc1").eval()
    state = dict(src.backbone.state_dict())
    state["decoder_embed.weight"] = torch.zeros(2, 2)
    state["mask_token"] = torch.zeros(1, 1, 64)
    path = _save({"model": state}, tmp_path / "vc1_vitb.pth")
    torch.manual_seed(321)
    enc = build_encoder(
        EncoderConfig(name="vc1", backbone="tiny", checkpoint=path, update="frozen"), env_cfg()
    ).eval()
    x = sample_input(enc)
    with torch.no_grad():
        torch.testing.assert_close(enc(x), src(x))
    state["pos_embed"] = torch.zeros(1, 5, 64)  # another resolution
    path = _save({"model": state}, tmp_path / "other_res.pth")
    with pytest.raises(RuntimeError, match="shape mismatches: pos_embed"):
        build("vc1", checkpoint=path)


def test_image_vit_loads_a_local_state_dict(tmp_path):
    src = build("image_vit").eval()
    path = _save(
        {f"module.{k}": v for k, v in src.backbone.state_dict().items()}, tmp_path / "vit.pth"
    )
    torch.manual_seed(5)
    enc = build("image_vit", checkpoint=path).eval()
    x = sample_input(enc)
    with torch.no_grad():
        torch.testing.assert_close(enc(x), src(x))


# --- the training loop on the toy env --------------------------------------------------


def _toys():
    spec = importlib.util.spec_from_file_location("toys", ROOT / "tests" / "test_training_toys.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.parametrize("name", POINT_ENCODERS)
def test_point_encoder_trains_through_the_recipe_loop(name, tmp_path):
    from lift3d_rl.reporting import load_run
    from lift3d_rl.training import train

    toys = _toys()
    cfg = toys.tiny_bc_config(tmp_path, **{"policy.encoder.name": name, "optim.epochs": 1})
    cfg.eval.episodes, cfg.eval.num_envs, cfg.eval.videos = 2, 1, 0
    summary = train(cfg, env_factory=toys.make_toy_env, data_factory=toys.toy_data_factory)
    assert summary["encoder"] == name and summary["steps"] > 0
    assert 0.0 <= summary["last_success_rate"] <= summary["best_success_rate"] <= 1.0
    run = load_run(cfg.run_dir)  # the summarizer reads the run directory it wrote
    assert run.method == name and run.finished and run.best == summary["best_success_rate"]


def _pixel_data_factory(toys):
    """Toy expert demos that also keep the rendered ``pixels`` (the toy env's 16x16 image)."""

    def factory(env_cfg, data_cfg):
        def demos(first, count):
            env, steps = toys.make_toy_env(env_cfg), []
            for seed in range(first, first + count):
                td = env.reset(seed=seed)
                for _ in range(env_cfg.max_episode_steps):
                    td[keys.ACTION] = toys.expert_action(td[keys.ROBOT_STATE], toys.goal_of(seed))
                    steps.append(td.select(keys.PIXELS, keys.ROBOT_STATE, keys.ACTION).clone())
                    td = env.step(td)["next"]
            return torch.stack(steps)

        return (
            demos(data_cfg.train_seed_start, data_cfg.train_episodes),
            demos(data_cfg.val_seed_start, data_cfg.val_episodes),
        )

    return factory


@pytest.mark.parametrize("name", ["vc1", "r3m"])
def test_image_encoder_trains_through_the_recipe_loop(name, tmp_path):
    from lift3d_rl.training import train

    toys = _toys()
    over = {
        "policy.encoder.name": name,
        "policy.encoder.backbone": "tiny",
        "optim.epochs": 1,
        "policy.encoder.update": "full",
        "env.render_rgb": True,
        "env.image_size": 16,
    }
    cfg = toys.tiny_bc_config(tmp_path, **over)
    cfg.eval.episodes, cfg.eval.num_envs, cfg.eval.videos = 2, 1, 0
    summary = train(cfg, env_factory=toys.make_toy_env, data_factory=_pixel_data_factory(toys))
    assert summary["encoder"] == name and summary["steps"] > 0
    assert summary["parameters_trainable"] > 1_000


@pytest.mark.mujoco
def test_image_policy_rolls_out_on_rendered_metaworld_frames():
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    from lift3d_rl.envs import make_metaworld_env

    env = make_metaworld_env(
        "button-press", camera="corner", image_size=IMG, num_points=256, render_rgb=True, seed=0
    )
    try:
        cfg = PolicyConfig(encoder=EncoderConfig(name="image_vit", backbone="tiny"))
        policy = make_policy_for_env(cfg, env_cfg(), env).eval()
        with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
            ro = env.rollout(3, policy, tensordict=env.reset(seed=3), auto_reset=False)
            frames = ro[keys.PIXELS]
            assert frames.shape == (3, IMG, IMG, 3) and frames.dtype == torch.uint8
            assert frames.float().std() > 10  # a real rendered scene, not a blank frame
            emb = policy.encoder(frames)
            assert not torch.allclose(emb, policy.encoder(torch.zeros_like(frames)))
        assert torch.isfinite(ro[keys.ACTION]).all()
    finally:
        env.close()


# --- ablations and methods as configuration --------------------------------------------

TINY = [
    "env.num_points=256",
    "policy.encoder.num_tokens=16",
    "policy.encoder.knn=8",
    "policy.head.hidden=[32]",
]


def _policy(overrides: list[str], name: str = "quickstart"):
    from lift3d_rl.training.run import as_bc_config

    register_configs()
    with initialize_config_dir(CONF, version_base="1.3"):
        cfg = as_bc_config(compose(name, overrides=[*TINY, *overrides]))
    torch.manual_seed(0)
    return cfg, make_policy(cfg.policy, cfg.env, action_dim=4, state_dim=4)


@pytest.mark.parametrize("planes", [1, 2, 4, 6])
def test_ablation_virtual_planes(planes):
    _, policy = _policy([f"policy.encoder.num_planes={planes}"])
    assert len(policy.encoder.lifted_vit.positional.plane_names) == planes


def test_ablation_positional_embedding():
    from lift3d_rl.models.lifting import LearnedPositionalEmbedding, MultiPlaneLifting

    _, lifted = _policy(["policy.encoder.positional_embedding=lifted"])
    _, learned = _policy(["policy.encoder.positional_embedding=learned"])
    assert isinstance(lifted.encoder.lifted_vit.positional, MultiPlaneLifting)
    assert isinstance(learned.encoder.lifted_vit.positional, LearnedPositionalEmbedding)


@pytest.mark.parametrize(
    "override, lifting",
    [
        ([], "position"),
        (["+pe=position"], "position"),
        (["+pe=mirror"], "mirror"),
        (["+pe=official"], "official"),
        (["policy.encoder.lifting=mirror"], "mirror"),
    ],
)
def test_ablation_lifting_option(override, lifting):
    _, policy = _policy(override)
    positional = policy.encoder.lifted_vit.positional
    assert positional.lifting == lifting and len(positional.plane_names) == 6


def test_ablation_lifting_official_needs_six_planes():
    with pytest.raises(ValueError, match="num_planes=6"):
        _policy(["+pe=official", "policy.encoder.num_planes=4"])


@pytest.mark.parametrize("stages", [1, 2, 3, 4])
def test_ablation_tokenizer_stages(stages):
    from lift3d_rl.models.tokenizer import PointTokenizer

    _, policy = _policy([f"policy.encoder.tokenizer_stages={stages}"])
    tok = policy.encoder.tokenize.tokenizer
    assert len(tok.stages) == stages
    assert tok.widths == [tok.widths[0] * 2**s for s in range(stages)]
    vit_b = PointTokenizer(768, num_stages=stages)  # the paper's widths for ViT-B
    assert vit_b.widths == [192, 384, 768, 1536][:stages]
    assert isinstance(vit_b.proj, torch.nn.Linear) == (stages != 3)
    x = torch.rand(2, 256, 3) * 0.4 + torch.tensor([-0.2, 0.4, 0.1])
    tokens, _ = policy.encoder.tokenize(x)
    assert tokens.shape == (2, 16, policy.encoder.embed_dim)  # projected to the backbone


def test_ablation_update_strategy():
    counts = {}
    for update in ("lora", "frozen", "full"):
        _, policy = _policy([f"policy.encoder.update={update}"])
        backbone = policy.encoder.backbone
        counts[update] = sum(p.numel() for p in backbone.parameters() if p.requires_grad)
        has_lora = any("lora_" in n for n, _ in backbone.named_parameters())
        assert has_lora == (update == "lora")
    assert counts["frozen"] == 0 < counts["lora"] < counts["full"]


METHODS = {  # method preset -> (encoder name, observation key)
    "lift3d_tiny": ("lift3d", keys.POINT_CLOUD),
    "lift3d_clip": ("lift3d", keys.POINT_CLOUD),
    "lift3d_dinov2": ("lift3d", keys.POINT_CLOUD),
    "lift3d_official": ("lift3d", keys.POINT_CLOUD),
    "pointnet": ("pointnet", keys.POINT_CLOUD),
    "pointnet_lite": ("pointnet_lite", keys.POINT_CLOUD),
    "pointnet2": ("pointnet2", keys.POINT_CLOUD),
    "dp3": ("dp3_encoder", keys.POINT_CLOUD),
    "dp3_encoder": ("dp3_encoder", keys.POINT_CLOUD),
    "clip": ("image_vit", keys.PIXELS),
    "dinov2": ("image_vit", keys.PIXELS),
    "r3m": ("r3m", keys.PIXELS),
    "vc1": ("vc1", keys.PIXELS),
}


@pytest.mark.parametrize("method", list(METHODS))
def test_method_presets_compose_and_build(method, monkeypatch):
    monkeypatch.setenv("R3M_CHECKPOINT", "/weights/r3m/model.pt")
    monkeypatch.setenv("VC1_CHECKPOINT", "/weights/vc1_vitb.pth")
    register_configs()
    with initialize_config_dir(CONF, version_base="1.3"):
        from lift3d_rl.training.run import as_bc_config

        full = as_bc_config(compose("paper", overrides=[f"+method={method}"]))
    name, key = METHODS[method]
    enc = full.policy.encoder
    assert enc.name == name
    assert full.env.render_rgb == (key == keys.PIXELS) == full.data.store_pixels
    if key == keys.PIXELS:  # the paper's fully lit 224x224 frames
        assert not full.env.fast_rgb and full.env.image_size == 224
    if method in ("r3m", "vc1"):
        assert enc.checkpoint.startswith("/weights/")
        monkeypatch.delenv(f"{method.upper()}_CHECKPOINT")  # unset: download instead
        with initialize_config_dir(CONF, version_base="1.3"):
            unset = compose("paper", overrides=[f"+method={method}"])
        assert unset.policy.encoder.checkpoint is None
    if method not in ("lift3d_tiny", "lift3d_clip", "lift3d_dinov2",
                      "lift3d_official"):  # the baselines
        assert full.policy.method == method
        # train_metaworld.yaml: 16 for 3D encoders, 256 for 2D; DP3 keeps its own 128
        expected = 128 if method == "dp3" else 16 if key == keys.POINT_CLOUD else 256
        assert full.optim.batch_size == expected
        if method != "dp3":  # the official BatchNorm-MLP head over [feature, robot state]
            assert (full.policy.head.name, full.policy.head.hidden) == ("bn_mlp", [256] * 3)
    # Build it CPU-sized: tiny backbone, no weights, a small U-Net for DP3.
    small = [
        f"+method={method}",
        "policy.encoder.pretrained=false",
        "policy.encoder.checkpoint=null",
        "policy.encoder.backbone=tiny",
        f"env.image_size={IMG}",
        "policy.diffusion.down_dims=[16,32]",
        "policy.diffusion.groups=4",
    ]
    _, policy = _policy(small)
    assert policy.encoder.in_keys == [key]


@pytest.mark.parametrize(
    "sweep, key, values",
    [
        ("sweep_planes", "policy.encoder.num_planes", "1,2,4,6"),
        ("sweep_positional", "policy.encoder.positional_embedding", "lifted,learned"),
        ("sweep_lifting", "pe", "position,mirror,learned"),
        ("sweep_tokenizer", "policy.encoder.tokenizer_stages", "1,2,3,4"),
        ("sweep_update", "policy.encoder.update", "lora,frozen,full"),
        (
            "sweep_baselines",
            "+method",
            "lift3d_clip,lift3d_dinov2,clip,r3m,vc1,pointnet,pointnet2,dp3",
        ),
        ("sweep_quick", "+method", "lift3d_tiny,pointnet_lite,pointnet2,dp3_encoder"),
        ("reproduce_table6", "+method", "pointnet,pointnet2,dp3"),
    ],
)
def test_sweep_presets(sweep, key, values):
    register_configs()
    with initialize_config_dir(CONF, version_base="1.3"):
        cfg = compose(sweep, return_hydra_config=True)
    params = cfg.hydra.sweeper.params
    assert params[key] == values
    assert "env.camera" in params and "seed" in params and "env.task" in params
    for value in values.split(","):  # every swept value is valid for the schema
        with initialize_config_dir(CONF, version_base="1.3"):
            compose(sweep, overrides=[f"{key}={value}"])


def _compose(name: str, overrides: list[str]):
    from lift3d_rl.training.run import as_bc_config

    register_configs()
    with initialize_config_dir(CONF, version_base="1.3"):
        return as_bc_config(compose(name, overrides=overrides))


def test_evaluation_protocol_presets():
    paper = _compose("paper", [])
    assert (paper.optim.epochs, paper.eval.every_epochs, paper.eval.episodes) == (100, 10, 25)
    official = _compose("paper", ["protocol=official"])
    assert (official.optim.epochs, official.eval.every_epochs) == (100, 5)
    repro = _compose("reproduce_table6", ["+method=pointnet", "protocol=official"])
    assert repro.eval.every_epochs == 5 and repro.policy.encoder.normalize == "unit_sphere"
    dp3 = _compose("reproduce_table6", ["+method=dp3"])  # DP3 keeps its own schedule
    assert (dp3.optim.epochs, dp3.eval.every_epochs, dp3.optim.batch_size) == (3000, 200, 128)
    assert (dp3.policy.name, dp3.policy.encoder.name) == ("diffusion", "dp3_encoder")
    d = dp3.policy.diffusion
    assert (d.horizon, d.obs_steps, d.action_steps, d.train_timesteps, d.inference_steps,
            d.scheduler) == (16, 2, 8, 100, 10, "ddim")
    assert (dp3.optim.optimizer, dp3.optim.lr, dp3.optim.warmup_steps) == ("adamw", 1e-4, 500)
