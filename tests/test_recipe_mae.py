"""The stage-1 recipe: presets, a smoke run, bit-exact resume, and the hand-off to stage 2."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch
from test_data_frames import make_frames
from test_recipe_bc import _compose, _recipe

from lift3d_rl import metrics as M
from lift3d_rl.data.frames.store import write_frames
from lift3d_rl.runs import RunDir, load_checkpoint
from lift3d_rl.training.logger import read_metrics_csv
from lift3d_rl.training.mae import as_pretrain_config

SIZE = 96  # tiny ViT (patch 32): 3 x 3 patches


@pytest.fixture(scope="module")
def frames_dir(tmp_path_factory) -> Path:
    """24 + 8 random frames at 96 px with simulator-style affordance masks."""
    root = tmp_path_factory.mktemp("frames")
    splits = {"train": make_frames(24, SIZE), "val": make_frames(8, SIZE, 1)}
    return write_frames(root / "toy", splits,
                        tasks=["push the cube", "open the drawer"], source="test", signature={})


def _tiny(frames: Path, run_dir: Path, *extra: str) -> list[str]:
    return ["frames.source=path", f"frames.path={frames}", f"frames.image_size={SIZE}",
            "mae.decoder_dim=32", "mae.decoder_depth=1", "mae.decoder_heads=2",
            "optim.batch_size=8", "optim.epochs=2", "eval.every_epochs=1", "eval.grid_frames=2",
            f"run_dir={run_dir}", "logger.backend=csv", *extra]


def test_presets_compose_to_the_schema():
    quick = as_pretrain_config(_compose("pretrain_mae", []))
    assert (quick.mae.backbone, quick.affordance.source, quick.mae.target) == ("tiny", "sim",
                                                                                "depth")
    assert quick.mae.mask_ratio == 0.75 and quick.mae.distill and quick.device == "cpu"
    assert quick.frames.source == "metaworld" and not quick.frames.fast_rgb
    paper = as_pretrain_config(_compose("pretrain_paper", []))
    assert (paper.mae.backbone, paper.mae.pretrained, paper.affordance.source) == (
        "clip_vit_b32", True, "clip")
    assert (paper.affordance.threshold, paper.mae.decoder_dim, paper.mae.decoder_depth) == (
        0.5, 512, 8)
    assert paper.frames.tasks == [] and paper.frames.every == 9
    lora = paper.mae.lora  # the official stage-1 layout (lift3d_clip_base.pth)
    assert (lora.rank, lora.alpha, lora.rslora, lora.dropout, lora.targets, lora.train_extra) == (
        2, 1.0, True, 0.25, "qkv_separate", [])


def test_smoke_run_writes_every_output(frames_dir, tmp_path):
    cfg = _compose("pretrain_mae", _tiny(frames_dir, tmp_path / "r"))
    summary = _recipe("pretrain_mae").main(cfg)
    run = RunDir(tmp_path / "r")
    for p in (run.config, run.last, run.best, run.metrics, run.summary,
              run.checkpoints / "encoder.pt", run.root / "reconstructions.png"):
        assert p.is_file() and p.stat().st_size > 0, p
    rows = read_metrics_csv(run.metrics)
    assert [r[M.EPOCH] for r in rows] == [1, 2] and rows[-1][M.STEP] == 6
    for key in (M.TRAIN_LOSS, M.TRAIN_LOSS_RECON, M.TRAIN_LOSS_DISTILL, M.VAL_LOSS,
                M.VAL_LOSS_RECON, M.VAL_AFFORDANCE_FRACTION):
        assert all(key in r for r in rows), key
    assert summary == json.loads(run.summary.read_text())
    assert summary["best_val_loss"] == min(r[M.VAL_LOSS] for r in rows)
    assert summary["train_frames"] == 24 and summary["val_frames"] == 8
    assert 0 < summary["affordance_patch_fraction"] < 1
    assert summary["parameters_trainable"] < summary["parameters_total"]
    assert load_checkpoint(run.best)["counters"]["best_score"] == summary["best_val_loss"]


def test_resume_is_bit_exact(frames_dir, tmp_path):
    over = ["mae.lora.dropout=0.3", "eval.grid_frames=0"]
    main = _recipe("pretrain_mae").main
    main(_compose("pretrain_mae", _tiny(frames_dir, tmp_path / "a", "optim.max_steps=5", *over)))
    part = _tiny(frames_dir, tmp_path / "b", *over)
    main(_compose("pretrain_mae", [*part, "optim.max_steps=2"]))
    main(_compose("pretrain_mae", [*part, "optim.max_steps=5", f"resume={tmp_path / 'b'}"]))
    a = load_checkpoint(RunDir(tmp_path / "a").last)
    b = load_checkpoint(RunDir(tmp_path / "b").last)
    assert a["counters"]["step"] == b["counters"]["step"] == 5
    for k in a["model"]:
        assert torch.equal(a["model"][k], b["model"][k]), k
    ea = torch.load(tmp_path / "a/checkpoints/encoder.pt", weights_only=True)["model"]
    eb = torch.load(tmp_path / "b/checkpoints/encoder.pt", weights_only=True)["model"]
    assert all(torch.equal(ea[k], eb[k]) for k in ea)


def test_random_masking_and_bad_settings(frames_dir, tmp_path):
    main = _recipe("pretrain_mae").main
    out = main(_compose("pretrain_mae", _tiny(frames_dir, tmp_path / "r",
                                              "affordance.source=random", "mae.target=rgb",
                                              "optim.max_steps=1")))
    assert out["affordance_patch_fraction"] == 0.0 and out["target"] == "rgb"
    with pytest.raises(ValueError, match="affordance.source"):
        main(_compose("pretrain_mae", _tiny(frames_dir, tmp_path / "s", "affordance.source=cilp")))
    with pytest.raises(ValueError, match="frames.source"):
        main(_compose("pretrain_mae", _tiny(frames_dir, tmp_path / "t", "frames.source=oxe")))


def test_stage1_encoder_hands_over_to_stage2_with_a_fresh_adapter(frames_dir, tmp_path):
    from lift3d_rl.models import LiftedViT, make_policy
    from lift3d_rl.models.backbones import build_backbone
    from lift3d_rl.models.backbones import load_backbone_weights as load_backbone
    from lift3d_rl.training.run import as_bc_config

    _recipe("pretrain_mae").main(_compose("pretrain_mae", _tiny(
        frames_dir, tmp_path / "r", "optim.max_steps=3", "optim.lr=0.05")))
    encoder = tmp_path / "r" / "checkpoints" / "encoder.pt"
    stage1 = torch.load(encoder, weights_only=True)["model"]
    plain = build_backbone("tiny")
    assert not torch.equal(plain.blocks[0].attn.qkv.weight, stage1["blocks.0.attn.qkv.weight"])
    cfg = as_bc_config(_compose("quickstart", [f"policy.encoder.checkpoint={encoder}",
                                              "policy.encoder.update=lora",
                                              "env.num_points=256", "policy.encoder.num_tokens=16",
                                              "policy.encoder.knn=8"]))
    policy = make_policy(cfg.policy, cfg.env, action_dim=4, state_dim=4)
    backbone = next(m for m in policy.modules() if isinstance(m, LiftedViT)).backbone
    qkv = backbone.blocks[0].attn.qkv
    assert torch.equal(qkv.base_layer.weight, stage1["blocks.0.attn.qkv.weight"])  # merged
    assert all((p == 0).all() for n, p in backbone.named_parameters() if "lora_B" in n)  # fresh
    trainable = {n for n, p in backbone.named_parameters() if p.requires_grad}
    assert trainable and all("lora_" in n for n in trainable)
    load_backbone(plain, encoder)  # the stage-2 lifted ViT computes the stage-1 function
    x = torch.randn(2, 5, plain.embed_dim)
    with torch.no_grad():
        torch.testing.assert_close(backbone.blocks(x), plain.blocks(x))


@pytest.mark.slow
@pytest.mark.mujoco
def test_end_to_end_rendered_frames_then_bc_with_the_stage1_encoder(tmp_path):
    from test_recipe_bc import TINY

    s1 = _recipe("pretrain_mae").main(_compose("pretrain_mae", [
        f"frames.root={tmp_path}/frames", "frames.tasks=[button-press]", "frames.cameras=[corner]",
        "frames.train_episodes=1", "frames.val_episodes=1", "frames.max_steps=40",
        "frames.every=10", "optim.epochs=1", "optim.batch_size=4", f"run_dir={tmp_path}/s1"]))
    assert s1["train_frames"] == 4 and s1["affordance_patch_fraction"] > 0
    bc = _recipe("bc_metaworld").main(_compose("quickstart", [
        *TINY, f"data.root={tmp_path}/demos", f"run_dir={tmp_path}/bc", "eval.videos=0",
        f"policy.encoder.checkpoint={s1['encoder']}", "policy.encoder.update=lora"]))
    assert bc["steps"] == 3 and 0.0 <= bc["best_success_rate"] <= 1.0


def test_clip_affordance_through_the_recipe(frames_dir, tmp_path):
    from test_mae_model import _tiny_clip

    clip = _tiny_clip(tmp_path / "clip")
    over = _tiny(frames_dir, tmp_path / "r", "affordance.source=clip",
                 f"affordance.clip_model={clip}", "optim.max_steps=1", "eval.grid_frames=1")
    out = _recipe("pretrain_mae").main(_compose("pretrain_mae", over))
    assert out["threshold"] == 0.5 and 0 < out["affordance_patch_fraction"] < 1
    cache = torch.load(tmp_path / "r" / "affordance_clip_train.pt", weights_only=True)
    assert cache["scores"].shape == (24, 9) and len(cache["key"]) == 64
