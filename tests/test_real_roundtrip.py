"""MetaWorld episodes exported as a "real" LeRobot recording and imported back.

The export is what a robot with a depth camera records: uint16 millimetre depth (0 where
the camera sees nothing), the camera's OpenCV intrinsics and camera-to-world pose in a
calibration file. Imported back, the clouds must match the simulator path's clouds within
the depth quantisation, and a policy trained on the import must behave like one trained
on the original demonstrations (same data, same seeds).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from lift3d_rl import keys
from lift3d_rl.cameras import CameraCalibration, CameraRig, backproject
from lift3d_rl.config import DataConfig, EncoderConfig, EnvConfig, HeadConfig, PolicyConfig
from lift3d_rl.data.lerobot.depth import quantize_depth
from lift3d_rl.data.lerobot.recordings import import_lerobot
from lift3d_rl.data.lerobot.writer import write_lerobot
from lift3d_rl.data.recordings import (
    CloudBuilder,
    ImportSettings,
    RecordedEpisode,
    load_real_dataset,
)
from lift3d_rl.data.recordings.actions import ActionLayout

pytestmark = pytest.mark.mujoco

ENV = EnvConfig(task="reach", camera="corner", image_size=64, num_points=128,
                max_episode_steps=30)


def sim_camera(env_cfg: EnvConfig):
    from lift3d_rl.envs import make_env
    from lift3d_rl.envs.cameras import camera_from_mujoco
    from lift3d_rl.envs.stack import gym_env_of

    env = make_env(env_cfg, seed=0)
    try:
        env.reset()
        sim = gym_env_of(env).unwrapped
        return camera_from_mujoco(sim.model, sim.data, env_cfg.camera, env_cfg.image_size,
                                  env_cfg.image_size)
    finally:
        env.close()


@pytest.fixture(scope="module")
def roundtrip(tmp_path_factory):
    from lift3d_rl.data import collect_demos, load_split
    from lift3d_rl.envs import resolve_env_config

    tmp = tmp_path_factory.mktemp("roundtrip")
    data_cfg = DataConfig(root=str(tmp / "demos"), train_episodes=2, val_episodes=1,
                          store_depth=True, max_retries=5, min_success_steps=0)
    collect_demos(ENV, data_cfg, progress=False)
    env_cfg = resolve_env_config(ENV)
    orig = {s: load_split(env_cfg, data_cfg, s) for s in ("train", "val")}
    cam = sim_camera(env_cfg)
    # the robot's view of the same episodes: millimetres, no reading beyond the far range
    cal = CameraRig((CameraCalibration.from_pinhole(cam, "corner", depth_scale=0.001,
                                                depth_range=(0.0, 0.5 * cam.far)),))
    episodes, index = [], 0
    for split in ("train", "val"):
        td = orig[split]
        for e in td.get(keys.EPISODE).unique().tolist():
            ep = td[td.get(keys.EPISODE).flatten() == e]
            episodes.append(RecordedEpisode(
                index=index, source=f"{split} {e}", action=ep.get(keys.ACTION).numpy(),
                state=ep.get(keys.ROBOT_STATE).numpy(),
                depth={"corner": ep.get(keys.DEPTH).numpy()}, task="reach"))
            index += 1
    src = write_lerobot(tmp / "lerobot", episodes, cal, version="v2.1", depth_format="png",
                        max_depth=0.5 * cam.far)
    settings = ImportSettings(num_points=ENV.num_points, crop_low=env_cfg.crop_low,
                              crop_high=env_cfg.crop_high, actions=ActionLayout(),
                              normalization="none", val_episode_ids=[index - 1],
                              store_depth=True)
    out = import_lerobot(src, tmp / "imported", settings)
    return env_cfg, cam, orig, load_real_dataset(out), src


def test_imported_clouds_match_the_simulator_within_quantisation(roundtrip):
    env_cfg, cam, orig, ds, src = roundtrip

    cal = CameraRig.load(src / "meta" / "calibration.yaml")
    builder = CloudBuilder(cal, env_cfg.num_points, crop_low=env_cfg.crop_low,
                           crop_high=env_cfg.crop_high)
    sim_depth = orig["train"].get(keys.DEPTH).numpy()
    imported = ds.train
    assert imported.batch_size == orig["train"].batch_size
    # recorded depth: within half a millimetre of the simulator's
    np.testing.assert_allclose(imported.get(keys.DEPTH).numpy()[sim_depth < 0.5 * cam.far],
                               sim_depth[sim_depth < 0.5 * cam.far], atol=0.5e-3 + 1e-6)
    ray_len = float(np.linalg.norm(cam.rays_world(), axis=0).max())
    tol = 0.5e-3 * ray_len + 1e-6  # half a depth unit along the longest ray
    worst, mismatch = 0.0, 0
    for t in range(0, sim_depth.shape[0], 5):
        sim = backproject(sim_depth[t], cam, low=env_cfg.crop_low, high=env_cfg.crop_high)
        raw = quantize_depth(sim_depth[t], 0.001, 0.5 * cam.far)
        real = builder.per_pixel([cal.cameras[0].to_metres(raw)]).numpy()
        both = np.isfinite(sim).all(1) & np.isfinite(real).all(1)
        worst = max(worst, float(np.abs(sim[both] - real[both]).max()))
        mismatch += int((np.isfinite(sim).all(1) != np.isfinite(real).all(1)).sum())
        # the sampled clouds: every imported point lies on the simulator's surface
        pts = imported.get(keys.POINT_CLOUD)[t]
        sim_valid = torch.from_numpy(sim[np.isfinite(sim).all(1)])
        nearest = (pts[:, None] - sim_valid[None]).norm(dim=-1).amin(1)
        assert float(nearest.max()) <= tol
        # and covers it like the simulator's own sample does
        ref = orig["train"].get(keys.POINT_CLOUD)[t]
        chamfer = float((ref[:, None] - pts[None]).norm(dim=-1).amin(1).mean())
        assert chamfer < 0.01, chamfer
    assert worst <= tol
    assert mismatch <= 0.002 * sim_depth[0].size * (sim_depth.shape[0] // 5 + 1)  # box edges


def _train(policy_cfg, env_cfg, train, steps: int, seed: int = 0):
    from lift3d_rl.models import make_policy
    from lift3d_rl.training import make_loss

    torch.manual_seed(seed)
    policy = make_policy(policy_cfg, env_cfg, action_dim=4, state_dim=4)
    loss = make_loss(policy)
    opt = torch.optim.Adam(policy.parameters(), lr=1e-3)
    gen = torch.Generator().manual_seed(seed)
    for _ in range(steps):
        batch = train[torch.randint(train.batch_size[0], (16,), generator=gen)]
        opt.zero_grad()
        loss(batch)["loss_bc"].backward()
        opt.step()
    policy.eval()
    return policy


def test_policy_trained_on_the_import_behaves_like_the_original(roundtrip):
    env_cfg, _, orig, ds, _ = roundtrip
    policy_cfg = PolicyConfig(encoder=EncoderConfig(name="pointnet_lite"),
                              head=HeadConfig(name="mlp", hidden=[64, 64]))
    keep = [keys.POINT_CLOUD, keys.ROBOT_STATE, keys.ACTION]
    a = _train(policy_cfg, env_cfg, orig["train"].select(*keep), 60)
    b = _train(policy_cfg, ds.env_config(), ds.train.select(*keep), 60)
    c = _train(policy_cfg, env_cfg, orig["train"].select(*keep), 60, seed=1)  # the yardstick
    val = orig["val"].select(*keep)
    with torch.no_grad():
        pa, pb, pc = (p(val.exclude(keys.ACTION)).get(keys.ACTION) for p in (a, b, c))
        fit_a = float((a(orig["train"].select(*keep).exclude(keys.ACTION)).get(keys.ACTION)
                       - orig["train"].get(keys.ACTION)).square().mean())
        fit_b = float((b(ds.train.select(*keep).exclude(keys.ACTION)).get(keys.ACTION)
                       - ds.train.get(keys.ACTION)).square().mean())
    target = val.get(keys.ACTION)
    mse_a, mse_b = float((pa - target).square().mean()), float((pb - target).square().mean())
    base = float((orig["train"].get(keys.ACTION) - orig["train"].get(keys.ACTION).mean(0))
                 .square().mean())
    gap_import, gap_seed = float((pa - pb).abs().mean()), float((pa - pc).abs().mean())
    print(f"fit {fit_a:.4f} / {fit_b:.4f} (base {base:.4f}); val mse {mse_a:.4f} / {mse_b:.4f}; "
          f"mean |pa - pb| {gap_import:.4f}, other seed {gap_seed:.4f}")
    assert fit_a < 0.6 * base and fit_b < 0.6 * base  # both learned the demonstrations
    assert abs(mse_a - mse_b) <= 0.25 * mse_a
    # the import changes the trained policy less than another training seed does
    assert gap_import < gap_seed


def _rollout(env_cfg: EnvConfig, actions: torch.Tensor) -> list:
    from lift3d_rl.envs import make_env

    env = make_env(env_cfg, seed=0)
    try:
        td = env.reset()
        out = [td.clone()]
        for a in actions:
            td = env.step(td.set(keys.ACTION, a))["next"]
            out.append(td.clone())
        return out
    finally:
        env.close()


# the simulator's own two cameras agree: the cross-camera heuristic must stay quiet on them
@pytest.mark.filterwarnings("error:.*cameras disagree")
def test_two_metaworld_cameras_fuse_and_import_as_two_calibrated_cameras(tmp_path):
    from lift3d_rl.envs import resolve_env_config

    base = resolve_env_config(EnvConfig(task="reach", camera="corner", image_size=96,
                                        num_points=256, max_episode_steps=10, keep_depth=True))
    actions = torch.rand(4, 4, generator=torch.Generator().manual_seed(0)) * 2 - 1
    names = ["corner", "corner2"]
    single = {c: _rollout(dataclasses.replace(base, camera=c), actions) for c in names}
    fused = _rollout(dataclasses.replace(base, camera=names), actions)
    cams = {c: sim_camera(dataclasses.replace(base, camera=c)) for c in names}
    low, high = base.crop_low, base.crop_high
    for t, step in enumerate(fused):
        per = {c: backproject(single[c][t].get(keys.DEPTH).numpy(), cams[c], low=low, high=high)
               for c in names}
        per = {c: torch.from_numpy(p[np.isfinite(p).all(1)]) for c, p in per.items()}
        # the fused cloud samples the union of both cameras' clouds, and both contribute
        assert int(step.get(keys.NUM_VALID_POINTS)) == sum(len(p) for p in per.values())
        pts = step.get(keys.POINT_CLOUD)
        near = {c: (pts[:, None] - p[None]).norm(dim=-1).amin(1) for c, p in per.items()}
        assert float(torch.minimum(*near.values()).max()) < 1e-6
        assert all(int((d < 1e-6).sum()) > 0.1 * len(pts) for d in near.values())
        # both cameras see the gripper at the same place (their extrinsics agree; the two
        # views of its sides put the centres of its points ~2 cm apart)
        ee = step.get(keys.PRIVILEGED_STATE)[:3]
        near_ee = [p[(p - ee).norm(dim=-1) < 0.08] for p in per.values()]
        assert all(len(p) >= 5 for p in near_ee)
        assert float((near_ee[0].mean(0) - near_ee[1].mean(0)).norm()) < 0.04
    # the same frames recorded by two calibrated "real" cameras as LeRobot's default depth
    # video (millimetres, then 12-bit log codes), imported: the fused clouds lie on the
    # simulator's surfaces within half a millimetre plus half a code
    cal = CameraRig(tuple(
        CameraCalibration.from_pinhole(cams[c], c, depth_scale=0.001,
                                       depth_range=(0, 0.5 * cams[c].far)) for c in names))
    ep = RecordedEpisode(index=0, source="sim", task="reach",
                         action=np.concatenate([actions.numpy(), np.zeros((1, 4))]),
                         depth={c: np.stack([s.get(keys.DEPTH).numpy() for s in single[c]])
                                for c in names})
    src = write_lerobot(tmp_path / "two", [ep, dataclasses.replace(ep, index=1)], cal,
                        version="v3.0", depth_format="video", max_depth=0.5 * cams["corner"].far)
    out = import_lerobot(src, tmp_path / "imp", ImportSettings(
        num_points=256, crop_low=low, crop_high=high, actions=ActionLayout(),
        val_episode_ids=[1]), state_key=None)
    imported = load_real_dataset(out).train
    # a point just outside the crop can move inside by its quantisation: compare with the
    # simulator's surface a little beyond the crop box too
    margin_low, margin_high = np.asarray(low) - 0.005, np.asarray(high) + 0.005
    for t in range(len(fused)):
        union = torch.cat([torch.from_numpy(
            (lambda p: p[np.isfinite(p).all(1)])(
                backproject(single[c][t].get(keys.DEPTH).numpy(), cams[c], low=margin_low,
                            high=margin_high)))
            for c in names])
        pts = imported.get(keys.POINT_CLOUD)[t]
        # half a log code at 2 m (the crop box is nearer to both cameras than that)
        half_code = 0.5 * (2.0 + 3.5) * (np.log(13.5) - np.log(3.51)) / 4095
        tol = (0.5e-3 + half_code) * max(
            float(np.linalg.norm(cams[c].rays_world(), axis=0).max()) for c in names) + 1e-6
        assert float((pts[:, None] - union[None]).norm(dim=-1).amin(1).max()) <= tol


def test_camera_list_override_names_one_fused_dataset():
    from omegaconf import OmegaConf

    from lift3d_rl.config import BCConfig
    from lift3d_rl.data.signature import dataset_dir
    from lift3d_rl.data.storage import collect_command
    from lift3d_rl.envs.transforms.fuse import camera_names
    from lift3d_rl.training.run import as_bc_config, validate_config

    cfg = as_bc_config(OmegaConf.merge(OmegaConf.structured(BCConfig), OmegaConf.from_dotlist(
        ["env.camera=[corner,corner2]", "env.task=reach"])))
    validate_config(cfg)
    assert cfg.env.camera == ["corner", "corner2"]
    assert dataset_dir(cfg.env, cfg.data).name == "reach_corner+corner2_1024pts_224px"
    assert "'env.camera=[corner,corner2]'" in collect_command(cfg.env, cfg.data)
    with pytest.raises(ValueError, match="distinct names"):
        camera_names(["corner", "corner"])
