"""Fast guards for bugs that once slipped through the default suite.

Each test ties a computation to its definition at the place the model or loop uses it
(not only to a hand-checked helper), so a plausible one-line bug there fails it:

* the stage-1 reconstruction loss is taken on the *masked* patches of the model's own
  forward, and ``distill_cls`` decides whether the class token is distilled;
* padding a batched (torch-path) cloud maps positions through the valid rows, also when
  the valid points are not the leading rows;
* a current-format checkpoint whose digest was removed is refused, never loaded;
* DP3's denoiser regresses the clean action sequence (``sample``) or the noise
  (``epsilon``), as configured;
* a BC run resumed under a cosine schedule continues the schedule (same lr, same weights);
* the chordal rotation loss and ``action_errors``' ``rot_deg`` on non-symmetric rotations
  (where ``R`` and ``R^T`` differ), against numpy/scipy;
* a mixed batch's instructions stay in batch order (a batch that is no palindrome);
* DP3's normalisers in the checkpoint are the training split's, not the validation's.

Elsewhere: the ready-cloud shortcut of deploy (``test_deploy.py``), the token-cache key and
digest (``test_token_cache.py``), the docstring examples (``test_doctests.py``).
"""

from __future__ import annotations

import warnings

import pytest
import torch
from tensordict import TensorDict

from lift3d_rl import keys

# -- stage 1: reconstruction on the masked patches, distill_cls ----------------------------

MAE_SIZE = 64  # tiny backbone (patch 32): a 2 x 2 grid


def _mae(**kw):
    from lift3d_rl.config import MAEModelConfig
    from lift3d_rl.models.mae import build_mae

    torch.manual_seed(0)
    cfg = MAEModelConfig(decoder_dim=32, decoder_depth=1, decoder_heads=2, **kw)
    return build_mae(cfg, MAE_SIZE)


def _mae_batch():
    g = torch.Generator().manual_seed(0)
    pixels = torch.randint(0, 256, (2, MAE_SIZE, MAE_SIZE, 3), dtype=torch.uint8, generator=g)
    depth = 0.5 + torch.rand(2, MAE_SIZE, MAE_SIZE, generator=g)
    mask = torch.tensor([[True, False, True, False], [False, True, True, False]])
    visible = torch.stack([torch.nonzero(~m).squeeze(-1) for m in mask])
    return pixels, depth, mask, visible


def test_mae_reconstruction_loss_is_on_the_masked_patches_of_the_forward():
    model = _mae(distill=False)
    pixels, depth, mask, visible = _mae_batch()
    out = model(pixels, depth, mask, visible)
    target, valid = model.targets(pixels, depth)
    err = (out["pred"] - target).abs()
    on_masked = err[mask][valid[mask]].mean()
    on_visible = err[~mask][valid[~mask]].mean()
    assert not torch.isclose(on_masked, on_visible)  # the test can tell them apart
    torch.testing.assert_close(out["loss_recon"], on_masked)


@pytest.mark.parametrize("distill_cls", [True, False])
def test_mae_distill_cls_decides_whether_the_class_token_is_distilled(distill_cls):
    from lift3d_rl.models.mae import adapters_disabled

    model = _mae(distill_cls=distill_cls)
    with torch.no_grad():  # move the adapters off zero so student and teacher differ
        for n, p in model.named_parameters():
            if "lora_B" in n:
                p.normal_(0, 0.5)
    pixels, depth, mask, visible = _mae_batch()
    out = model(pixels, depth, mask, visible)
    with torch.no_grad():
        student = model.encoder(pixels, visible)
        with adapters_disabled(model.encoder.vit):
            teacher = model.encoder(pixels, visible)
    diff = (student - teacher).abs()
    with_cls, without_cls = diff.mean(), diff[:, 1:].mean()
    assert not torch.isclose(with_cls, without_cls)
    torch.testing.assert_close(out["loss_distill"], with_cls if distill_cls else without_cls)


# -- FPS padding on the torch path, valid rows not leading ---------------------------------


def _scattered_cloud(m: int, valid_rows: list[int]) -> torch.Tensor:
    pts = torch.full((m, 3), float("nan"))
    pts[valid_rows] = torch.arange(3.0 * len(valid_rows)).reshape(-1, 3) + 1.0
    return pts


