"""Per-point colour as an optional point feature (``policy.encoder.use_color``).

The PointNet-style encoders (pointnet, pointnet_lite, pointnet2, dp3_encoder) read
``point_rgb`` as 3 more channels when asked; Lift3D (xyz tokenizer + lifted ViT) ignores it
and says so; a dataset or env without colour is a clear error naming the option.
"""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from tensordict import TensorDict

from lift3d_rl import keys
from lift3d_rl.config import (
    EncoderConfig,
    EnvConfig,
    EvalConfig,
    HeadConfig,
    LoggerConfig,
    OptimConfig,
    PolicyConfig,
)
from lift3d_rl.models.checks import color_problems, policy_problems
from lift3d_rl.models.encoders import build_encoder
from lift3d_rl.models.policy import make_policy
from lift3d_rl.threads import torch_threads

COLOR_ENCODERS = ("pointnet", "pointnet_lite", "pointnet2", "dp3_encoder")
N = 64
GOLDEN = Path(__file__).parent / "golden" / "dp3"


@pytest.fixture(autouse=True)
def _one_thread():
    with torch_threads(1):
        yield


def _env(**kw) -> EnvConfig:
    return EnvConfig(num_points=N, crop_low=[-0.5, -0.5, 0.0], crop_high=[0.5, 0.5, 0.5], **kw)


def _build(name: str, use_color: bool = True):
    torch.manual_seed(0)
    return build_encoder(EncoderConfig(name=name, use_color=use_color), _env()).eval()


