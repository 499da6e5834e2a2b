"""Training-time point-cloud augmentation and the LayerNorm head."""

from __future__ import annotations

import math

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

from lift3d_rl import keys
from lift3d_rl.config import AugmentConfig, BCConfig, EnvConfig, HeadConfig
from lift3d_rl.envs.transforms.augment import (
    PointDropout,
    PointJitter,
    RandomFPS,
    RandomRigid,
    make_augmentation,
)

CENTRE = (0.0, 0.6, 0.45)


def _batch(b: int = 6, n: int = 64, lead: tuple[int, ...] = ()) -> TensorDict:
    g = torch.Generator().manual_seed(0)
    return TensorDict({
        keys.POINT_CLOUD: torch.rand(b, *lead, n, 3, generator=g),
        keys.ROBOT_STATE: torch.rand(b, *lead, 4, generator=g),
        keys.ACTION: torch.rand(b, *lead, 4, generator=g) * 2 - 1,
    }, [b])


ALL_ON = AugmentConfig(random_fps=48, jitter=0.005, dropout=0.2, rotate=10, translate=0.03,
                       scale=0.1)


@pytest.mark.parametrize("lead", [(), (2,)])
def test_augmentations_keep_shapes_and_are_seeded(lead):
    aug = make_augmentation(ALL_ON, centre=CENTRE, state_positions=[0], action_deltas=[0],
                            seed=3)
    td = _batch(lead=lead)
    a, b = aug.at_step(td.clone(), 7), aug.at_step(td.clone(), 7)
    c = aug.at_step(td.clone(), 8)
    for key in (keys.POINT_CLOUD, keys.ROBOT_STATE, keys.ACTION):
        assert a[key].shape == td[key].shape and a[key].dtype == td[key].dtype
        assert torch.equal(a[key], b[key])
    assert not torch.equal(a[keys.POINT_CLOUD], c[keys.POINT_CLOUD])
    assert not torch.equal(a[keys.POINT_CLOUD], td[keys.POINT_CLOUD])
    # the gripper entry (not a position) is left alone
    assert torch.equal(a[keys.ROBOT_STATE][..., 3], td[keys.ROBOT_STATE][..., 3])
    assert torch.equal(a[keys.ACTION][..., 3], td[keys.ACTION][..., 3])


def test_rigid_moves_cloud_state_and_actions_consistently():
    t = RandomRigid(20.0, 0.05, 0.2, centre=CENTRE, state_positions=[0], action_deltas=[0],
                    seed=1)
    td = _batch(b=5, lead=(3,))
    out = t(td.clone())
    t.reseed(1)
    rot, shift, scale = t.draw(5)
    c = torch.tensor(CENTRE)
    for i in range(5):
        def move(p, i=i):
            return scale[i] * (p - c) @ rot[i].T + c + shift[i]
        torch.testing.assert_close(out[keys.POINT_CLOUD][i], move(td[keys.POINT_CLOUD][i]))
        torch.testing.assert_close(out[keys.ROBOT_STATE][i, :, :3],
                                   move(td[keys.ROBOT_STATE][i, :, :3]))
        # an action delta a from state p leads to p + a; in the moved scene the moved action
        # leads from the moved state to the moved target point
        p, a = td[keys.ROBOT_STATE][i, :, :3], td[keys.ACTION][i, :, :3]
        torch.testing.assert_close(out[keys.ROBOT_STATE][i, :, :3] + out[keys.ACTION][i, :, :3],
                                   move(p + a))
        # rotation about z only, within the range; distances scale by s
        assert abs(math.degrees(math.atan2(rot[i, 1, 0], rot[i, 0, 0]))) <= 20 + 1e-4
        assert rot[i, 2, 2] == 1 and 0.8 <= scale[i] <= 1.2 and shift[i].abs().max() <= 0.05
    d0 = (td[keys.POINT_CLOUD][0, 0, 0] - td[keys.POINT_CLOUD][0, 0, 1]).norm()
    d1 = (out[keys.POINT_CLOUD][0, 0, 0] - out[keys.POINT_CLOUD][0, 0, 1]).norm()
    torch.testing.assert_close(d1, scale[0] * d0)