@pytest.mark.parametrize("num_points", [12, 3])  # padding (fewer valid) and plain FPS
def test_batched_fps_maps_indices_through_the_valid_rows(num_points):
    from lift3d_rl.envs.transforms import FarthestPointSample

    rows = [[7, 11, 20, 33, 38], [0, 9, 25, 26, 39]]  # never rows 0..4 in order
    clouds = torch.stack([_scattered_cloud(40, r) for r in rows])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        out = FarthestPointSample(num_points)(
            TensorDict({keys.POINT_CLOUD: clouds.clone()}, batch_size=[2]))
    cloud = out[keys.POINT_CLOUD]
    assert cloud.shape == (2, num_points, 3)
    for i in range(2):
        real = {tuple(p) for p in clouds[i, rows[i]].tolist()}
        picked = [tuple(p) for p in cloud[i].tolist()]
        assert set(picked) <= real, "picked a padding (NaN) row or a wrong row"
        assert len(set(picked)) == min(num_points, 5)  # no valid point left out when padding
    assert out[keys.NUM_VALID_POINTS].flatten().tolist() == [5, 5]
    # the torch method on unbatched input takes the same path
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        one = FarthestPointSample(num_points, method="torch")(
            TensorDict({keys.POINT_CLOUD: clouds[0].clone()}))
    assert {tuple(p) for p in one[keys.POINT_CLOUD].tolist()} <= {
        tuple(p) for p in clouds[0, rows[0]].tolist()}


# -- a stripped digest is refused ---------------------------------------------------------


def test_current_format_checkpoint_without_its_digest_is_refused(tmp_path):
    from lift3d_rl.runs import checkpoint as ckpt
    from lift3d_rl.weights import CheckpointCorruptedError, load_weights_file

    model = torch.nn.Linear(3, 2)
    opt = torch.optim.Adam(model.parameters())
    path = ckpt.save_checkpoint(tmp_path / "last.pt", model=model, optimizer=opt,
                                scheduler=None, config={"seed": 0}, counters={"step": 1})
    payload = torch.load(path, weights_only=True)
    assert payload["format_version"] >= 2 and ckpt.INTEGRITY_KEY in payload
    del payload[ckpt.INTEGRITY_KEY]
    stripped = tmp_path / "stripped.pt"
    torch.save(payload, stripped)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a warning instead of the refusal fails too
        with pytest.raises(CheckpointCorruptedError, match="digest is missing"):
            ckpt.load_checkpoint(stripped)
        with pytest.raises(CheckpointCorruptedError, match="digest is missing"):
            load_weights_file(stripped)  # the policy.encoder.checkpoint reader
    ckpt.load_checkpoint(path)  # the intact file loads


# -- DP3's denoising target ---------------------------------------------------------------


@pytest.mark.parametrize("prediction_type", ["sample", "epsilon"])
def test_dp3_denoiser_regresses_the_configured_target(prediction_type):
    import torch.nn.functional as F

    from lift3d_rl.config import EnvConfig, PolicyConfig
    from lift3d_rl.models import make_policy

    cfg = PolicyConfig(name="diffusion")
    cfg.encoder.name = "dp3_encoder"
    d = cfg.diffusion
    d.down_dims, d.step_embed_dim, d.kernel_size, d.groups = [8, 16], 8, 3, 4
    d.horizon, d.action_steps, d.prediction_type = 8, 4, prediction_type
    torch.manual_seed(0)
    dp = make_policy(cfg, EnvConfig(num_points=8), action_dim=4, state_dim=4).diffusion
    g = torch.Generator().manual_seed(1)
    points = torch.rand(3, d.obs_steps, 8, 3, generator=g)
    state = torch.rand(3, d.obs_steps, 4, generator=g)
    actions = torch.rand(3, d.horizon, 4, generator=g) * 2 - 1
    dp.action_norm.fit(actions)
    dp.state_norm.fit(state)
    torch.manual_seed(5)
    loss = dp.loss(points, state, actions)
    torch.manual_seed(5)  # replay the loss's draws: noise first, then the timesteps
    clean = dp.action_norm.normalize(actions)
    noise = torch.randn_like(clean)
    t = torch.randint(0, d.train_timesteps, (3,))
    with torch.no_grad():
        cond = dp.condition(dp.nets, points, state)
        pred = dp.nets["unet"](dp.scheduler.add_noise(clean, noise, t), t, cond)
    want = clean if prediction_type == "sample" else noise
    other = noise if prediction_type == "sample" else clean
    torch.testing.assert_close(loss.detach(), F.mse_loss(pred, want))
    assert not torch.isclose(loss.detach(), F.mse_loss(pred, other))