def _clouds(batch: int = 3, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    return torch.rand(batch, N, 3, generator=g) - 0.5, torch.rand(batch, N, 3, generator=g)


@pytest.mark.parametrize("name", COLOR_ENCODERS)
def test_colour_encoders_read_colour_when_asked(name):
    enc = _build(name)
    assert enc.in_keys == [keys.POINT_CLOUD, keys.POINT_RGB] and enc.in_channels == 6
    xyz, rgb = _clouds()
    rgb.requires_grad_(True)
    out = enc(xyz, rgb)
    out.square().sum().backward()
    assert rgb.grad is not None and (rgb.grad.abs().sum(-1) > 0).float().mean() > 0.05
    with torch.no_grad():
        single = enc(xyz[0], rgb[0])
    assert out.shape == (3, enc.embed_dim)
    torch.testing.assert_close(single, out[0].detach(), atol=1e-5, rtol=1e-4)
    rgb = rgb.detach()
    with pytest.raises(ValueError, match=r"use_color=true but got no point colours "
                                         r"\('point_rgb'\).*use_color=false"):
        enc(xyz)
    with pytest.raises(ValueError, match=r"point colours \(3, 64, 2\) do not match"):
        enc(xyz, rgb[..., :2])
    plain = _build(name, use_color=False)
    assert plain.in_keys == [keys.POINT_CLOUD] and plain.in_channels == 3
    with pytest.raises(ValueError, match="without colour.*use_color=true"):
        plain(xyz, rgb)


def _count(module: torch.nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())


def test_colour_layouts_follow_the_sources():
    # DP3's PointNetEncoderXYZRGB with use_layernorm + final_norm=layernorm (its dp3.yaml):
    # 6-64-128-256-512 (LN + ReLU after the first three), Linear(512, 64) + LayerNorm(64)
    dp3 = _build("dp3_encoder")
    assert _count(dp3) == (6 * 64 + 64 + 128) + (64 * 128 + 128 + 256) + (
        128 * 256 + 256 + 512) + (256 * 512 + 512) + (512 * 64 + 64 + 128) == 207_232
    assert not isinstance(dp3.mlp[-1], torch.nn.ReLU)  # no norm/ReLU after the last layer
    # PointNet (normal_channel=True): the input T-Net reads 6 channels, turns xyz; MLP 1 reads 6
    pn = _build("pointnet")
    assert pn.input_transform.mlp[0].in_features == 6 and pn.mlp1[0].in_features == 6
    assert pn.input_transform.k == 3
    # PointNet++: the colour is SA1's point feature (offset 3 + colour 3)
    assert _build("pointnet2").levels[0].mlp[0].in_features == 6
    assert _count(_build("pointnet_lite")) - _count(_build("pointnet_lite", False)) == 3 * 64


def test_lift3d_ignores_colour_and_says_so(capsys):
    enc = build_encoder(EncoderConfig(name="lift3d", backbone="tiny", num_tokens=16, knn=8,
                                      use_color=True), _env())
    assert enc.in_keys == [keys.POINT_CLOUD]
    assert "use_color=true is ignored by the lift3d encoder" in capsys.readouterr().out


def test_feedforward_policy_reads_colour_from_the_tensordict():
    cfg = PolicyConfig(encoder=EncoderConfig(name="pointnet_lite", use_color=True),
                       head=HeadConfig(hidden=[16]))
    policy = make_policy(cfg, _env(), action_dim=4, state_dim=4)
    xyz, rgb = _clouds(5)
    td = TensorDict({keys.POINT_CLOUD: xyz, keys.POINT_RGB: rgb,
                     keys.ROBOT_STATE: torch.zeros(5, 4)}, batch_size=[5])
    assert policy(td)[keys.ACTION].shape == (5, 4)
    assert keys.POINT_RGB in policy.in_keys


def test_colour_config_problems_name_the_fix():
    diff = PolicyConfig(name="diffusion", encoder=EncoderConfig(name="dp3_encoder",
                                                                 use_color=True))
    assert any("use_color=true is not supported with policy.name=diffusion" in p
               for p in policy_problems(diff))
    enc = EncoderConfig(name="pointnet", use_color=True)
    assert color_problems(enc, EnvConfig()) == [
        "policy.encoder.use_color=true: pointnet reads per-point colour, which the env does "
        "not emit; set env.point_rgb=true (a lit RGB render) or policy.encoder.use_color=false"]
    assert color_problems(enc, EnvConfig(point_rgb=True)) == []
    assert color_problems(EncoderConfig(name="lift3d", use_color=True), EnvConfig()) == []


def _offline(dataset: Path, run: Path, use_color: bool):
    from lift3d_rl.config import OfflineBCConfig

    return OfflineBCConfig(
        dataset=str(dataset), run_dir=str(run),
        policy=PolicyConfig(encoder=EncoderConfig(name="dp3_encoder", use_color=use_color),
                            head=HeadConfig(name="mlp", hidden=[16])),
        optim=OptimConfig(batch_size=8, epochs=1, lr=1e-3), eval=EvalConfig(every_epochs=1),
        logger=LoggerConfig(backend="csv", exp_name="colour"), replay_episodes=1)


def test_offline_training_on_dp3_colours_and_the_error_without_them(tmp_path):
    pytest.importorskip("zarr")
    from lift3d_rl.data.recordings import ImportSettings
    from lift3d_rl.data.recordings.dp3_zarr import import_zarr
    from lift3d_rl.training.offline import train_offline

    settings = ImportSettings(num_points=N, val_episodes=1)
    coloured = import_zarr(GOLDEN / "metaworld_box_slide.zarr", tmp_path / "rgb", settings)
    summary = train_offline(_offline(coloured, tmp_path / "run", use_color=True))
    assert summary["steps"] > 0 and torch.isfinite(torch.tensor(summary["best_val_loss"]))
    from lift3d_rl.deploy import load_policy

    with pytest.raises(ValueError, match="reads per-point colour.*deployment does not take "
                                         "yet.*use_color=false"):
        load_policy(tmp_path / "run")  # a clear refusal, not a KeyError at the first act
    plain = import_zarr(GOLDEN / "xyz_box_slide.zarr", tmp_path / "xyz", settings)
    with pytest.raises(ValueError, match=r"xyz has no per-point colour \(point_rgb\); set "
                                         r"policy.encoder.use_color=false, or import"):
        train_offline(_offline(plain, tmp_path / "run2", use_color=True))
