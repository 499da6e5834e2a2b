"""MetaWorld point-cloud envs checked against the simulator's own state."""

from __future__ import annotations

import dataclasses
import functools
import gc
import warnings

import numpy as np
import pytest
import torch
from torchrl.envs import SerialEnv
from torchrl.envs.utils import check_env_specs

from lift3d_rl import keys
from lift3d_rl.cameras import backproject
from lift3d_rl.config import EnvConfig
from lift3d_rl.envs import (
    CAMERAS,
    METAWORLD_TASKS,
    camera_from_mujoco,
    make_env,
    make_metaworld_env,
    metaworld_gym,
    resolve_env_config,
    unwrap_metaworld,
)

pytestmark = pytest.mark.mujoco


def _nearest(points: torch.Tensor, target) -> float:
    target = torch.as_tensor(np.asarray(target), dtype=torch.float32)
    return (points - target).norm(dim=-1).min().item()


def _check_geometry(env, td, cfg: EnvConfig) -> None:
    """The cloud in ``td`` against the simulator state it was rendered from."""
    raw = unwrap_metaworld(env)
    cloud = td[keys.POINT_CLOUD]
    assert cloud.shape == (cfg.num_points, 3) and cloud.dtype == torch.float32
    assert torch.isfinite(cloud).all()
    box = resolve_env_config(cfg)  # the suite's workspace box (EnvConfig leaves it None)
    low, high = torch.tensor(box.crop_low), torch.tensor(box.crop_high)
    assert ((cloud >= low) & (cloud <= high)).all(), "points outside the crop box"
    assert (cloud[:, 2] > 0.004).all(), "table-plane points survived"
    assert td[keys.NUM_VALID_POINTS].item() >= cfg.num_points  # no padding at 224x224
    # The finger pads (the end effector's visible tips) and the objects are in the cloud.
    pads = [raw.get_body_com("leftpad"), raw.get_body_com("rightpad")]
    assert min(_nearest(cloud, p) for p in pads) < 0.02
    assert max(_nearest(cloud, p) for p in pads) < 0.03
    # MetaWorld's reported hand position (observation[:3]) is the hand body's origin,
    # inside the hand ~4.5 cm from its surface.
    assert _nearest(cloud, td[keys.PRIVILEGED_STATE][:3]) < 0.06
    for obj in raw._get_pos_objects().reshape(-1, 3):
        assert _nearest(cloud, obj) < 0.025
    # robot_state = observation[:4] = hand xyz + gripper opening, as the simulator says.
    torch.testing.assert_close(td[keys.ROBOT_STATE], td[keys.PRIVILEGED_STATE][:4])
    np.testing.assert_allclose(td[keys.ROBOT_STATE][:3].numpy(), raw.get_endeff_pos(), atol=1e-5)


@pytest.mark.parametrize("camera", ["corner", "corner2"])
def test_cloud_geometry_matches_the_simulator_on_reset_and_after_steps(camera):
    cfg = EnvConfig(task="assembly", camera=camera, keep_depth=True)
    env = make_env(cfg, seed=0)
    td = env.reset(seed=3)
    _check_geometry(env, td, cfg)
    # Without the crop, the table top back-projects to the plane z = 0 (metric, world frame).
    raw = unwrap_metaworld(env)
    cam = camera_from_mujoco(raw.model, raw.data, camera, cfg.image_size, cfg.image_size)
    dense = backproject(td[keys.DEPTH].numpy(), cam)
    dense = dense[~np.isnan(dense).any(-1)]
    x, y, z = dense.T
    near_table = (np.abs(x) < 0.4) & (y > 0.4) & (y < 0.85) & (np.abs(z) < 0.05)
    assert near_table.sum() > 1000
    assert (np.abs(z[near_table]) < 0.002).mean() > 0.9  # a flat plane at z = 0, not tilted
    torch.manual_seed(0)
    for _ in range(4):
        td = env.rand_step(td)
    _check_geometry(env, td["next"], cfg)
    env.close()


def test_specs_of_a_single_env(tiny_env_cfg):
    env = make_env(tiny_env_cfg, seed=0)
    check_env_specs(env)
    env.close()


def test_serial_env_of_two_matches_single_envs_content(tiny_env_cfg):
    make = functools.partial(make_env, tiny_env_cfg)
    serial = SerialEnv(2, [functools.partial(make, seed=0), functools.partial(make, seed=1)])
    check_env_specs(serial)
    out = serial.reset(list_of_kwargs=[{"seed": 5}, {"seed": 6}])
    for i, seed in enumerate((5, 6)):
        single = make(seed=0)
        ref = single.reset(seed=seed)
        # Each worker renders its own scene, not a leftover context of another env.
        torch.testing.assert_close(out[i][keys.POINT_CLOUD], ref[keys.POINT_CLOUD])
        torch.testing.assert_close(out[i][keys.PRIVILEGED_STATE], ref[keys.PRIVILEGED_STATE])
        single.close()
    serial.close()


