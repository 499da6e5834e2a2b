"""Shared test set-up: MuJoCo GL choice, a simulator-free depth env, tiny configs.

The library chooses MuJoCo's GL back-end where an env or a renderer is built, after
``torchrl.envs`` has imported ``mujoco``; the session fixture ``_mujoco_gl`` only chooses
it once up front, so that the subprocesses tests start inherit it instead of probing.
"""

from __future__ import annotations

import os

# No test reaches the real model hub: offline, unless a test points HF_ENDPOINT at the
# loopback stand-in (fixture ``stand_in_hub``). huggingface_hub reads this at import.
os.environ["HF_HUB_OFFLINE"] = "1"

import numpy as np  # noqa: E402
import pytest  # noqa: E402
import torch  # noqa: E402
from tensordict import TensorDict, TensorDictBase  # noqa: E402
from torchrl.data import Bounded, Composite, Unbounded  # noqa: E402
from torchrl.envs import EnvBase  # noqa: E402

from lift3d_rl import keys  # noqa: E402
from lift3d_rl.cameras import PinholeCamera  # noqa: E402
from lift3d_rl.config import EnvConfig  # noqa: E402
from lift3d_rl.envs.gl import configure_mujoco_gl  # noqa: E402


@pytest.fixture(scope="session", autouse=True)
def _mujoco_gl() -> str:
    """The session's GL back-end, chosen (and exported to subprocesses) once."""
    return configure_mujoco_gl()


TOY_HEIGHT = 1.0  # camera height above the floor (m)
TOY_BOX_TOP = 0.1  # height of the box top (m)


def toy_camera(size: int = 32) -> PinholeCamera:
    """A camera 1 m above the floor looking straight down (camera axes = world axes)."""
    return PinholeCamera.from_arrays(60.0, size, size, [0.0, 0.0, TOY_HEIGHT], np.eye(3), far=50.0)


def toy_depth(size: int, box_row: int, box_col: int, box_size: int = 6) -> np.ndarray:
    """Depth of the toy scene: floor at z = 0, a box top at z = 0.1, and bad pixels.

    Row 0 holds one NaN, one +inf, one far-plane (49 m) and one zero pixel.
    """
    depth = np.full((size, size), TOY_HEIGHT, dtype=np.float32)
    depth[box_row : box_row + box_size, box_col : box_col + box_size] = TOY_HEIGHT - TOY_BOX_TOP
    depth[0, :4] = [np.nan, np.inf, 49.0, 0.0]
    return depth


class ToyDepthEnv(EnvBase):
    """A simulator-free env emitting a synthetic depth map of a floor and a moving box.

    The box moves one pixel to the right per step (wrapping), so transformed outputs change
    between steps. ``observation`` is a 39-D float32 vector whose first 4 entries are the
    step index, to test :class:`~lift3d_rl.envs.RobotState`.
    """

    def __init__(self, size: int = 32, max_steps: int = 5) -> None:
        super().__init__(batch_size=torch.Size([]))
        self.size = size
        self.max_steps = max_steps
        self.observation_spec = Composite(
            {
                keys.PRIVILEGED_STATE: Unbounded((39,), dtype=torch.float32),
                keys.DEPTH: Unbounded((size, size), dtype=torch.float32),
            }
        )
        self.action_spec = Bounded(-1.0, 1.0, (4,), dtype=torch.float32)
        self.reward_spec = Unbounded((1,), dtype=torch.float32)
        self._t = 0

    def _obs(self) -> TensorDict:
        col = 4 + self._t % (self.size - 10)
        obs = torch.zeros(39)
        obs[:4] = float(self._t)
        return TensorDict(
            {keys.PRIVILEGED_STATE: obs,
             keys.DEPTH: torch.from_numpy(toy_depth(self.size, 10, col))},
            batch_size=[],
        )

    def _reset(self, tensordict: TensorDictBase | None, **kwargs) -> TensorDictBase:
        self._t = 0
        td = self._obs()
        td.set("done", torch.zeros(1, dtype=torch.bool))
        td.set("terminated", torch.zeros(1, dtype=torch.bool))
        return td

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        self._t += 1
        td = self._obs()
        done = torch.tensor([self._t >= self.max_steps])
        td.set("reward", torch.zeros(1))
        td.set("done", done)
        td.set("terminated", done.clone())
        return td

    def _set_seed(self, seed: int | None) -> None:
        return None


@pytest.fixture
def toy_env() -> ToyDepthEnv:
    """A fresh 32x32 :class:`ToyDepthEnv`."""
    return ToyDepthEnv()


@pytest.fixture
def tiny_env_cfg() -> EnvConfig:
    """A small, fast MetaWorld env config (64x64 depth, 128 points, 20-step episodes)."""
    return EnvConfig(task="button-press", image_size=64, num_points=128, max_episode_steps=20)


# --- small Minari datasets recorded on our Adroit envs (offline) ----------------------

MINARI_T, MINARI_EPISODES = 12, 4  # recorded steps per episode, episodes per dataset


