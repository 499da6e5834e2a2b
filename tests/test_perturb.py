"""Perturbed evaluation: each factor changes what it should, checked against the simulator."""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np
import pytest
import torch
from tensordict import TensorDict

from lift3d_rl import keys
from lift3d_rl.cameras import backproject
from lift3d_rl.config import (
    CameraShiftConfig,
    DepthNoiseConfig,
    DistractorConfig,
    EnvConfig,
    EvalConfig,
    LayoutConfig,
    LightingConfig,
    PerturbConfig,
)
from lift3d_rl.envs import (
    DepthToPointCloud,
    camera_from_mujoco,
    make_env,
    make_raw_metaworld,
    unwrap_metaworld,
)
from lift3d_rl.envs.metaworld import METAWORLD_TASKS
from lift3d_rl.envs.perturb import (
    DepthNoise,
    ScenePerturbation,
    active_factors,
    add_depth_noise,
    describe,
    orbit,
    perturb_env,
)
from lift3d_rl.envs.perturb.distractors import (
    add_distractor_slots,
    distractor_geoms,
    place_distractors,
)
from lift3d_rl.envs.perturb.layout import widen_reset_space
from lift3d_rl.envs.perturb.scene import SceneFacts

pytestmark = pytest.mark.mujoco

SHIFT = CameraShiftConfig(azimuth=[12.0, 12.0], elevation=[6.0, 6.0], distance=[0.1, 0.1])


def _nearest(points, target) -> float:
    target = torch.as_tensor(np.asarray(target), dtype=torch.float32)
    return (points - target).norm(dim=-1).min().item()


def _scene(env) -> ScenePerturbation:
    return next(t for t in env.transform if isinstance(t, ScenePerturbation))


def _perturbed(cfg: EnvConfig, perturb: PerturbConfig, seed: int = 0):
    return perturb_env(make_env(cfg, seed=seed), perturb, cfg)