def test_same_seed_same_layout_and_cloud_different_seed_different(tiny_env_cfg):
    env_a, env_b = make_env(tiny_env_cfg, seed=0), make_env(tiny_env_cfg, seed=123)
    a, b = env_a.reset(seed=7), env_b.reset(seed=7)
    assert torch.equal(a[keys.PRIVILEGED_STATE], b[keys.PRIVILEGED_STATE])
    assert torch.equal(a[keys.POINT_CLOUD], b[keys.POINT_CLOUD])
    c = env_a.reset(seed=8)
    assert not torch.allclose(a[keys.PRIVILEGED_STATE], c[keys.PRIVILEGED_STATE])
    assert not torch.allclose(a[keys.POINT_CLOUD], c[keys.POINT_CLOUD])
    env_a.close()
    env_b.close()


def test_episode_seeds_fix_consecutive_layouts(tiny_env_cfg):
    ref_env = make_env(tiny_env_cfg)
    ref = {s: ref_env.reset(seed=s)[keys.PRIVILEGED_STATE] for s in (11, 12, 13, 14)}
    env = make_env(tiny_env_cfg, seed=0, episode_seeds=[11, 12])
    assert torch.equal(env.reset()[keys.PRIVILEGED_STATE], ref[11])
    assert metaworld_gym(env).layout_seed == 11
    assert torch.equal(env.reset()[keys.PRIVILEGED_STATE], ref[12])
    third = env.reset()[keys.PRIVILEGED_STATE]  # the queue is empty: the env's RNG continues
    assert metaworld_gym(env).layout_seed is None
    assert not torch.equal(third, ref[12])
    ref_env.close()
    env.close()


def test_episode_seeds_in_a_serial_env_across_an_episode_boundary(tiny_env_cfg):
    cfg = dataclasses.replace(tiny_env_cfg, max_episode_steps=3)
    ref_env = make_env(cfg)
    ref = {s: ref_env.reset(seed=s)[keys.PRIVILEGED_STATE] for s in (21, 22, 31, 32)}
    serial = SerialEnv(
        2,
        [
            functools.partial(make_env, cfg, episode_seeds=[21, 22]),
            functools.partial(make_env, cfg, episode_seeds=[31, 32]),
        ],
    )
    rollout = serial.rollout(5, break_when_any_done=False)
    assert rollout.shape == (2, 5)
    assert rollout["next", "truncated"][:, 2].all()  # the horizon ends episode 1 at step 3
    for i, (first, second) in enumerate(((21, 22), (31, 32))):
        torch.testing.assert_close(rollout[i, 0][keys.PRIVILEGED_STATE], ref[first])
        torch.testing.assert_close(rollout[i, 3][keys.PRIVILEGED_STATE], ref[second])
    assert rollout[keys.STEP][:, 3].eq(0).all()
    ref_env.close()
    serial.close()


def test_unknown_task_and_camera_list_the_valid_names():
    with pytest.raises(ValueError, match="button-press-topdown"):
        make_metaworld_env("button-pres")
    with pytest.raises(ValueError, match="corner2"):
        make_metaworld_env("reach", camera="front")
    with pytest.raises(TypeError, match="valid EnvConfig fields"):
        make_metaworld_env("reach", num_point=3)
    assert len(METAWORLD_TASKS) == 50 and "corner" in CAMERAS


def _expert(task: str):
    from metaworld.policies import ENV_POLICY_MAP

    policy = ENV_POLICY_MAP[f"{task}-v3"]()

    def act(td):
        action = policy.get_action(td[keys.PRIVILEGED_STATE].numpy().astype(np.float64))
        td.set(keys.ACTION, torch.as_tensor(np.clip(action, -1, 1), dtype=torch.float32))
        return td

    return act


def test_terminate_on_success_ends_the_episode_at_the_first_success(tiny_env_cfg):
    cfg = dataclasses.replace(tiny_env_cfg, max_episode_steps=200, terminate_on_success=True)
    env = make_env(cfg, seed=0)
    rollout = env.rollout(200, _expert(cfg.task), tensordict=env.reset(seed=0))
    success = rollout["next", keys.SUCCESS].squeeze(-1)
    assert success.dtype == torch.bool
    assert success[-1] and not success[:-1].any()  # stopped at the first success
    assert rollout["next", "terminated"][-1].item() and len(rollout) < 200
    env.close()