def _minari_callbacks():
    import minari

    class StateAndSuccess(minari.StepDataCallback):
        """Record ``get_env_state()`` and ``success`` at every step (and at reset)."""

        def __call__(self, env, **kwargs):
            data = super().__call__(env, **kwargs)
            success = bool(data["info"].get("success", False))
            data["info"] = {"success": success, "state": env.unwrapped.get_env_state()}
            return data

    class SuccessOnly(minari.StepDataCallback):
        def __call__(self, env, **kwargs):
            data = super().__call__(env, **kwargs)
            data["info"] = {"success": bool(data["info"].get("success", False))}
            return data

    class ShiftedObservations(StateAndSuccess):
        """Recorded observations that do not match the recorded states (off by 0.05)."""

        def __call__(self, env, **kwargs):
            data = super().__call__(env, **kwargs)
            data["observation"] = data["observation"] + 0.05
            return data

    return StateAndSuccess, SuccessOnly, ShiftedObservations


def record_minari_dataset(dataset_id: str, task: str = "door", *, callback=None,
                          options: bool = False, open_door_episode: int | None = None) -> None:
    """Record ``MINARI_EPISODES`` episodes of ``MINARI_T`` seeded random actions (seeds 100,
    101, ...) with minari's ``DataCollector`` on the gymnasium Adroit env of ``task``.

    Args:
        dataset_id: Minari id, written under ``$MINARI_DATASETS_PATH``.
        task: Adroit task.
        callback: ``StepDataCallback`` class (None: no infos recorded).
        options: reset every episode with an ``initial_state_dict`` option.
        open_door_episode: this episode starts with the door open and no actions (door:
            success on every step).
    """
    import gymnasium as gym
    import minari

    from lift3d_rl.envs.adroit import get_adroit_state, make_raw_adroit

    env = minari.DataCollector(
        gym.make(make_raw_adroit(task).spec.id, max_episode_steps=MINARI_T),
        step_data_callback=callback or minari.StepDataCallback,
        record_infos=callback is not None,
    )
    rng = np.random.default_rng(0)
    for ep in range(MINARI_EPISODES):
        kw: dict = {"seed": 100 + ep}
        if options or ep == open_door_episode:
            probe = make_raw_adroit(task)
            probe.reset(seed=100 + ep)
            state = get_adroit_state(probe.unwrapped)
            if ep == open_door_episode:
                state["qpos"][probe.unwrapped.door_hinge_addrs] = 1.5
            kw["options"] = {"initial_state_dict": state}
        env.reset(**kw)
        for _ in range(MINARI_T):
            act = rng.uniform(-1, 1, env.action_space.shape).astype(np.float32)
            env.step(np.zeros_like(act) if ep == open_door_episode else act)
    env.create_dataset(dataset_id, algorithm_name="random actions (test)")
    env.close()


@pytest.fixture(scope="session")
def minari_root(tmp_path_factory):
    """A ``MINARI_DATASETS_PATH`` (set for the session) holding small test datasets.

    ``D4RL/door/expert-v2``: per-step states + success, episode 1 with the door open;
    ``test/door/init-v0``: reset options only; ``test/door/seed-v0``: seeds only;
    ``test/door/shifted-v0``: observations off by 0.05; ``test/hammer/random-v0``: hammer.
    """
    import warnings

    state, success_only, shifted = _minari_callbacks()
    root = tmp_path_factory.mktemp("minari")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("MINARI_DATASETS_PATH", str(root))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            record_minari_dataset("D4RL/door/expert-v2", callback=state, open_door_episode=1)
            record_minari_dataset("test/door/init-v0", callback=success_only, options=True)
            record_minari_dataset("test/door/seed-v0")
            record_minari_dataset("test/door/shifted-v0", callback=shifted)
            record_minari_dataset("test/hammer/random-v0", task="hammer", callback=state)
        yield root


@pytest.fixture
def stand_in_hub(tmp_path, monkeypatch):
    """A loopback Hugging Face hub (``HF_ENDPOINT``), empty caches, online mode.

    ``HF_HOME`` is ``tmp_path / "hf_home"`` and ``TORCH_HOME`` ``tmp_path / "torch_home"``;
    ``huggingface_hub`` re-reads its variables (it reads them at import). Afterwards the
    server is stopped and the previous settings (offline) are restored.
    """
    from lift3d_rl.testing.hub import StandInHub, reload_hub_settings

    hub = StandInHub().start()
    monkeypatch.setenv("HF_ENDPOINT", hub.url)
    monkeypatch.setenv("HF_HOME", str(tmp_path / "hf_home"))
    monkeypatch.setenv("TORCH_HOME", str(tmp_path / "torch_home"))
    monkeypatch.setenv("HF_HUB_DISABLE_TELEMETRY", "1")
    for name in ("HF_HUB_OFFLINE", "HF_HUB_CACHE", "HUGGINGFACE_HUB_CACHE", "HF_TOKEN"):
        monkeypatch.delenv(name, raising=False)
    reload_hub_settings()
    yield hub
    hub.stop()
    monkeypatch.undo()
    reload_hub_settings()


@pytest.fixture
def no_hub_backoff(monkeypatch):
    """Skip huggingface_hub's retry sleeps (1+2+4+8+8 s) when the hub is unreachable."""
    from types import SimpleNamespace

    import huggingface_hub.utils._http as http

    monkeypatch.setattr(http, "time", SimpleNamespace(sleep=lambda seconds: None))
