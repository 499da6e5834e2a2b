"""The plugin inside the real LeRobot, 0.6.1 or 0.7.1 (Python 3.12 venv; see README.md here).

Run from the main suite (``tests/test_lerobot_plugin.py``), or directly::

    PYTHONPATH=src:integrations/lerobot/src <venv>/bin/python -m pytest integrations/lerobot/tests
"""

from __future__ import annotations

import dataclasses
import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from golden_setup import (  # noqa: E402
    CROP_HIGH,
    CROP_LOW,
    GOLDEN,
    NUM_POINTS,
    calibration_dict,
    write_calibration,
)
from plugin_env import LEROBOT_07, plugin_env  # noqa: E402

TINY = ["--policy.encoder.backbone=tiny", "--policy.encoder.num_tokens=16",
        "--policy.encoder.knn=8", "--policy.encoder.tokenizer_stages=1",
        "--policy.head.hidden=[32]"]
TINY_DP3 = ["--policy.diffusion.down_dims=[16,32]", "--policy.diffusion.step_embed_dim=16",
            "--policy.diffusion.kernel_size=3", "--policy.diffusion.groups=4",
            "--policy.diffusion.horizon=4", "--policy.diffusion.action_steps=2",
            "--policy.diffusion.inference_steps=3", "--policy.diffusion.state_mlp=[16]"]
STATE_MEAN_STD = ('--policy.normalization_mapping={"VISUAL": "IDENTITY", "STATE": "MEAN_STD", '
                  '"ACTION": "MEAN_STD"}')
LOSS = re.compile(r"step:(\d+) .*? loss:([0-9.]+)")

# Where LeRobot 0.6.1 and 0.7.x differ for these tests (the policy code is the same):
# 0.7 tracks runs with Trackio (--trackio.*, on by default) instead of W&B (--wandb.*), and
# replaced async_inference/ (fixed policy list, pickle) by remote_inference/ (any type).
NO_TRACKING = "--trackio.enable=false" if LEROBOT_07 else "--wandb.enable=false"


def train(tmp: Path, policy: str, dataset: str = "depth_mm_image", steps: int = 40,
          extra: list[str] | None = None) -> tuple[Path, list[float], str]:
    """``lerobot-train`` (its module, in a subprocess) on a golden dataset; the losses."""
    cal = write_calibration(dataset, tmp / "calibration.json")
    args = [sys.executable, "-m", "lerobot.scripts.lerobot_train", f"--policy.type={policy}",
            f"--dataset.repo_id=golden/{dataset}", f"--dataset.root={GOLDEN / dataset}",
            f"--policy.calibration_file={cal}", f"--policy.num_points={NUM_POINTS}",
            f"--policy.crop_low={CROP_LOW}".replace(" ", ""),
            f"--policy.crop_high={CROP_HIGH}".replace(" ", ""),
            "--policy.device=cpu", "--policy.push_to_hub=false", "--policy.optimizer_lr=3e-3",
            f"--steps={steps}", "--batch_size=9", "--num_workers=0", "--log_freq=5",
            f"--save_freq={steps}", f"--output_dir={tmp / 'out'}", NO_TRACKING,
            "--seed=0", *(extra or [])]
    run = subprocess.run(args, env=plugin_env(tmp), capture_output=True, text=True, timeout=900)
    log = run.stdout + run.stderr
    assert run.returncode == 0, log[-4000:]
    losses = [float(m.group(2)) for m in LOSS.finditer(log)]
    return tmp / "out", losses, log


@pytest.fixture(scope="module")
def lift3d_run(tmp_path_factory):
    # LeRobot's usual state normalisation (the golden states are ~0.06 +- 0.05 m: as
    # recorded they carry little signal for 40 steps); the default is bc_offline's, as is
    return train(tmp_path_factory.mktemp("lift3d"), "lift3d", extra=[*TINY, STATE_MEAN_STD])


def _layout_ok(out: Path, steps: int) -> Path:
    ckpt = out / "checkpoints" / f"{steps:06d}"
    model = ckpt / "pretrained_model"
    for name in ("config.json", "model.safetensors", "train_config.json",
                 "policy_preprocessor.json", "policy_postprocessor.json"):
        assert (model / name).is_file(), sorted(p.name for p in model.iterdir())
    assert (ckpt / "training_state" / "optimizer_state.safetensors").is_file()
    assert (out / "checkpoints" / "last").resolve() == ckpt.resolve()
    return model