def test_point_transforms_keep_real_points():
    td = _batch()
    cloud = td[keys.POINT_CLOUD]
    dropped = PointDropout(0.25, seed=0)(td.clone())[keys.POINT_CLOUD]
    fps = RandomFPS(16, seed=0)(td.clone())[keys.POINT_CLOUD]
    for out, distinct in ((dropped, 48), (fps, 16)):
        for i in range(cloud.shape[0]):
            # every output point is one of the input points; only `distinct` of them
            dist = torch.cdist(out[i], cloud[i], compute_mode="donot_use_mm_for_euclid_dist")
            assert dist.min(-1).values.max() == 0
            assert len(torch.unique(out[i], dim=0)) == distinct
    other = RandomFPS(16, seed=1)(td.clone())[keys.POINT_CLOUD]
    assert not torch.equal(fps, other)  # another start, another subset
    jit = PointJitter(0.01, clip=0.015, seed=0)(td.clone())[keys.POINT_CLOUD] - cloud
    assert jit.abs().max() <= 0.015 + 1e-7 and 0.007 < jit.std() < 0.011


def test_augmentation_as_a_replay_buffer_transform():
    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(32), batch_size=8)
    rb.extend(_batch(b=32).clone())
    rb.append_transform(PointJitter(0.01, seed=0))
    rb.append_transform(PointDropout(0.1, seed=0))
    sample = rb.sample()
    assert sample[keys.POINT_CLOUD].shape == (8, 64, 3)


def test_bad_options_are_refused_and_off_is_none():
    assert make_augmentation(AugmentConfig()) is None
    with pytest.raises(ValueError, match="joint space"):
        make_augmentation(AugmentConfig(rotate=5), state_positions=None, action_deltas=None)
    with pytest.raises(ValueError, match="dropout"):
        PointDropout(1.0)
    with pytest.raises(ValueError, match="at most env.num_points"):
        RandomFPS(100)(_batch())


def test_bc_augmentation_reads_the_suites_frame():
    from lift3d_rl.training.augment import bc_augmentation

    cfg = BCConfig(env=EnvConfig(task="reach"), augment=AugmentConfig(rotate=5, jitter=0.01))
    aug = bc_augmentation(cfg, _batch())
    rigid = aug.transforms[-1]
    assert isinstance(rigid, RandomRigid)
    assert rigid.state_positions == [0] and rigid.action_deltas == [0]
    assert torch.allclose(rigid.centre, torch.tensor([0.0, 0.625, 0.4525]))
    adroit = BCConfig(env=EnvConfig(suite="adroit", task="door"),
                      augment=AugmentConfig(rotate=5))
    with pytest.raises(ValueError, match="joint space"):
        bc_augmentation(adroit, _batch())
    assert bc_augmentation(BCConfig(env=EnvConfig(suite="adroit", task="door"),
                                    augment=AugmentConfig(jitter=0.01)), _batch()) is not None
    assert bc_augmentation(BCConfig(), _batch()) is None


def test_layernorm_head_is_batch_independent():
    from lift3d_rl.models.heads import LayerNormMLPHead, build_head

    head = build_head(HeadConfig(name="ln_mlp", hidden=[32]), 16, 4, state_dim=3)
    assert isinstance(head, LayerNormMLPHead)
    x, s = torch.randn(5, 16), torch.randn(5, 3)
    full = head(x, s)
    assert full.shape == (5, 4)
    torch.testing.assert_close(head(x[:1], s[:1]), full[:1])  # no batch statistics
    head.eval()
    torch.testing.assert_close(head(x, s), full)
    assert head(x[0], s[0]).shape == (4,)
    with pytest.raises(ValueError, match="ln_mlp"):
        build_head(HeadConfig(name="ln"), 16, 4)


def test_runs_saved_before_the_options_resume_with_them_off():
    import dataclasses

    from lift3d_rl.config import upgrade_config_dict
    from lift3d_rl.training.resume_checks import check_config_matches

    current = dataclasses.asdict(BCConfig())
    old = dataclasses.asdict(BCConfig())
    del old["augment"], old["eval"]["perturb"]
    check_config_matches(upgrade_config_dict(old), current)
    changed = dataclasses.asdict(BCConfig(augment=AugmentConfig(jitter=0.01)))
    with pytest.raises(Exception, match="augment.jitter"):
        check_config_matches(upgrade_config_dict(old), changed)