# --- camera --------------------------------------------------------------------------
def test_orbit_keeps_the_target_on_the_axis_and_moves_by_the_offsets():
    pos = np.array([-1.1, -0.4, 0.6])
    forward = np.array([1.0, 1.0, -0.5]) / 1.5
    right = np.cross(forward, [0, 0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    rot = np.stack([right, up, -forward], axis=1)
    shift = orbit(pos, rot, [0, 0.6, 0.2], 20.0, 10.0, 0.2)
    new_pos, new_rot = shift.apply(pos, rot)
    v, w = pos - shift.target, new_pos - shift.target
    assert np.linalg.norm(w) == pytest.approx(np.linalg.norm(v) + 0.2)
    az = np.degrees(np.arctan2(w[1], w[0]) - np.arctan2(v[1], v[0]))
    el = np.degrees(np.arcsin(w[2] / np.linalg.norm(w)) - np.arcsin(v[2] / np.linalg.norm(v)))
    assert az == pytest.approx(20.0) and el == pytest.approx(10.0)
    # the target stays on the optical axis (-z of the rotation)
    axis = -new_rot[:, 2]
    np.testing.assert_allclose(np.cross(axis, shift.target - new_pos), 0, atol=1e-9)
    np.testing.assert_allclose(new_rot.T @ new_rot, np.eye(3), atol=1e-12)


@pytest.mark.parametrize("camera", ["corner", "corner2"])
def test_moved_camera_cloud_matches_the_simulator_bodies(camera):
    cfg = EnvConfig(task="assembly", camera=camera, keep_depth=True)
    env = _perturbed(cfg, PerturbConfig(camera=SHIFT))
    plain = make_env(cfg, seed=0)
    td, ref = env.reset(seed=3), plain.reset(seed=3)
    raw = unwrap_metaworld(env)
    cam = mujoco.mj_name2id(raw.model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
    shift = _scene(env).last["camera"]
    assert shift.offset == pytest.approx((12.0, 6.0, 0.1))
    moved = shift.apply(unwrap_metaworld(plain).data.cam_xpos[cam],
                        unwrap_metaworld(plain).data.cam_xmat[cam].reshape(3, 3))
    np.testing.assert_allclose(raw.data.cam_xpos[cam], moved[0], atol=1e-6)  # really moved
    assert not torch.equal(td[keys.DEPTH], ref[keys.DEPTH])
    cloud = td[keys.POINT_CLOUD]
    assert torch.isfinite(cloud).all() and td[keys.NUM_VALID_POINTS].item() >= cfg.num_points
    # same world frame: the task bodies are where the simulator has them
    for obj in raw._get_pos_objects().reshape(-1, 3):
        assert _nearest(cloud, obj) < 0.025
    pads = [raw.get_body_com("leftpad"), raw.get_body_com("rightpad")]
    assert min(_nearest(cloud, p) for p in pads) < 0.02
    # the table top still back-projects to z = 0
    dense = backproject(td[keys.DEPTH].numpy(),
                        camera_from_mujoco(raw.model, raw.data, camera, 224, 224))
    dense = dense[~np.isnan(dense).any(-1)]
    table = (np.abs(dense[:, 0]) < 0.4) & (dense[:, 1] > 0.4) & (dense[:, 1] < 0.85) & (
        np.abs(dense[:, 2]) < 0.05)
    assert (np.abs(dense[table, 2]) < 0.002).mean() > 0.9
    env.close()
    plain.close()


def test_a_fused_rig_moves_and_noises_each_camera_on_its_own():
    cfg = EnvConfig(task="assembly", camera=["corner", "corner2"])
    ranged = CameraShiftConfig(azimuth=[-15, 15], elevation=[-10, 10], distance=[-0.1, 0.1])
    env = _perturbed(cfg, PerturbConfig(camera=ranged, noise=DepthNoiseConfig(sigma=0.002)))
    plain = make_env(cfg, seed=0)
    td, _ = env.reset(seed=3), plain.reset(seed=3)
    raw, ref = unwrap_metaworld(env), unwrap_metaworld(plain)
    shifts = _scene(env).last["cameras"]
    assert list(shifts) == ["corner", "corner2"]
    assert shifts["corner"].offset != shifts["corner2"].offset  # one draw per camera
    assert _scene(env).last["camera"] is shifts["corner"]
    for name, shift in shifts.items():
        cam = mujoco.mj_name2id(raw.model, mujoco.mjtObj.mjOBJ_CAMERA, name)
        moved = shift.apply(ref.data.cam_xpos[cam], ref.data.cam_xmat[cam].reshape(3, 3))
        np.testing.assert_allclose(raw.data.cam_xpos[cam], moved[0], atol=1e-6)
    for obj in raw._get_pos_objects().reshape(-1, 3):  # the fused cloud: still world frame
        assert _nearest(td[keys.POINT_CLOUD], obj) < 0.025
    noises = [t for t in env.transform if isinstance(t, DepthNoise)]
    assert [t.depth_key for t in noises] == [keys.DEPTH, f"{keys.DEPTH}_corner2"]
    assert noises[0].rng.random() != noises[1].rng.random()  # each camera its own noise
    env.close()
    # calibration error: every camera back-projects with its own unmoved pose
    env = _perturbed(cfg, PerturbConfig(camera=dataclasses.replace(ranged, pose="nominal")))
    clouds = [t for t in env.transform if isinstance(t, DepthToPointCloud)]
    assert len(clouds) == 2
    for t, name in zip(clouds, ("corner", "corner2"), strict=True):
        cam = mujoco.mj_name2id(ref.model, mujoco.mjtObj.mjOBJ_CAMERA, name)
        np.testing.assert_allclose(t.camera.position, ref.data.cam_xpos[cam], atol=1e-6)
    env.close()
    plain.close()


def test_nominal_pose_cloud_is_shifted_by_the_known_offset():
    cfg = EnvConfig(task="assembly", camera="corner", keep_depth=True)
    env = _perturbed(cfg, PerturbConfig(camera=dataclasses.replace(SHIFT, pose="nominal")))
    td = env.reset(seed=3)
    raw = unwrap_metaworld(env)
    shift = _scene(env).last["camera"]
    plain = make_env(cfg, seed=0)
    plain.reset(seed=3)
    cam = mujoco.mj_name2id(raw.model, mujoco.mjtObj.mjOBJ_CAMERA, "corner")
    centre = unwrap_metaworld(plain).data.cam_xpos[cam].copy()
    cloud = td[keys.POINT_CLOUD]
    for obj in raw._get_pos_objects().reshape(-1, 3):
        expected = shift.nominal_from_true(obj, centre)
        assert np.linalg.norm(expected - obj) > 0.04  # a real shift ...
        assert _nearest(cloud, expected) < 0.025  # ... by exactly the known transform
        assert _nearest(cloud, obj) > 0.02
    # per pixel: nominal back-projection == the transform of the true back-projection
    true_cam = camera_from_mujoco(raw.model, raw.data, "corner", 224, 224)
    nominal_cam = camera_from_mujoco(unwrap_metaworld(plain).model,
                                     unwrap_metaworld(plain).data, "corner", 224, 224)
    depth = td[keys.DEPTH].numpy()
    p_true, p_nom = backproject(depth, true_cam), backproject(depth, nominal_cam)
    ok = ~np.isnan(p_true).any(-1)
    np.testing.assert_allclose(p_nom[ok], shift.nominal_from_true(p_true[ok], centre),
                               atol=2e-4)
    env.close()
    plain.close()


def test_sampled_offsets_are_seeded_per_episode_and_in_range(tiny_env_cfg):
    ranges = CameraShiftConfig(azimuth=[-15, 15], elevation=[-10, 5], distance=[-0.1, 0.1])
    env = _perturbed(tiny_env_cfg, PerturbConfig(camera=ranges, seed=4))
    other = _perturbed(tiny_env_cfg, PerturbConfig(camera=ranges, seed=4))
    offsets = {}
    for s in (1, 2, 3, 1):
        a = env.reset(seed=s)
        offsets.setdefault(s, []).append(_scene(env).last["camera"].offset)
        b = other.reset(seed=s)
        assert torch.equal(a[keys.POINT_CLOUD], b[keys.POINT_CLOUD])
    assert offsets[1][0] == offsets[1][1]
    assert len({offsets[s][0] for s in (1, 2, 3)}) == 3
    for az, el, d in (o[0] for o in offsets.values()):
        assert -15 <= az <= 15 and -10 <= el <= 5 and -0.1 <= d <= 0.1
    env.close()
    other.close()


def test_camera_and_factor_errors(tiny_env_cfg):
    with pytest.raises(ValueError, match="world-fixed camera"):
        _perturbed(dataclasses.replace(tiny_env_cfg, camera="gripperPOV"),
                   PerturbConfig(camera=SHIFT)).reset(seed=0)
    with pytest.raises(ValueError, match="'true' or 'nominal'"):
        _perturbed(tiny_env_cfg, PerturbConfig(camera=dataclasses.replace(SHIFT, pose="x")))
    with pytest.raises(ValueError, match="realsense"):
        _perturbed(tiny_env_cfg, PerturbConfig(noise=DepthNoiseConfig(preset="kinect")))
    with pytest.raises(ValueError, match=r"\[low, high\]"):
        _perturbed(tiny_env_cfg, PerturbConfig(camera=CameraShiftConfig(azimuth=[5, -5])))
    with pytest.raises(ValueError, match="one of"):
        _perturbed(tiny_env_cfg, PerturbConfig(lighting=LightingConfig(table="marble")))


# --- depth noise ---------------------------------------------------------------------
def test_noise_statistics_match_the_parameters():
    rng = np.random.default_rng(0)
    cfg = DepthNoiseConfig(sigma=0.002, sigma_per_m2=0.003)
    for d in (1.0, 2.0):
        out = add_depth_noise(np.full((300, 300), d, np.float32), cfg, rng)
        assert out.mean() == pytest.approx(d, abs=2e-4)
        assert out.std() == pytest.approx(0.002 + 0.003 * d**2, rel=0.03)
    holes = add_depth_noise(np.ones((300, 300), np.float32), DepthNoiseConfig(holes=0.1), rng)
    assert (holes == 0).mean() == pytest.approx(0.1, abs=0.005)
    assert ((holes == 0) | (holes == 1)).all()
    q = add_depth_noise(np.full((50, 50), 0.1234, np.float32),
                        DepthNoiseConfig(sigma=0.01, quantization=0.005), rng)
    np.testing.assert_allclose(q / 0.005, np.round(q / 0.005), atol=1e-3)
    step = np.ones((20, 20), np.float32)
    step[:, 10:] = 2.0
    step[0, 0] = 100.0  # background beyond MAX_RANGE is left alone
    edges = add_depth_noise(step, DepthNoiseConfig(edge_dropout=1.0, edge_threshold=0.5), rng)
    zero = edges == 0
    assert zero[2:, 9:11].all() and zero[2:, :9].sum() + zero[2:, 11:].sum() == 0
    assert edges[0, 0] == 100.0


def test_depth_noise_transform_is_seeded_per_episode(tiny_env_cfg):
    cfg = dataclasses.replace(tiny_env_cfg, keep_depth=True)
    perturb = PerturbConfig(noise=DepthNoiseConfig(preset="realsense"))
    env_a, env_b = _perturbed(cfg, perturb), _perturbed(cfg, perturb)
    plain = make_env(cfg)
    a, b, c = env_a.reset(seed=5), env_b.reset(seed=5), plain.reset(seed=5)
    assert torch.equal(a[keys.DEPTH], b[keys.DEPTH]) and not torch.equal(a[keys.DEPTH],
                                                                         c[keys.DEPTH])
    near = c[keys.DEPTH] < 10
    assert (a[keys.DEPTH][near] == 0).any()  # holes and edge dropout
    other = env_a.reset(seed=6)
    assert not torch.equal((other[keys.DEPTH] - plain.reset(seed=6)[keys.DEPTH]),
                           a[keys.DEPTH] - c[keys.DEPTH])
    t = DepthNoise(DepthNoiseConfig(quantization=0.01))
    out = t(TensorDict({keys.DEPTH: torch.full((2, 3, 3), 0.123)}, [2]))[keys.DEPTH]
    assert torch.allclose(out, torch.full((2, 3, 3), 0.12))
    for e in (env_a, env_b, plain):
        e.close()


# --- lighting ------------------------------------------------------------------------
@pytest.mark.parametrize("task", ["button-press", "drawer-open"])
def test_lighting_changes_rgb_and_leaves_depth_clouds_bit_identical(tiny_env_cfg, task):
    # drawer-open moves its drawer at the end of its reset: the plain env's first frame
    # must already show it where the lighting env's own position update does
    cfg = dataclasses.replace(tiny_env_cfg, task=task, keep_depth=True, render_rgb=True)
    light = LightingConfig(intensity=[0.3, 0.6], color=0.3, direction=40, table="texture",
                           background="color")
    env, plain = _perturbed(cfg, PerturbConfig(lighting=light)), make_env(cfg)
    for seed in (0, 1):
        a, b = env.reset(seed=seed), plain.reset(seed=seed)
        assert torch.equal(a[keys.DEPTH], b[keys.DEPTH])
        assert torch.equal(a[keys.POINT_CLOUD], b[keys.POINT_CLOUD])
        assert (a[keys.PIXELS].float() - b[keys.PIXELS].float()).abs().mean() > 5
        torch.manual_seed(seed)
        a2 = env.rand_step(a)
        torch.manual_seed(seed)
        b2 = plain.rand_step(b)
        assert torch.equal(a2["next", keys.POINT_CLOUD], b2["next", keys.POINT_CLOUD])
    env.close()
    plain.close()


# --- distractors ---------------------------------------------------------------------
# drawer-open: moved at reset; pick-out-of-hole: a raised plate over the table; hand-insert:
# a raised table with a hole and no retaining wall
@pytest.mark.parametrize("task", ["pick-place", "drawer-open", "pick-out-of-hole",
                                  "hand-insert"])
def test_distractors_appear_in_the_cloud_and_never_overlap_task_objects(task):
    cfg = EnvConfig(task=task, camera="corner", image_size=128, num_points=512,
                    keep_depth=True)
    env = _perturbed(cfg, PerturbConfig(distractors=DistractorConfig(count=3)))
    plain = make_env(cfg)
    seen = 0
    for seed in range(4):
        td, ref = env.reset(seed=seed), plain.reset(seed=seed)
        torch.testing.assert_close(td[keys.PRIVILEGED_STATE], ref[keys.PRIVILEGED_STATE])
        raw = unwrap_metaworld(env)
        model, data = raw.model, raw.data
        records = _scene(env).last["distractors"]
        assert len(records) == 3 and all(r["placed"] for r in records)
        dense = torch.from_numpy(backproject(
            td[keys.DEPTH].numpy(), camera_from_mujoco(model, data, "corner", 128, 128)))
        dense = dense[torch.isfinite(dense).all(-1)]
        keep_out, support, table = (_scene(env)._nominal[k]
                                    for k in ("keep_out", "support", "table"))
        for g, rec in zip(distractor_geoms(model), records, strict=True):
            np.testing.assert_allclose(data.geom_xpos[g], rec["pos"], atol=1e-9)
            # it stands on a support surface: straight down from its centre, past its own
            # bottom, the first thing met is the table (or a plate) at support_z
            hit = np.zeros(1, np.int32)
            down = mujoco.mj_ray(model, data, np.asarray(rec["pos"], np.float64),
                                 np.array([0.0, 0.0, -1.0]), None, 1,
                                 int(model.geom_bodyid[g]), hit)
            assert int(hit[0]) in set(support) | set(table)
            assert rec["pos"][2] - down == pytest.approx(rec["support_z"], abs=1e-6)
            assert rec["support_z"] >= -1e-3  # on the table top or above: never in a hole
            seen += _nearest(dense, rec["pos"]) < max(rec["size"]) + 0.03
            for other in keep_out:  # the task objects and the robot
                dist = mujoco.mj_geomDistance(model, data, g, other, 1.0, None)
                assert dist > 0, mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, other)
        # the distractors show in the policy's cloud: some points lie on them
        cloud = td[keys.POINT_CLOUD]
        assert any(_nearest(cloud, r["pos"]) < max(r["size"]) + 0.02 for r in records)
    assert seen >= 10  # of 12 (one may hide behind the robot)
    env.close()
    plain.close()


@pytest.mark.slow
def test_every_factor_runs_on_every_metaworld_task():
    """All factors at once on each of the 50 scenes: builds, resets, steps, places every
    distractor (the scenes differ: raised plates, tables with holes, missing walls)."""
    perturb = PerturbConfig(camera=SHIFT, noise=DepthNoiseConfig(preset="realsense"),
                            lighting=LightingConfig(intensity=[0.5, 1.5], table="texture",
                                                    background="color"),
                            distractors=DistractorConfig(count=3), layout=LayoutConfig(factor=1.5))
    unplaced = {}
    for task in METAWORLD_TASKS:
        cfg = EnvConfig(task=task, image_size=48, num_points=64, max_episode_steps=2)
        env = _perturbed(cfg, perturb)
        for seed in (0, 1):
            td = env.rand_step(env.reset(seed=seed))
            assert torch.isfinite(td["next", keys.POINT_CLOUD]).all()
            missing = sum(not r["placed"] for r in _scene(env).last["distractors"])
            if missing:
                unplaced[(task, seed)] = missing
        env.close()
    assert not unplaced


def _expert_rollout(raw, task: str, seed: int, steps: int = 150):
    from metaworld.policies import ENV_POLICY_MAP

    policy = ENV_POLICY_MAP[f"{task}-v3"]()
    raw.seed(seed)
    obs, _ = raw.reset()
    observations, success = [obs], False
    for _ in range(steps):
        obs, _, _, _, info = raw.step(np.clip(policy.get_action(obs), -1, 1))
        observations.append(obs)
        success |= bool(info["success"])
    return np.stack(observations), success


@pytest.mark.parametrize("task", ["pick-place", "drawer-open"])
def test_distractors_leave_physics_success_check_and_expert_success_unchanged(task):
    plain, edited = make_raw_metaworld(task, seed=0), make_raw_metaworld(task, seed=0)
    bodies = add_distractor_slots(edited, 3)
    facts = SceneFacts.of_suite("metaworld")
    rates = []
    for seed in range(3):
        edited.seed(seed)
        edited.reset()
        place_distractors(edited.model, edited.data, bodies, np.random.default_rng(seed),
                          region=(facts.table_low, facts.table_high), table_z=0.0,
                          size=(0.02, 0.05), clearance=0.05, keep_out=[])
        a, ok_a = _expert_rollout(plain, task, seed)
        b, ok_b = _expert_rollout(edited, task, seed)
        np.testing.assert_array_equal(a, b)  # bit-identical physics and observations
        assert ok_a == ok_b
        rates.append(ok_a)
    assert sum(rates) >= 2  # the expert does solve the task here
    plain.close()
    edited.close()


# --- layouts -------------------------------------------------------------------------
@pytest.mark.parametrize("task", ["pick-place", "push", "button-press"])
def test_wider_layouts_stay_on_the_table_and_are_wider(task):
    facts = SceneFacts.of_suite("metaworld")
    raw = make_raw_metaworld(task, seed=0)
    nominal = raw._random_reset_space.low.copy(), raw._random_reset_space.high.copy()
    low, high = widen_reset_space(raw, 3.0, facts.table_low, facts.table_high)
    for axis in (0, 1):
        sl = slice(axis, None, 3)
        assert (low[sl] >= min(facts.table_low[axis], nominal[0][sl].min()) - 1e-9).all()
        assert (high[sl] <= max(facts.table_high[axis], nominal[1][sl].max()) + 1e-9).all()
    assert ((high - low) >= (nominal[1] - nominal[0]) - 1e-12).all()
    assert ((high - low) > (nominal[1] - nominal[0]) + 1e-6).any()
    np.testing.assert_array_equal(low[2::3], nominal[0][2::3])  # heights unchanged
    objs = []
    for seed in range(20):
        raw.seed(seed)
        raw.reset()
        obj = np.array(raw._get_pos_objects()).reshape(-1, 3)[0]
        objs.append(obj)
        for p in (obj, raw._target_pos):
            assert facts.table_low[0] - 0.05 <= p[0] <= facts.table_high[0] + 0.05
            assert facts.table_low[1] - 0.05 <= p[1] <= facts.table_high[1] + 0.05
    spread = np.ptp(np.stack(objs)[:, :2], axis=0)
    assert (spread > (nominal[1] - nominal[0])[:2] + 1e-3).any()
    with pytest.raises(ValueError, match=">= 1"):
        widen_reset_space(raw, 0.5, facts.table_low, facts.table_high)
    raw.close()


# --- evaluation ----------------------------------------------------------------------
def test_evaluation_records_the_perturbation_and_is_reproducible(tiny_env_cfg):
    from tensordict.nn import TensorDictModule

    from lift3d_rl.training.evaluate import evaluate

    cfg = dataclasses.replace(tiny_env_cfg, max_episode_steps=5)
    policy = TensorDictModule(lambda s: torch.zeros(*s.shape[:-1], 4), [keys.ROBOT_STATE],
                              [keys.ACTION])
    perturb = PerturbConfig(noise=DepthNoiseConfig(preset="realsense"),
                            distractors=DistractorConfig(count=2), seed=3)
    out = evaluate(policy, cfg, EvalConfig(episodes=2, perturb=perturb, num_envs=2))
    assert out["perturbation"]["factor"] == "noise+distractors"
    assert out["perturbation"]["config"]["seed"] == 3
    assert "perturbation" not in evaluate(policy, cfg, EvalConfig(episodes=1))
    assert active_factors(PerturbConfig()) == [] and describe(PerturbConfig())["factor"] == (
        "original")
    assert active_factors(PerturbConfig(layout=LayoutConfig(factor=2))) == ["layout"]


# --- Adroit --------------------------------------------------------------------------
def test_adroit_distractors_keep_its_physics_and_layouts_are_refused():
    cfg = EnvConfig(suite="adroit", task="door", image_size=32, num_points=64,
                    max_episode_steps=30)
    perturb = PerturbConfig(distractors=DistractorConfig(count=2),
                            camera=CameraShiftConfig(azimuth=[8, 8]),
                            noise=DepthNoiseConfig(preset="realsense"))
    env, plain = _perturbed(cfg, perturb), make_env(cfg)
    a, b = env.reset(seed=2), plain.reset(seed=2)
    assert all(r["placed"] for r in _scene(env).last["distractors"])
    torch.manual_seed(0)
    actions = torch.rand(20, *plain.action_spec.shape) * 2 - 1
    for action in actions:  # the same physics, step by step
        a = env.step(a.set(keys.ACTION, action))["next"]
        b = plain.step(b.set(keys.ACTION, action))["next"]
        assert torch.equal(a[keys.PRIVILEGED_STATE], b[keys.PRIVILEGED_STATE])
    env.close()
    plain.close()
    with pytest.raises(ValueError, match="MetaWorld's reset box"):
        _perturbed(cfg, PerturbConfig(layout=LayoutConfig(factor=2)))


def test_bad_options_are_reported_before_any_rollout():
    from lift3d_rl.training.checks import eval_problems

    bad = PerturbConfig(camera=CameraShiftConfig(azimuth=[5, -5], pose="calibrated"),
                        noise=DepthNoiseConfig(holes=2.0),
                        lighting=LightingConfig(intensity=[-1, 1], table="wood"),
                        distractors=DistractorConfig(count=-1, size=[0.05, 0.01]),
                        layout=LayoutConfig(factor=0.5))
    text = "\n".join(eval_problems(EvalConfig(perturb=bad)))
    for field in ("camera.azimuth", "camera.pose", "noise.holes", "lighting.intensity",
                  "lighting.table", "distractors.count", "distractors.size", "layout.factor"):
        assert f"eval.perturb.{field}" in text, field
    assert eval_problems(EvalConfig()) == []
