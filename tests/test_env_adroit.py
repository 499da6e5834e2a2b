"""Adroit point-cloud envs (gymnasium-robotics) checked against the simulator's own state."""

from __future__ import annotations

import functools
import warnings

import mujoco
import numpy as np
import pytest
import torch
from torchrl.envs import SerialEnv
from torchrl.envs.utils import check_env_specs

from lift3d_rl import keys
from lift3d_rl.cameras import backproject
from lift3d_rl.config import EnvConfig
from lift3d_rl.envs import (
    ADROIT_TASKS,
    camera_from_mujoco,
    load_benchmark,
    make_adroit_env,
)
from lift3d_rl.envs.adroit import (
    adroit_cameras,
    adroit_crop_box,
    load_adroit_benchmark,
    unwrap_adroit,
)
from lift3d_rl.envs.suite import resolve_env_config

pytestmark = pytest.mark.mujoco

# Hand joints as named in the models; door's forearm slide ARTz is not in its observation.
_ARM_HAND_PREFIXES = ("ART", "ARR", "WR", "FF", "MF", "RF", "LF", "TH")
_FINGERTIP_SITES = ("S_fftip", "S_mftip", "S_rftip", "S_lftip", "S_thtip")
_DISTAL_BODIES = ("ffdistal", "mfdistal", "rfdistal", "lfdistal", "thdistal")
# (kind, name, tolerance in m): tolerance = the visible surface's distance from the named
# position (geom radius; the relocate target is a translucent 7 cm sphere) + 1.5-2 cm.
_OBJECTS = {
    "door": [("site", "S_handle", 0.03)],  # on the door handle (radius 2 cm)
    "hammer": [("geom", "head", 0.035), ("body", "nail_board", 0.03)],
    "pen": [("geom", "pen", 0.03), ("body", "target", 0.03)],
    "relocate": [("geom", "sphere", 0.05), ("site", "target", 0.085)],
}


def _nearest(points: torch.Tensor, target) -> float:
    target = torch.as_tensor(np.asarray(target), dtype=torch.float32)
    return (points - target).norm(dim=-1).min().item()


def _position(model, data, kind: str, name: str) -> np.ndarray:
    obj = {"site": mujoco.mjtObj.mjOBJ_SITE, "body": mujoco.mjtObj.mjOBJ_BODY,
           "geom": mujoco.mjtObj.mjOBJ_GEOM}[kind]  # fmt: skip
    idx = mujoco.mj_name2id(model, obj, name)
    assert idx >= 0, f"no {kind} {name!r} in the model"
    return {"site": data.site_xpos, "body": data.xpos, "geom": data.geom_xpos}[kind][idx]


def _check_cloud(env, td, task: str, num_points: int, *, at_reset: bool) -> None:
    raw = unwrap_adroit(env)
    model, data = raw.model, raw.data
    cloud = td[keys.POINT_CLOUD]
    assert cloud.shape == (num_points, 3) and cloud.dtype == torch.float32
    assert torch.isfinite(cloud).all()
    low, high = (torch.tensor(c) for c in adroit_crop_box(task))
    assert ((cloud >= low) & (cloud <= high)).all(), "points outside the crop box"
    assert (cloud[:, 2] > 0.004).all(), "table-plane or floor points survived"
    # The hand: the palm is always seen; fingers may curl out of view after random actions.
    assert _nearest(cloud, _position(model, data, "body", "palm")) < 0.015
    tips = [_nearest(cloud, _position(model, data, "site", s)) for s in _FINGERTIP_SITES]
    distal = [_nearest(cloud, _position(model, data, "body", b)) for b in _DISTAL_BODIES]
    assert min(tips + distal) < 0.02  # tip pads face away from the camera when curled
    if at_reset:  # the open hand at its initial pose: most fingertips are visible
        assert sum(t < 0.02 for t in tips) >= 3, tips
    near = [_nearest(cloud, _position(model, data, k, n)) < tol for k, n, tol in _OBJECTS[task]]
    # After random actions the hand may hide one of two objects (e.g. the nail board).
    assert all(near) if at_reset else any(near), (task, _OBJECTS[task], near)
    # robot_state = the arm + hand joint angles of the simulator, by joint name.
    names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j) for j in range(model.njnt)]
    joints = [
        n for n in names
        if n.startswith(_ARM_HAND_PREFIXES) and not (task == "door" and n == "ARTz")
    ]  # fmt: skip
    qpos = [data.qpos[model.jnt_qposadr[names.index(n)]] for n in joints]
    np.testing.assert_allclose(td[keys.ROBOT_STATE].numpy(), qpos, atol=1e-5)
    indices = resolve_env_config(EnvConfig(suite="adroit", task=task)).robot_state_indices
    assert td[keys.ROBOT_STATE].shape == (len(indices),) == (len(joints),)


