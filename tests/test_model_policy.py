"""make_policy: keys, shapes, batch independence, update strategies, LoRA merge, counts."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict

from lift3d_rl import keys
from lift3d_rl.config import EncoderConfig, EnvConfig, HeadConfig, LoRAConfig, PolicyConfig
from lift3d_rl.envs import resolve_env_config
from lift3d_rl.models import count_parameters, make_policy, merge_lora
from lift3d_rl.models.lora import has_lora, inject_lora, restart_lora

NUM_POINTS = 256
SIZES = {"action_dim": 4, "state_dim": 4}  # MetaWorld's action and robot-state specs


def tiny_cfg(**encoder) -> PolicyConfig:
    enc = {"backbone": "tiny", "num_tokens": 16, "knn": 16, **encoder}
    return PolicyConfig(encoder=EncoderConfig(**enc))


def env_cfg() -> EnvConfig:
    return EnvConfig(num_points=NUM_POINTS)


def batch(shape: tuple[int, ...] = (4,), seed: int = 0) -> TensorDict:
    g = torch.Generator().manual_seed(seed)
    box = resolve_env_config(env_cfg())  # the suite's workspace box
    low, high = torch.tensor(box.crop_low), torch.tensor(box.crop_high)
    pts = low + (high - low) * torch.rand(*shape, NUM_POINTS, 3, generator=g)
    state = torch.rand(*shape, 4, generator=g)
    return TensorDict({keys.POINT_CLOUD: pts, keys.ROBOT_STATE: state}, batch_size=list(shape))


def build(cfg: PolicyConfig | None = None, seed: int = 0):
    torch.manual_seed(seed)
    return make_policy(cfg or tiny_cfg(), env_cfg(), **SIZES)


@pytest.mark.parametrize("shape", [(), (3,), (2, 3)])
def test_outputs_only_the_action_for_any_batch_shape(shape):
    policy = build().eval()
    out = policy(batch(shape))
    assert out[keys.ACTION].shape == (*shape, 4) and out[keys.ACTION].dtype == torch.float32
    assert keys.EMBEDDING not in out.keys(True) and keys.TOKENS not in out.keys(True)
    assert "policy" not in out.keys()


def test_intermediates_are_namespaced_and_available_on_request():
    policy = build()
    assert set(policy.in_keys) == {keys.POINT_CLOUD, keys.ROBOT_STATE}
    assert policy.out_keys == [keys.ACTION]
    out = policy.reset_out_keys()(batch())  # debugging: keep every intermediate
    assert out[keys.TOKENS].shape == (4, 16, 128) and out[keys.CENTERS].shape == (4, 16, 3)
    assert out[keys.EMBEDDING].shape == (4, 128)
    # centres are input points mapped into the encoder's [-1, 1]^3 workspace frame
    assert out[keys.CENTERS].abs().max() <= 1.0 + 1e-6


def test_without_robot_state():
    cfg = tiny_cfg()
    cfg.use_robot_state = False
    policy = build(cfg)
    assert set(policy.in_keys) == {keys.POINT_CLOUD}
    assert policy(batch().exclude(keys.ROBOT_STATE))[keys.ACTION].shape == (4, 4)


@pytest.mark.parametrize(("head", "pooling"), [("mlp", "cls"), ("bn_mlp", "mean"), ("mlp", "max")])
def test_a_sample_alone_equals_the_sample_in_a_batch(head, pooling):
    cfg = tiny_cfg(pooling=pooling)
    cfg.head = HeadConfig(name=head)
    policy = build(cfg).eval()
    td = batch((3,))
    with torch.no_grad():
        full = policy(td.clone())[keys.ACTION]
        for i in range(3):
            alone = policy(td[i : i + 1].clone())[keys.ACTION]
            torch.testing.assert_close(alone[0], full[i], rtol=1e-4, atol=1e-5)


def test_seeded_builds_are_identical_and_different_seeds_differ():
    td = batch()
    a, b, c = build(seed=1).eval(), build(seed=1).eval(), build(seed=2).eval()
    with torch.no_grad():
        ya, yb, yc = (p(td.clone())[keys.ACTION] for p in (a, b, c))
    assert torch.equal(ya, yb) and not torch.allclose(ya, yc)


def _grads(policy) -> dict[str, bool]:
    policy.zero_grad(set_to_none=True)
    policy(batch())[keys.ACTION].square().sum().backward()
    return {n: p.grad is not None and bool(p.grad.abs().sum() > 0) for n, p in _named(policy)}


def _named(policy):
    enc = policy.encoder
    yield from (("tokenizer." + n, p) for n, p in enc.tokenize.named_parameters())
    yield from (("vit." + n, p) for n, p in enc.lifted_vit.named_parameters())
    yield from (("head." + n, p) for n, p in policy.head.named_parameters())


@pytest.mark.parametrize("update", ["lora", "frozen", "full"])
def test_gradients_reach_exactly_the_trainable_parameters(update):
    policy = build(tiny_cfg(update=update))
    if update == "lora":  # B starts at zero; give it a value so A receives gradient too
        for n, p in policy.encoder.backbone.named_parameters():
            if "lora_B" in n:
                torch.nn.init.normal_(p, std=0.1)
    got = _grads(policy)
    for name, param in _named(policy):
        in_backbone = name.startswith("vit.backbone.")
        if not in_backbone:
            expected = True
        elif update == "full":
            expected = True
        elif update == "lora":
            expected = "lora_" in name
        else:
            expected = False
        assert param.requires_grad == expected, name
        assert got[name] == expected, name
    lora_names = [n for n in got if "lora_" in n]
    assert (len(lora_names) > 0) == (update == "lora")


def test_learned_positional_embedding_trains_and_replaces_the_grid():
    policy = build(tiny_cfg(positional_embedding="learned", update="frozen"))
    got = _grads(policy)
    assert any(got[n] for n in got if n.startswith("vit.positional."))
    assert not got["vit.backbone.pos_embed"]


def test_lora_merge_leaves_outputs_unchanged_and_allows_a_fresh_adapter():
    policy = build(tiny_cfg(update="lora")).eval()
    backbone = policy.encoder.backbone
    for n, p in backbone.named_parameters():
        if "lora_B" in n:
            torch.nn.init.normal_(p, std=0.2)
    td = batch()
    with torch.no_grad():
        before = policy(td.clone())[keys.ACTION]
        assert merge_lora(policy.encoder) == 2  # one fused qkv per block
        assert not has_lora(backbone)
        after = policy(td.clone())[keys.ACTION]
    torch.testing.assert_close(after, before, rtol=1e-4, atol=1e-5)
    assert not backbone.blocks[0].attn.qkv.weight.requires_grad
    with pytest.raises(ValueError, match="merge_lora"):
        two = LoRAConfig(rank=2, alpha=2.0)
        inject_lora(inject_lora(backbone, two), two)
    for n, p in backbone.named_parameters():
        if "lora_B" in n:
            torch.nn.init.normal_(p, std=0.2)
    with torch.no_grad():
        second = policy(td.clone())[keys.ACTION]
        restart_lora(backbone, LoRAConfig(rank=3))  # merge the second adapter, start a fresh one
        torch.testing.assert_close(policy(td.clone())[keys.ACTION], second, rtol=1e-4, atol=1e-5)
    trainable = {n for n, p in backbone.named_parameters() if p.requires_grad}
    assert trainable and all("lora_" in n for n in trainable)
    assert backbone.blocks[0].attn.qkv.lora_A["default"].weight.shape == (3, 128)


def test_parameter_counts_for_a_vit_b32_shaped_backbone():
    """Deterministic counts, compared with the paper's ablation table in the report.

    Paper: LoRA 1.01M, no LoRA 0.87M, full 116.79M (trainable).
    """
    counts = {}
    for update in ("lora", "frozen", "full"):
        policy = make_policy(
            PolicyConfig(encoder=EncoderConfig(backbone="clip_vit_b32", update=update)),
            EnvConfig(),
            **SIZES,
        )
        counts[update] = count_parameters(policy)
        assert count_parameters(policy.encoder.tokenize) == (405_024, 405_024)
        assert count_parameters(policy.head) == (330_500, 330_500)
    assert counts["lora"] == (882_980, 85_979_684)
    assert counts["frozen"] == (735_524, 85_832_228)
    assert counts["full"] == (85_832_228, 85_832_228)
    # LoRA r=4 on 12 fused qkv projections: 12 * 4 * (768 + 2304)
    assert counts["lora"][0] - counts["frozen"][0] == 147_456


def test_unknown_options_name_the_valid_choices():
    with pytest.raises(ValueError, match="pooling"):
        build(tiny_cfg(pooling="avg"))
    with pytest.raises(ValueError, match="positional_embedding"):
        build(tiny_cfg(positional_embedding="sincos"))
    with pytest.raises(ValueError, match="'lora', 'frozen', 'full'"):
        build(tiny_cfg(update="partial"))
    with pytest.raises(ValueError, match="normalize"):
        build(tiny_cfg(normalize="box"))
    with pytest.raises(ValueError, match="num_tokens"):
        build(tiny_cfg(num_tokens=512))
    bad_head = tiny_cfg()
    bad_head.head = HeadConfig(name="transformer")
    with pytest.raises(ValueError, match="bn_mlp"):
        build(bad_head)


def test_unit_sphere_normalisation_is_scale_and_shift_invariant():
    policy = build(tiny_cfg(normalize="unit_sphere")).eval()
    td = batch()
    moved = td.clone()
    moved[keys.POINT_CLOUD] = td[keys.POINT_CLOUD] * 2.0 + torch.tensor([0.1, -0.3, 0.2])
    with torch.no_grad():
        torch.testing.assert_close(
            policy(moved)[keys.ACTION], policy(td.clone())[keys.ACTION], rtol=1e-4, atol=1e-4
        )


def test_sizes_can_come_from_the_env_specs():
    from types import SimpleNamespace

    from torchrl.data import Bounded, Composite, Unbounded

    from lift3d_rl.models import make_policy_for_env

    env = SimpleNamespace(
        action_spec=Bounded(-1.0, 1.0, (7,)),
        observation_spec=Composite(
            {keys.POINT_CLOUD: Unbounded((NUM_POINTS, 3)), keys.ROBOT_STATE: Unbounded((6,))}
        ),
    )
    torch.manual_seed(0)
    policy = make_policy_for_env(tiny_cfg(), env_cfg(), env)
    td = batch((2,))
    td[keys.ROBOT_STATE] = torch.rand(2, 6)
    assert policy(td)[keys.ACTION].shape == (2, 7)
    env.observation_spec = Composite({keys.POINT_CLOUD: Unbounded((NUM_POINTS, 3))})
    with pytest.raises(ValueError, match="use_robot_state=false"):
        make_policy_for_env(tiny_cfg(), env_cfg(), env)


def test_a_few_adam_steps_fit_a_fixed_batch():
    """The whole chain learns: the BC loss on one batch drops by more than half."""
    policy = build(tiny_cfg(update="full"))
    opt = torch.optim.Adam([p for p in policy.parameters() if p.requires_grad], lr=1e-3)
    td = batch((4,), seed=3)
    target = torch.rand(4, 4, generator=torch.Generator().manual_seed(4)) * 2 - 1
    losses = []
    for _ in range(20):
        opt.zero_grad()
        loss = torch.nn.functional.mse_loss(policy(td.clone())[keys.ACTION], target)
        loss.backward()
        opt.step()
        losses.append(loss.item())
    assert losses[-1] < 0.4 * losses[0], losses


def test_lifted_positions_read_the_backbones_own_grid():
    """A centre at a face corner gets exactly that corner's pretrained pos_embed row."""
    policy = build(tiny_cfg(num_planes=1))
    vit = policy.encoder.lifted_vit
    pos = vit.backbone.pos_embed[0]  # row 0 is the class token's; then 7 x 7 row-major
    centres = torch.tensor([[[-1.0, 0.2, 1.0], [1.0, -0.4, -1.0], [0.0, 0.9, 0.0]]])
    with torch.no_grad():
        pe = vit.positional_embedding(centres)[0]
    torch.testing.assert_close(pe[0], pos[1])  # front face top-left cell
    torch.testing.assert_close(pe[1], pos[49])  # bottom-right cell
    torch.testing.assert_close(pe[2], pos[1 + 3 * 7 + 3])  # centre cell


@pytest.mark.mujoco
def test_policy_rolls_out_in_metaworld_without_intermediates():
    from lift3d_rl.envs import make_metaworld_env
    from lift3d_rl.models import make_policy_for_env

    env = make_metaworld_env("button-press", num_points=1024, image_size=128, seed=0)
    torch.manual_seed(0)
    policy = make_policy_for_env(PolicyConfig(), EnvConfig(image_size=128), env).eval()
    with torch.no_grad():
        rollout = env.rollout(3, policy)
    assert rollout[keys.ACTION].shape == (3, 4)
    assert "policy" not in rollout.keys() and "policy" not in rollout["next"].keys()
    env.close()