# -- BC resume continues a cosine schedule --------------------------------------------------


def test_bc_resume_continues_the_cosine_schedule(tmp_path):
    from test_training_toys import (
        make_toy_env,
        tiny_bc_config,
        toy_data_factory,
        toy_policy_factory,
    )

    from lift3d_rl import metrics as M
    from lift3d_rl.runs import RunDir, load_checkpoint
    from lift3d_rl.training import train
    from lift3d_rl.training.logger import read_metrics_csv

    toys = dict(env_factory=make_toy_env, policy_factory=toy_policy_factory,
                data_factory=toy_data_factory)
    over = {"optim.epochs": 2, "optim.schedule": "cosine", "eval.episodes": 1,
            "eval.num_envs": 1, "eval.videos": 0, "eval.every_epochs": 2}
    straight = tiny_bc_config(tmp_path / "a", **over)
    train(straight, **toys)
    part = tiny_bc_config(tmp_path / "b", **over, **{"optim.max_steps": 5})
    train(part, **toys)  # stops mid-way through epoch 1 (8 steps per epoch)
    part.optim.max_steps, part.resume = None, part.run_dir
    train(part, **toys)
    a = load_checkpoint(RunDir(straight.run_dir).last)
    b = load_checkpoint(RunDir(part.run_dir).last)
    assert a["scheduler"]["last_epoch"] == b["scheduler"]["last_epoch"] == 16
    assert a["scheduler"]["_last_lr"] == b["scheduler"]["_last_lr"]
    for k in a["model"]:
        assert torch.equal(a["model"][k], b["model"][k]), k
    lr_a = [r[M.TRAIN_LR] for r in read_metrics_csv(RunDir(straight.run_dir).metrics)]
    lr_b = [r[M.TRAIN_LR] for r in read_metrics_csv(RunDir(part.run_dir).metrics)]
    assert lr_a[-1] == lr_b[-1] < straight.optim.lr


# -- rotations: non-symmetric rotations, checked against scipy ----------------------------

# a 30 degree target about a tilted axis, and a 10 degree error about another tilted axis:
# R and R^T differ, and so do R_pred^T R_target and R_pred R_target
ROT_TARGET = (30.0, [1.0, 2.0, 3.0])
ROT_ERROR = (10.0, [-2.0, 1.0, 0.5])


def _rotvec(deg: float, axis: list[float]):
    import numpy as np

    a = np.asarray(axis) / np.linalg.norm(axis)
    return np.deg2rad(deg) * a


def _target_and_prediction():
    from scipy.spatial.transform import Rotation

    target = Rotation.from_rotvec(_rotvec(*ROT_TARGET))
    pred = Rotation.from_rotvec(_rotvec(*ROT_ERROR)) * target  # 10 degrees away from target
    return target, pred


def test_rotation_loss_is_zero_on_the_target_and_the_chordal_distance_of_the_error():
    import numpy as np

    from lift3d_rl.data.recordings.actions import matrix_to_rot6d, rotation_loss

    target, pred = _target_and_prediction()
    t6 = torch.tensor(matrix_to_rot6d(target.as_matrix())[None])
    p6 = torch.tensor(matrix_to_rot6d(pred.as_matrix())[None])
    assert float(rotation_loss(t6, t6)) == pytest.approx(0.0, abs=1e-10)
    # the squared Frobenius norm of the matrices' difference, computed by numpy
    expected = float(np.square(pred.as_matrix() - target.as_matrix()).sum())
    assert expected == pytest.approx(8 * np.sin(np.deg2rad(ROT_ERROR[0]) / 2) ** 2)
    assert float(rotation_loss(p6, t6)) == pytest.approx(expected, rel=1e-6)