@pytest.mark.parametrize("task", ADROIT_TASKS)
def test_cloud_geometry_matches_the_simulator_on_reset_and_after_steps(task):
    env = make_adroit_env(task, seed=0, num_points=512, image_size=128)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # pen/hammer/relocate pad at 128^2
        td = env.reset(seed=1)
        _check_cloud(env, td, task, 512, at_reset=True)
        assert 300 <= td[keys.NUM_VALID_POINTS].item()
        torch.manual_seed(0)
        for _ in range(5):
            td = env.rand_step(td)["next"]
        _check_cloud(env, td, task, 512, at_reset=False)
    env.close()


def test_door_specs_point_count_and_world_frame_table_plane():
    env = make_adroit_env("door", seed=0, keep_depth=True, num_points=512, image_size=128)
    check_env_specs(env)
    td = env.reset(seed=2)
    assert td[keys.NUM_VALID_POINTS].item() >= 2500  # 512 distinct points, no padding
    assert len(torch.unique(td[keys.POINT_CLOUD], dim=0)) == 512
    assert td[keys.ROBOT_STATE].dtype == torch.float32 and td[keys.PRIVILEGED_STATE].shape == (39,)
    # Without the crop, the table top back-projects to the plane z = 0 and the floor to -1.
    raw = unwrap_adroit(env)
    cam = camera_from_mujoco(raw.model, raw.data, "vil_camera", 128, 128)
    dense = backproject(td[keys.DEPTH].numpy(), cam)
    dense = dense[~np.isnan(dense).any(-1)]
    x, y, z = dense.T
    on_table = (np.abs(x) < 0.4) & (np.abs(y) < 0.4) & (np.abs(z) < 0.05)
    assert on_table.sum() > 1000 and (np.abs(z[on_table]) < 0.002).mean() > 0.95
    assert (np.abs(z + 1.0) < 0.01).sum() > 1000  # the ground plane at z = -1
    env.close()


def test_seeded_resets_repeat_the_initial_state_and_differ_across_seeds():
    for task in ("door", "pen"):  # door: frame position; pen: target orientation
        env_a = make_adroit_env(task, seed=0, num_points=128, image_size=64)
        env_b = make_adroit_env(task, seed=99, num_points=128, image_size=64)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            a, b = env_a.reset(seed=7), env_b.reset(seed=7)
            c = env_a.reset(seed=8)
            a2 = env_a.reset(seed=7)
        for other in (b, a2):
            assert torch.equal(a[keys.PRIVILEGED_STATE], other[keys.PRIVILEGED_STATE])
            assert torch.equal(a[keys.POINT_CLOUD], other[keys.POINT_CLOUD])
        assert not torch.allclose(a[keys.PRIVILEGED_STATE], c[keys.PRIVILEGED_STATE])
        assert not torch.allclose(a[keys.POINT_CLOUD], c[keys.POINT_CLOUD])
        env_a.close()
        env_b.close()
    # The construction seed fixes the following unseeded resets; they differ from each other.
    raws = []
    for _ in range(2):
        env = make_adroit_env("relocate", seed=3, num_points=64, image_size=48)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            raws.append([env.reset()[keys.PRIVILEGED_STATE] for _ in range(2)])
        env.close()
    assert torch.equal(raws[0][0], raws[1][0]) and torch.equal(raws[0][1], raws[1][1])
    assert not torch.allclose(raws[0][0], raws[0][1])


