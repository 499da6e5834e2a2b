"""MetaWorld's first frame shows the layout the episode plays (see ``MetaWorldGym``).

Eleven tasks move an object by editing ``model.body_pos`` at the end of ``reset_model``
without a forward pass; without the position update their first depth render and object
state show the object where the previous layout draw put it.
"""

from __future__ import annotations

import copy

import mujoco
import numpy as np
import pytest
import torch

from lift3d_rl import keys
from lift3d_rl.config import EnvConfig
from lift3d_rl.envs import make_env
from lift3d_rl.envs.metaworld import make_raw_metaworld, unwrap_metaworld

STALE_TASKS = ["drawer-open", "window-close", "peg-insert-side"]  # 3 of the 11


def _forwarded(model, data):
    """A copy of ``data`` after a full forward pass: what the state really looks like."""
    ref = copy.deepcopy(data)
    mujoco.mj_forward(model, ref)
    return ref


@pytest.mark.parametrize("task", STALE_TASKS)
def test_raw_metaworld_reset_leaves_positions_stale(task):
    """The upstream behaviour the fix answers (if MetaWorld fixes it, this test says so)."""
    env = make_raw_metaworld(task)
    raw = env.unwrapped
    raw.seed(0)
    env.reset()
    ref = _forwarded(raw.model, raw.data)
    assert np.abs(raw.data.geom_xpos - ref.geom_xpos).max() > 0.01
    env.close()


@pytest.mark.parametrize("task", STALE_TASKS)
def test_reset_frame_shows_the_current_layout(task):
    env = make_env(EnvConfig(task=task, image_size=64, num_points=128, max_episode_steps=5))
    raw = unwrap_metaworld(env)
    for seed in (0, 1, 2):
        td = env.reset(seed=seed)
        ref = _forwarded(raw.model, raw.data)
        np.testing.assert_allclose(raw.data.geom_xpos, ref.geom_xpos, rtol=0, atol=1e-12)
        np.testing.assert_allclose(raw.data.cam_xpos, ref.cam_xpos, rtol=0, atol=1e-12)
        # the state's object position and goal are those of the forwarded simulator
        state = td[keys.PRIVILEGED_STATE].numpy()
        objects = np.asarray(raw._get_pos_objects(), dtype=np.float32)
        np.testing.assert_allclose(state[4:4 + objects.size], objects, atol=1e-6)
        np.testing.assert_array_equal(state[18:36], state[:18])  # first frame stacked twice
    env.close()


@pytest.mark.parametrize("task", ["drawer-open", "button-press"])
def test_position_update_leaves_the_physics_bit_identical(task):
    """Same layout, same actions: the env's trajectory equals the raw simulator's."""
    actions = np.random.default_rng(0).uniform(-1, 1, (30, 4)).astype(np.float32)
    env = make_env(EnvConfig(task=task, image_size=64, num_points=128, max_episode_steps=40))
    ours = unwrap_metaworld(env)
    td = env.reset(seed=5)
    plain = make_raw_metaworld(task)
    plain.unwrapped.seed(5)
    plain.reset()
    for a in actions:
        td = env.step(td.set(keys.ACTION, torch.from_numpy(a)))["next"]
        plain.step(a)
        np.testing.assert_array_equal(ours.data.qpos, plain.unwrapped.data.qpos)
        np.testing.assert_array_equal(ours.data.qvel, plain.unwrapped.data.qvel)
    env.close()
    plain.close()