def test_rgb_outputs_are_upright_and_colour_the_points(tiny_env_cfg):
    cfg = dataclasses.replace(
        tiny_env_cfg, render_rgb=True, point_rgb=True, keep_depth=True, camera="corner"
    )
    env = make_env(cfg, seed=0)
    td = env.reset(seed=0)
    pixels, depth = td[keys.PIXELS], td[keys.DEPTH]
    assert pixels.shape == (64, 64, 3) and pixels.dtype == torch.uint8
    assert pixels.float().std() > 5
    rgb = td[keys.POINT_RGB]
    assert rgb.shape == (cfg.num_points, 3) and 0 <= rgb.min() and rgb.max() <= 1
    assert rgb.std(0).max() > 0.01
    # Upright: the background (far plane) is at the top of the image, the table below.
    far = depth > 20
    assert far[:32].float().mean() > far[32:].float().mean()
    check_env_specs(env)
    env.close()


def test_too_tight_crop_warns_once_and_pads_with_real_points(tiny_env_cfg):
    # A 4 cm box around button-press's button: far fewer than 128 points survive at 64x64.
    env = make_env(tiny_env_cfg, seed=0)
    button = unwrap_metaworld(env).reset()[0][4:7]
    env.close()
    cfg = dataclasses.replace(
        tiny_env_cfg, crop_low=list(button - 0.04), crop_high=list(button + 0.04)
    )
    env = make_env(cfg, seed=0)
    with pytest.warns(RuntimeWarning, match="padding by repeating real points"):
        td = env.reset(seed=0)
    count = td[keys.NUM_VALID_POINTS].item()
    assert 0 < count < cfg.num_points
    cloud = td[keys.POINT_CLOUD]
    assert len(torch.unique(cloud, dim=0)) == count  # only the real points, repeated
    assert (cloud - torch.as_tensor(button, dtype=torch.float32)).abs().max() <= 0.04 + 1e-6
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        env.rand_step(td)  # warned once per env, not every step
    env.close()


def test_robot_state_indices_are_configurable(tiny_env_cfg):
    env = make_env(dataclasses.replace(tiny_env_cfg, robot_state_indices=[0, 1, 2]), seed=0)
    td = env.reset(seed=0)
    torch.testing.assert_close(td[keys.ROBOT_STATE], td[keys.PRIVILEGED_STATE][:3])
    assert env.observation_spec[keys.ROBOT_STATE].shape == (3,)
    env.close()


def test_pixels_are_dropped_when_only_point_rgb_is_asked(tiny_env_cfg):
    env = make_env(dataclasses.replace(tiny_env_cfg, point_rgb=True), seed=0)
    td = env.reset(seed=0)
    assert keys.POINT_RGB in td.keys() and keys.PIXELS not in td.keys()
    assert keys.DEPTH not in td.keys()
    env.close()


def test_renderer_is_closed_with_the_env_and_unwrap_errors(tiny_env_cfg):
    from lift3d_rl.envs import MujocoDepthRender

    env = make_env(tiny_env_cfg, seed=0)
    env.reset(seed=0)
    render = next(t for t in env.transform if isinstance(t, MujocoDepthRender))
    assert render._renderer is not None
    env.close()
    assert render._renderer is None
    with pytest.raises(TypeError, match="make_env"):
        unwrap_metaworld(SerialEnv(1, functools.partial(make_env, tiny_env_cfg)))


def test_the_renderer_survives_torchrl_dropping_its_cached_parent_clones(tiny_env_cfg):
    # DepthToPointCloud reads the camera through `self.parent`, which TorchRL builds from
    # clones of the transforms before it (the depth renderer among them); `env.to(...)`,
    # called by every new collector, drops that cache. A clone that shared the renderer
    # closed it then: a reused env (persistent eval workers) failed on its next render.
    from lift3d_rl.envs import MujocoDepthRender

    env = make_env(tiny_env_cfg, seed=0)
    first = env.reset(seed=3)[keys.POINT_CLOUD]
    env = env.to("cpu")  # what Collector.__init__ does to its env
    gc.collect()
    torch.testing.assert_close(env.reset(seed=3)[keys.POINT_CLOUD], first)
    render = next(t for t in env.transform if isinstance(t, MujocoDepthRender))
    twin = render.clone()  # owns no renderer: it would make its own
    assert twin._renderer is None and render._renderer is not None
    del twin
    gc.collect()
    env.close()
    assert render._renderer is None


@pytest.mark.slow
def test_parallel_env_builds_renderers_in_the_workers(tiny_env_cfg):
    from torchrl.envs import ParallelEnv

    make = functools.partial(make_env, tiny_env_cfg)
    env = ParallelEnv(
        2,
        [functools.partial(make, seed=0, episode_seeds=[41]),
         functools.partial(make, seed=1, episode_seeds=[42])],
    )  # fmt: skip
    try:
        td = env.reset()
        rollout = env.rollout(3, break_when_any_done=False)
    finally:
        env.close()
    ref_env = make()
    for i, seed in enumerate((41, 42)):
        ref = ref_env.reset(seed=seed)
        torch.testing.assert_close(td[i][keys.POINT_CLOUD], ref[keys.POINT_CLOUD])
    ref_env.close()
    assert rollout["next", keys.POINT_CLOUD].shape == (2, 3, tiny_env_cfg.num_points, 3)