def test_serial_env_of_two_renders_each_workers_own_scene():
    make = functools.partial(make_adroit_env, "door", num_points=128, image_size=64)
    serial = SerialEnv(2, [functools.partial(make, seed=0), functools.partial(make, seed=1)])
    out = serial.reset(list_of_kwargs=[{"seed": 5}, {"seed": 6}])
    single = make(seed=0)
    for i, seed in enumerate((5, 6)):
        ref = single.reset(seed=seed)
        torch.testing.assert_close(out[i][keys.POINT_CLOUD], ref[keys.POINT_CLOUD])
        torch.testing.assert_close(out[i][keys.PRIVILEGED_STATE], ref[keys.PRIVILEGED_STATE])
    single.close()
    serial.close()


def test_success_is_read_every_step_as_bool():
    env = make_adroit_env("door", seed=0, num_points=64, image_size=48, max_episode_steps=4)
    rollout = env.rollout(4, tensordict=env.reset(seed=0))
    success = rollout["next", keys.SUCCESS]
    assert success.shape == (4, 1) and success.dtype == torch.bool and not success.any()
    assert rollout["next", "truncated"][-1].item() and rollout[keys.STEP][-1].item() == 3
    # Swing the door open in the simulator: door reports numpy.bool_ success, read as True.
    raw = unwrap_adroit(env)
    td = env.reset(seed=0)
    qpos, qvel = raw.data.qpos.copy(), raw.data.qvel.copy()
    qpos[raw.door_hinge_addrs] = 1.5  # > 1.35 rad, the task's success threshold
    raw.set_state(qpos, qvel * 0)
    td = env.step(td.set(keys.ACTION, torch.zeros(28)))
    assert td["next", keys.SUCCESS].item() is True
    env.close()


def test_unknown_task_and_camera_list_the_valid_names_and_pen_has_extra_views():
    with pytest.raises(ValueError, match="relocate"):
        make_adroit_env("drawer-open")
    with pytest.raises(ValueError, match="vil_camera"):
        make_adroit_env("door", camera="top")
    with pytest.raises(ValueError, match="fixed"):
        make_adroit_env("hammer", camera="view_1")  # only pen has the view_* cameras
    with pytest.raises(ValueError, match="both crop_low and crop_high"):
        make_adroit_env("door", crop_low=[0, 0, 0])
    env = make_adroit_env("pen", camera="view_1", num_points=64, image_size=48)
    assert adroit_cameras(env) == ["fixed", "vil_camera"] + [f"view_{i}" for i in range(1, 6)]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        assert env.reset(seed=0)[keys.POINT_CLOUD].shape == (64, 3)
    env.close()
    serial = SerialEnv(1, functools.partial(make_adroit_env, "door", image_size=48))
    with pytest.raises(TypeError, match="make_adroit_env"):
        unwrap_adroit(serial)
    serial.close(raise_if_closed=False)  # never started


def test_benchmark_yaml_has_a_valid_crop_box_horizon_and_state_per_task():
    bench = load_adroit_benchmark()
    assert bench == load_benchmark("adroit")
    assert bench["name"] == "adroit" and bench["tasks"] == list(ADROIT_TASKS)
    assert set(bench["task_env"]) == set(ADROIT_TASKS)
    assert bench["groups"] == {"adroit": ["hammer", "door", "pen"]}  # the paper's Table 6
    for task in ADROIT_TASKS:
        low, high = adroit_crop_box(task)
        assert all(lo < hi for lo, hi in zip(low, high, strict=True))
        assert 0.0 < low[2] <= 0.01  # just above the table top
        cfg = resolve_env_config(EnvConfig(suite="adroit", task=task))
        assert (cfg.crop_low, cfg.crop_high) == (low, high)
        assert cfg.max_episode_steps == (100 if task == "pen" else 200)  # DAPG horizons
        # the arm + hand joints lead the observation: 0..n-1
        assert cfg.robot_state_indices == list(range(len(cfg.robot_state_indices)))
    assert bench["env"] == {"camera": "vil_camera", "image_size": 224, "num_points": 1024}
    assert bench["demos"] == {"source": "D4RL/{task}/expert-v2", "episodes": 100, "steps": 100}