def test_action_errors_rot_deg_is_the_angle_between_prediction_and_target():
    import numpy as np

    from lift3d_rl.data.recordings.actions import ActionLayout, action_errors

    target, pred = _target_and_prediction()
    layout = ActionLayout(rotation="quat_xyzw")
    t = layout.to_training(np.array([[0.5, 0.0, 0.2, *target.as_quat(), 1.0]]))
    p = layout.to_training(np.array([[0.5, 0.0, 0.2, *pred.as_quat(), 1.0]]))
    angle = float(np.rad2deg((pred.inv() * target).magnitude()))  # scipy, not the function
    assert angle == pytest.approx(ROT_ERROR[0], abs=1e-6)
    errs = action_errors(torch.tensor(p), torch.tensor(t), layout)
    assert errs["rot_deg"] == pytest.approx(angle, abs=1e-4)
    assert action_errors(torch.tensor(t), torch.tensor(t), layout)["rot_deg"] < 1e-3


# -- a mixed batch's instructions, in batch order -------------------------------------------


def test_instruction_list_keeps_a_mixed_batchs_order():
    from lift3d_rl.models.conditioning import instruction_list

    texts = ["open the drawer", "press the button", "press the button", "slide the plate"]
    assert instruction_list(texts, 4) == texts  # not a palindrome
    assert instruction_list([texts[:2], texts[2:]], 4) == texts  # nested: row-major
    rows = [TensorDict({}, []) for _ in texts]
    for row, t in zip(rows, texts, strict=True):
        row.set_non_tensor(keys.LANGUAGE_INSTRUCTION, t)
    mixed = torch.stack(rows)  # what a replay sample of several tasks holds
    assert instruction_list(mixed.get(keys.LANGUAGE_INSTRUCTION), 4) == texts
    assert instruction_list("one task", 3) == ["one task"] * 3
    with pytest.raises(ValueError, match="3 instructions for a batch of 4"):
        instruction_list(texts[:3], 4)


# -- DP3's normalisers are fitted on the training split ------------------------------------


def test_dp3_checkpoint_carries_the_training_splits_normaliser_statistics(tmp_path):
    from pathlib import Path

    import test_training_toys as toys
    from test_diffusion_policy import tiny, toy_episode_data

    from lift3d_rl.models.diffusion import LimitsNormalizer
    from lift3d_rl.runs.checkpoint import load_checkpoint
    from lift3d_rl.training import train

    def data_factory(env_cfg, data_cfg):
        train_steps, val_steps = toy_episode_data(env_cfg, data_cfg)
        # a validation split with other statistics: shifted and narrowed
        val_steps[keys.ACTION] = 0.5 * val_steps[keys.ACTION] + 0.25
        val_steps[keys.ROBOT_STATE] = 2.0 * val_steps[keys.ROBOT_STATE] - 1.0
        return train_steps, val_steps

    cfg = toys.tiny_bc_config(tmp_path, **{"policy.name": "diffusion", "torch_threads": 1,
                                           "policy.encoder.name": "dp3_encoder",
                                           "optim.epochs": 1})
    cfg.policy.diffusion = tiny().diffusion
    cfg.eval.episodes, cfg.eval.num_envs, cfg.eval.videos = 1, 1, 0
    train(cfg, env_factory=toys.make_toy_env, data_factory=data_factory)
    state = load_checkpoint(Path(cfg.run_dir) / "checkpoints" / "last.pt")["model"]
    train_steps, val_steps = data_factory(cfg.env, cfg.data)
    for name, key in (("action_norm", keys.ACTION), ("state_norm", keys.ROBOT_STATE)):
        dim = train_steps.get(key).shape[-1]
        want = LimitsNormalizer(dim).fit(train_steps.get(key))
        other = LimitsNormalizer(dim).fit(val_steps.get(key))
        assert not torch.equal(want.offset, other.offset)  # the test can tell them apart
        for stat in ("scale", "offset"):
            got = state[f"actor.module.{name}.{stat}"]
            torch.testing.assert_close(got, getattr(want, stat), msg=f"{name}.{stat}")