def test_plugin_is_discovered_by_lerobot(tmp_path):
    """register_third_party_plugins imports the distribution by name: the types register."""
    code = ("import logging; from lerobot.utils.import_utils import register_third_party_plugins;"
            "from lerobot.configs.policies import PreTrainedConfig;"
            "register_third_party_plugins();"
            "print(sorted(c for c in PreTrainedConfig.get_known_choices() if 'lift3d' in c));"
            "import sys; print('modeling' in str([m for m in sys.modules"
            " if 'lerobot_policy' in m]))")
    run = subprocess.run([sys.executable, "-c", code], env=plugin_env(tmp_path),
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr[-3000:]
    lines = run.stdout.split("\n")
    assert lines[0] == "['lift3d', 'lift3d_dp3', 'lift3d_pointnet']", run.stdout
    assert lines[1] == "False"  # the light __init__: no model code imported at start-up


def test_lerobot_train_lift3d_loss_falls_and_writes_lerobot_checkpoints(lift3d_run):
    out, losses, _ = lift3d_run
    assert len(losses) == 8, losses
    assert losses[-1] < 0.5 * losses[0], losses
    model = _layout_ok(out, 40)
    cfg = json.loads((model / "config.json").read_text())
    assert cfg["type"] == "lift3d" and cfg["encoder"]["name"] == "lift3d"
    assert cfg["calibration"] == calibration_dict("depth_mm_image")  # carried in the config
    pre = json.loads((model / "policy_preprocessor.json").read_text())
    assert [s["registry_name"] for s in pre["steps"]] == [
        "rename_observations_processor", "to_batch_processor", "lift3d_depth_to_cloud",
        "device_processor", "normalizer_processor"]


@pytest.mark.parametrize("policy", ["lift3d_pointnet", "lift3d_dp3"])
def test_lerobot_train_baselines(tmp_path, policy):
    extra = ["--policy.encoder.name=pointnet_lite"] if policy == "lift3d_pointnet" else TINY_DP3
    steps = 40 if policy == "lift3d_pointnet" else 30
    out, losses, _ = train(tmp_path, policy, steps=steps, extra=extra)
    assert losses[-1] < 0.7 * losses[0], losses
    model_dir = _layout_ok(out, steps)
    import lerobot_policy_lift3d  # noqa: F401
    from lerobot.policies.factory import get_policy_class, make_pre_post_processors

    cls = get_policy_class(policy)
    loaded = cls.from_pretrained(model_dir)
    pre, post = make_pre_post_processors(loaded.config, pretrained_path=str(model_dir))
    loaded.reset()
    frames = _frames("depth_mm_image")
    actions = [_act(loaded, pre, post, f) for f in frames[:4]]
    assert all(a.shape == (1, 7) and torch.isfinite(a).all() for a in actions)
    if policy == "lift3d_dp3":  # a chunk of action_steps=2 per prediction, then popped
        assert len(loaded._actions) == 0 and len(loaded._obs) == 2


def _frames(name: str):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    ds = LeRobotDataset(f"golden/{name}", root=GOLDEN / name)
    return [ds[i] for i in range(len(ds))]


def _importer_clouds(tmp: Path, name: str) -> np.ndarray:
    from lift3d_rl import keys
    from lift3d_rl.cameras import CameraRig
    from lift3d_rl.data.lerobot.recordings import import_lerobot
    from lift3d_rl.data.recordings import ImportSettings, load_real_dataset

    settings = ImportSettings(num_points=NUM_POINTS, crop_low=CROP_LOW, crop_high=CROP_HIGH,
                              normalization="none", val_episodes=0)
    cal = CameraRig.from_dict(calibration_dict(name))
    out = import_lerobot(GOLDEN / name, tmp / "imported", settings, calibration=cal)
    steps = load_real_dataset(out).train
    order = np.lexsort((steps.get(keys.STEP).numpy().reshape(-1),
                       steps.get(keys.EPISODE).numpy().reshape(-1)))
    return steps.get(keys.POINT_CLOUD).numpy()[order]


@pytest.mark.parametrize("name", ["depth_mm_image", "depth_m_image"])
def test_processor_clouds_equal_the_importers(tmp_path, name):
    """The preprocessor's clouds from LeRobot's decoded frames = our importer's clouds of
    the same recording: bit for bit for millimetre images; metre images differ by the
    readers' float rounding (LeRobot hands m * 1000) only."""
    from lerobot_policy_lift3d.processor_lift3d import Lift3DDepthToCloudStep

    step = Lift3DDepthToCloudStep(calibration=calibration_dict(name), num_points=NUM_POINTS,
                                  crop_low=CROP_LOW, crop_high=CROP_HIGH)
    frames = _frames(name)
    ours = np.stack([step.observation({k: v.unsqueeze(0) for k, v in f.items()
                                       if isinstance(v, torch.Tensor)})
                     ["observation.pointcloud"][0].numpy() for f in frames])
    theirs = _importer_clouds(tmp_path, name)
    assert ours.shape == theirs.shape == (9, NUM_POINTS, 3)
    if name == "depth_mm_image":
        np.testing.assert_array_equal(ours, theirs)
    else:
        np.testing.assert_allclose(ours, theirs, rtol=0, atol=1e-6)


@pytest.mark.parametrize("name", ["depth_log_video", "depth_linear_video"])
def test_processor_points_of_depth_video_match_the_importers(name):
    """Depth video: LeRobot (PyAV) and our reader (ffmpeg) decode the same 12-bit codes to
    within 0.5 mm; per pixel, the processor's back-projected points (before FPS, which may
    then pick other points) are the importer's within 1.5 mm, with the same pixels kept
    (LeRobot's no-reading code, depth_min = 10 mm, falls below the depth range as our 0)."""
    from lerobot_policy_lift3d.processor_lift3d import Lift3DDepthToCloudStep

    from lift3d_rl.cameras import CameraRig
    from lift3d_rl.data.lerobot.recordings import read_lerobot_episodes

    step = Lift3DDepthToCloudStep(calibration=calibration_dict(name), num_points=NUM_POINTS,
                                  crop_low=CROP_LOW, crop_high=CROP_HIGH)
    b = step.builder
    cal = CameraRig.from_dict(calibration_dict(name))
    eps = list(read_lerobot_episodes(GOLDEN / name, cal))
    ref = np.concatenate([ep.depth["front"][0:ep.length] for ep in eps])
    for f, raw in zip(_frames(name), ref, strict=True):
        ours = b.per_pixel(b.to_metres([f["observation.images.front_depth"][0].numpy()])).numpy()
        theirs = b.per_pixel([cal.cameras[0].to_metres(raw)]).numpy()
        assert (np.isnan(ours) == np.isnan(theirs)).all()
        kept = ~np.isnan(ours[:, 0])
        assert np.abs(ours[kept] - theirs[kept]).max() < 1.5e-3


def test_processor_keeps_batch_and_history_dims():
    from lerobot_policy_lift3d.processor_lift3d import Lift3DDepthToCloudStep

    step = Lift3DDepthToCloudStep(calibration=calibration_dict("depth_mm_image"),
                                  num_points=NUM_POINTS, crop_low=CROP_LOW, crop_high=CROP_HIGH)
    f = _frames("depth_mm_image")
    depth = torch.stack([torch.stack([f[0]["observation.images.front_depth"],
                                      f[1]["observation.images.front_depth"]])] * 3)  # (3,2,1,H,W)
    out = step.observation({"observation.images.front_depth": depth})["observation.pointcloud"]
    assert out.shape == (3, 2, NUM_POINTS, 3)
    single = step.observation({"observation.images.front_depth":
                               f[1]["observation.images.front_depth"][None]})
    torch.testing.assert_close(out[2, 1], single["observation.pointcloud"][0], rtol=0, atol=0)
    # a robot's raw (H, W, 1) uint16 millimetre frame gives the same cloud
    raw = f[1]["observation.images.front_depth"][0].numpy().astype(np.uint16)[..., None]
    robot = step.observation({"observation.images.front_depth": raw[None]})
    torch.testing.assert_close(robot["observation.pointcloud"][0], out[2, 1], rtol=0, atol=0)


def _load(model_dir: Path):
    import lerobot_policy_lift3d  # noqa: F401  (registers the types)
    from lerobot.policies.factory import make_pre_post_processors
    from lerobot_policy_lift3d.modeling_lift3d import Lift3DPolicy

    policy = Lift3DPolicy.from_pretrained(model_dir)
    pre, post = make_pre_post_processors(policy.config, pretrained_path=str(model_dir))
    return policy, pre, post


def _act(policy, pre, post, frame) -> torch.Tensor:
    batch = pre({k: v for k, v in frame.items() if k not in ("action",)})
    return post(policy.select_action(batch))


def test_from_pretrained_acts_and_loads_strictly(lift3d_run, tmp_path):
    import shutil

    from lerobot_policy_lift3d.modeling_lift3d import Lift3DPolicy, StrictLoadError
    from safetensors.torch import load_file, save_file

    model_dir = _layout_ok(lift3d_run[0], 40)
    policy, pre, post = _load(model_dir)
    frame = _frames("depth_mm_image")[4]
    action = _act(policy, pre, post, frame)
    assert action.shape == (1, 7) and torch.isfinite(action).all()
    # trained on 9 frames: the action is near the recorded one (unnormalised, its units)
    assert float((action[0] - frame["action"]).abs().mean()) < float(frame["action"].abs().mean())

    def tampered(edit) -> Path:
        d = tmp_path / f"t{len(list(tmp_path.iterdir()))}"
        shutil.copytree(model_dir, d)
        state = load_file(d / "model.safetensors")
        edit(state)
        save_file(state, d / "model.safetensors")
        return d

    first = sorted(load_file(model_dir / "model.safetensors"))[0]
    with pytest.raises(StrictLoadError, match=r"missing \['" + re.escape(first)):
        Lift3DPolicy.from_pretrained(tampered(lambda s: s.pop(first)))
    with pytest.raises(StrictLoadError, match="unexpected"):
        Lift3DPolicy.from_pretrained(tampered(lambda s: s.update(extra=torch.zeros(1))))
    with pytest.raises(StrictLoadError, match="other shapes"):
        Lift3DPolicy.from_pretrained(tampered(lambda s: s.update({first: torch.zeros(1, 2, 3)})))
    with pytest.raises(StrictLoadError):  # strict=False is not honoured either
        Lift3DPolicy.from_pretrained(tampered(lambda s: s.pop(first)), strict=False)


def test_from_pretrained_never_fetches_the_backbone(lift3d_run, tmp_path):
    """A config that trained from pretrained backbone weights loads from the checkpoint
    alone: encoder.pretrained/checkpoint are switched off on load (nothing downloaded)."""
    import shutil

    from lerobot_policy_lift3d.modeling_lift3d import Lift3DPolicy

    src = _layout_ok(lift3d_run[0], 40)
    d = tmp_path / "pretrained_model"
    shutil.copytree(src, d)
    cfg = json.loads((d / "config.json").read_text())
    cfg["encoder"]["pretrained"], cfg["encoder"]["checkpoint"] = True, "/nonexistent/weights.pt"
    (d / "config.json").write_text(json.dumps(cfg))
    policy = Lift3DPolicy.from_pretrained(d)
    assert policy.config.encoder.pretrained is False and policy.config.encoder.checkpoint is None
    ref = Lift3DPolicy.from_pretrained(src)
    for (k, a), (_, b) in zip(ref.state_dict().items(), policy.state_dict().items(), strict=True):
        assert torch.equal(a, b), k


def test_validate_features_names_the_depth_feature():
    import lerobot_policy_lift3d  # noqa: F401
    from lerobot.configs.types import FeatureType, PolicyFeature
    from lerobot_policy_lift3d import Lift3DConfig

    cfg = Lift3DConfig(device="cpu", calibration=calibration_dict("depth_mm_image"),
                       crop_low=CROP_LOW, crop_high=CROP_HIGH)
    cfg.input_features = {"observation.state": PolicyFeature(FeatureType.STATE, (7,))}
    cfg.output_features = {"action": PolicyFeature(FeatureType.ACTION, (7,))}
    with pytest.raises(ValueError,
                       match="needs the depth feature 'observation.images.front_depth'"):
        cfg.validate_features()
    with pytest.raises(ValueError, match="calibration_file"):
        Lift3DConfig(device="cpu").validate_features()


@pytest.mark.skipif(LEROBOT_07, reason="LeRobot 0.7 has no async_inference/")
def test_lerobot_061_async_inference_takes_no_plugin_policy():
    """0.6.1's policy server accepts a fixed list of types (no plugins) and unpickles its
    payloads; we point to lift3d_rl.serve instead (README). Fails when LeRobot changes."""
    import ast
    import importlib.util

    spec = importlib.util.find_spec("lerobot")  # the files only: the package needs grpcio
    assert spec is not None and spec.origin is not None
    where = Path(spec.origin).parent / "async_inference"
    consts = ast.parse((where / "constants.py").read_text())
    supported = next(ast.literal_eval(n.value) for n in ast.walk(consts)
                     if isinstance(n, ast.Assign)
                     and getattr(n.targets[0], "id", "") == "SUPPORTED_POLICIES")
    assert "lift3d" not in supported and "act" in supported
    src = (where / "policy_server.py").read_text()
    assert "not in SUPPORTED_POLICIES" in src and "pickle.loads" in src
    assert "register_third_party_plugins" not in src


@pytest.mark.skipif(not LEROBOT_07, reason="LeRobot 0.6.1: its async_inference (the test above)")
def test_lerobot_07_remote_inference_replaced_async_inference_and_takes_any_type():
    """0.7 replaced async_inference/ by remote_inference/ (``lerobot-policy-server``, over
    Zenoh: the ``remote`` extra, not installed here), which registers third-party plugins
    and loads any registered policy type. Not run here (README); fails when LeRobot changes."""
    import importlib.util

    spec = importlib.util.find_spec("lerobot")
    assert spec is not None and spec.origin is not None
    where = Path(spec.origin).parent
    assert not (where / "async_inference").exists()
    server = (where / "scripts" / "lerobot_policy_server.py").read_text()
    assert "register_third_party_plugins()" in server
    deployment = (where / "remote_inference" / "deployment.py").read_text()
    assert "get_policy_class(policy_cfg.type)" in deployment
    assert "SUPPORTED_POLICIES" not in deployment


def _rollout(model_dir: Path, tmp_path: Path) -> list[dict]:
    """``lerobot-rollout`` of ``model_dir`` on the stand-in robot replaying the golden
    ``depth_mm_image`` recording (3 s at 5 fps); the actions the robot logged, in order."""
    log = tmp_path / "actions.jsonl"
    plugins = Path(__file__).resolve().parent / "plugins"
    env = plugin_env(tmp_path, plugins, plugins=("lerobot_policy_lift3d",
                                                 "lerobot_robot_lift3d_replay"))
    env["HF_LEROBOT_CALIBRATION"] = str(tmp_path / "calibration")
    run = subprocess.run(
        [sys.executable, "-m", "lerobot.scripts.lerobot_rollout", "--strategy.type=base",
         f"--policy.path={model_dir}", "--policy.device=cpu", "--robot.type=lift3d_replay",
         f"--robot.dataset_root={GOLDEN / 'depth_mm_image'}", f"--robot.log_path={log}",
         "--robot.id=stand_in", "--fps=5", "--duration=3", "--play_sounds=false",
         "--return_to_initial_position=false"],
        env=env, capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, (run.stdout + run.stderr)[-4000:]
    return [json.loads(line) for line in log.read_text().splitlines()]


def test_lerobot_rollout_sends_the_policys_actions_to_a_stand_in_robot(lift3d_run, tmp_path):
    """lerobot-rollout --policy.path=<checkpoint> on a lerobot_robot_* test plugin that
    replays recorded frames (raw uint16 mm depth, joint positions) and logs the joint
    targets it gets: each is the policy's action (preprocessor -> select_action ->
    postprocessor, in-process) on the frame it answers."""
    model_dir = _layout_ok(lift3d_run[0], 40)
    sent = _rollout(model_dir, tmp_path)
    assert len(sent) >= 3, sent
    policy, pre, post = _load(model_dir)
    frames = _frames("depth_mm_image")
    names = ["x", "y", "z", "roll", "pitch", "yaw", "gripper"]
    for entry in sent:
        want = _act(policy, pre, post, frames[entry["frame"]])[0].numpy()
        got = np.array([entry["action"][f"{n}.pos"] for n in names], np.float32)
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-6)


@pytest.fixture(scope="module")
def offline_run(tmp_path_factory):
    """A tiny recipes/bc_offline.py run (train_offline) on the imported golden recording."""
    from lift3d_rl.cameras import CameraRig
    from lift3d_rl.config import (
        EncoderConfig,
        EvalConfig,
        HeadConfig,
        LoggerConfig,
        OfflineBCConfig,
        OptimConfig,
        PolicyConfig,
    )
    from lift3d_rl.data.lerobot.recordings import import_lerobot
    from lift3d_rl.data.recordings import ImportSettings
    from lift3d_rl.training.offline import train_offline

    tmp = tmp_path_factory.mktemp("offline")
    ds = import_lerobot(GOLDEN / "depth_mm_image", tmp / "ds", ImportSettings(
        num_points=NUM_POINTS, crop_low=CROP_LOW, crop_high=CROP_HIGH, val_episode_ids=[1]),
        calibration=CameraRig.from_dict(calibration_dict("depth_mm_image")))
    enc = EncoderConfig(name="lift3d", backbone="tiny", num_tokens=16, knn=8, tokenizer_stages=1)
    torch.manual_seed(0)
    train_offline(OfflineBCConfig(
        dataset=str(ds), run_dir=str(tmp / "run"),
        policy=PolicyConfig(encoder=enc, head=HeadConfig(name="mlp", hidden=[32])),
        optim=OptimConfig(batch_size=5, epochs=3, lr=3e-3), eval=EvalConfig(every_epochs=1),
        logger=LoggerConfig(backend="csv"), replay_episodes=0))
    return tmp / "run"


def _robot_obs(frame) -> dict:
    depth = frame["observation.images.front_depth"][0].numpy().round().astype(np.uint16)
    return {"depth": {"front": depth}, "robot_state": frame["observation.state"].numpy()}


def test_converter_both_ways_same_action_and_rollout_equals_deployed_policy(offline_run,
                                                                           tmp_path):
    """Our offline run -> LeRobot pretrained_model/ -> our checkpoint again: on every frame
    DeployedPolicy.act (ours, both checkpoints) and LeRobot's pipeline give the same action;
    lerobot-rollout of the converted policy sends the stand-in robot those actions."""
    from lerobot_policy_lift3d.convert import from_lerobot, to_lerobot

    from lift3d_rl.deploy import load_policy

    model_dir = to_lerobot(offline_run, tmp_path / "pretrained_model")
    back = from_lerobot(model_dir, tmp_path / "back.pt")
    ours, again = load_policy(offline_run), load_policy(back)
    policy, pre, post = _load(model_dir)
    frames = _frames("depth_mm_image")
    want = {}
    for i, f in enumerate(frames):
        lerobot = _act(policy, pre, post, f)[0].numpy()
        mine = ours.act(_robot_obs(f)).physical["recorded"]
        np.testing.assert_allclose(lerobot, mine, rtol=0, atol=1e-6)
        np.testing.assert_allclose(again.act(_robot_obs(f)).physical["recorded"], mine,
                                   rtol=0, atol=1e-6)
        want[i] = mine
    sent = _rollout(model_dir, tmp_path)
    assert len(sent) >= 3
    names = ["x", "y", "z", "roll", "pitch", "yaw", "gripper"]
    for entry in sent:
        got = np.array([entry["action"][f"{n}.pos"] for n in names], np.float32)
        np.testing.assert_allclose(got, want[entry["frame"]], rtol=0, atol=1e-6)


def test_cache_clouds_reuses_each_training_frames_cloud():
    from lerobot.processor import TransitionKey
    from lerobot.processor.converters import create_transition
    from lerobot_policy_lift3d.processor_lift3d import Lift3DDepthToCloudStep

    f = _frames("depth_mm_image")
    depth = torch.stack([f[i]["observation.images.front_depth"] for i in (2, 3)])
    obs = {"observation.images.front_depth": depth}
    plain = Lift3DDepthToCloudStep(calibration=calibration_dict("depth_mm_image"),
                                   num_points=NUM_POINTS, crop_low=CROP_LOW, crop_high=CROP_HIGH)
    cached = dataclasses.replace(plain, cache_clouds=True)
    built = []
    real = cached.builder.__class__.__call__
    cached.builder.__class__.__call__ = lambda self, d: built.append(1) or real(self, d)
    try:
        def run(step):
            t = create_transition(observation=dict(obs),
                                  complementary_data={"index": torch.tensor([2, 3])})
            return step(t)[TransitionKey.OBSERVATION]["observation.pointcloud"]
        first, second = run(cached), run(cached)
    finally:
        cached.builder.__class__.__call__ = real
    assert len(built) == 2  # built once per frame, then reused
    torch.testing.assert_close(first, second, rtol=0, atol=0)
    torch.testing.assert_close(first, run(plain), rtol=0, atol=0)


def test_ready_clouds_pass_through():
    from lerobot_policy_lift3d.processor_lift3d import Lift3DDepthToCloudStep

    step = Lift3DDepthToCloudStep(calibration=calibration_dict("depth_mm_image"),
                                  num_points=NUM_POINTS)
    cloud = torch.rand(2, NUM_POINTS, 3)
    out = step.observation({"observation.pointcloud": cloud})
    assert out["observation.pointcloud"] is cloud
    with pytest.raises(KeyError, match="no depth feature"):
        step.observation({"observation.state": torch.zeros(2, 7)})
