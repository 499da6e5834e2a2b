"""Pretrained weights through the hub, against a loopback stand-in (never the internet).

Files are served at the real repo ids and file names timm / the baselines use; tiny
models stand in for the big ones, except in the paper-preset test (full ViT-B/32).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from safetensors.torch import load_file, save_file

from lift3d_rl.config import EncoderConfig, EnvConfig
from lift3d_rl.models import backbones
from lift3d_rl.models.backbones import BACKBONES, BackboneSpec, build_backbone
from lift3d_rl.models.encoders import build_encoder
from lift3d_rl.models.encoders import image as image_mod
from lift3d_rl.models.hub import WeightsUnavailableError
from lift3d_rl.testing.hub import reload_hub_settings
from lift3d_rl.testing.weights import random_timm_state

ROOT = Path(__file__).resolve().parents[1]
CLIP_REPO = "timm/vit_base_patch32_clip_224.openai"
TINY = BACKBONES["tiny"].kwargs


@pytest.fixture
def tiny_clip(monkeypatch, tmp_path):
    """A tiny ViT registered under CLIP B/32's timm tag, and its weights file."""
    import timm

    monkeypatch.setitem(
        BACKBONES, "tiny_clip", BackboneSpec("vit_base_patch32_clip_224", "openai", TINY)
    )
    torch.manual_seed(7)
    source = timm.create_model("vit_base_patch32_clip_224", **TINY)  # with its 512-d head
    path = tmp_path / "served" / "model.safetensors"
    path.parent.mkdir()
    save_file(source.state_dict(), str(path))
    return source, path


def _offline(monkeypatch) -> None:
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    reload_hub_settings()


def _same_vit(a: torch.nn.Module, b: torch.nn.Module) -> None:
    torch.testing.assert_close(a.pos_embed, b.pos_embed)
    torch.testing.assert_close(a.blocks[1].attn.qkv.weight, b.blocks[1].attn.qkv.weight)
    torch.testing.assert_close(a.norm.bias, b.norm.bias)


def test_download_into_empty_cache_then_cache_only(stand_in_hub, tiny_clip, tmp_path):
    source, path = tiny_clip
    stand_in_hub.add_file(CLIP_REPO, "model.safetensors", path)
    loaded = build_backbone("tiny_clip", pretrained=True)
    _same_vit(loaded, source)
    files = [(r.method, r.path) for r in stand_in_hub.requests if r.path != "/api/agent-harnesses"]
    assert files[0] == ("HEAD", f"/{CLIP_REPO}/resolve/main/model.safetensors")
    assert files[1][0] == "GET" and files[1][1].startswith("/_lfs/")  # the LFS redirect
    assert len(files) == 2 and all("hf_hub" in r.user_agent for r in stand_in_hub.requests
                                   if r.path in (f[1] for f in files))
    cache = tmp_path / "hf_home" / "hub"  # HF_HOME's standard layout
    assert len(list(cache.glob("models--timm--*/snapshots/*/model.safetensors"))) == 1
    n = len(stand_in_hub.requests)
    again = build_backbone("tiny_clip", pretrained=True)  # cache first: no request at all
    assert len(stand_in_hub.requests) == n
    stand_in_hub.stop()
    _same_vit(build_backbone("tiny_clip", pretrained=True), again)


def test_safetensors_missing_falls_back_to_the_bin_file(stand_in_hub, tiny_clip, tmp_path):
    source, path = tiny_clip
    bin_path = tmp_path / "pytorch_model.bin"
    torch.save(load_file(str(path)), bin_path)
    stand_in_hub.add_file(CLIP_REPO, "pytorch_model.bin", bin_path)
    _same_vit(build_backbone("tiny_clip", pretrained=True), source)
    heads = [r.path.split("/")[-1] for r in stand_in_hub.requests if r.method == "HEAD"]
    assert heads == ["model.safetensors", "pytorch_model.bin"]  # timm's order


@pytest.mark.parametrize(
    ("name", "first_file"),
    [("tiny_clip", f"{CLIP_REPO}/model.safetensors"),
     ("lift3d_official_clip", "jiayueru/Lift3d/lift3d_clip_base.pth")],
)
def test_unreachable_hub_and_empty_cache_is_one_clear_error(
    stand_in_hub, tiny_clip, no_hub_backoff, monkeypatch, name, first_file
):
    stand_in_hub.stop()
    with pytest.raises(WeightsUnavailableError) as err:
        build_backbone(name, pretrained=True)
    msg = str(err.value)
    assert f"{first_file}: not in the cache, and the hub could not be reached" in msg
    assert "ConnectError" in msg or "Connection refused" in msg
    assert "policy.encoder.checkpoint=" in msg and "policy.encoder.pretrained=false" in msg
    assert name in msg and "HF_ENDPOINT" in msg
    assert err.value.__cause__ is None and err.value.__suppress_context__  # no hub traceback
    assert len(err.value.tried) == 1  # no second try over a dead network
    _offline(monkeypatch)
    with pytest.raises(WeightsUnavailableError, match="HF_HUB_OFFLINE=1"):
        build_backbone(name, pretrained=True)
    assert stand_in_hub.requests == []


def test_missing_repo_and_missing_files_are_named(stand_in_hub, tiny_clip):
    with pytest.raises(WeightsUnavailableError, match="repo not found"):
        build_backbone("tiny_clip", pretrained=True)
    stand_in_hub.add_repo(CLIP_REPO)
    with pytest.raises(WeightsUnavailableError) as err:
        build_backbone("tiny_clip", pretrained=True)
    tried = [source.split("/")[-1] for source, _ in err.value.tried]
    assert tried == ["model.safetensors", "pytorch_model.bin"]
    assert all("404" in reason for _, reason in err.value.tried)


def test_offline_mode_never_contacts_the_hub(stand_in_hub, tiny_clip, monkeypatch):
    source, path = tiny_clip
    stand_in_hub.add_file(CLIP_REPO, "model.safetensors", path)
    _offline(monkeypatch)
    with pytest.raises(WeightsUnavailableError, match="HF_HUB_OFFLINE=1"):
        build_backbone("tiny_clip", pretrained=True)
    assert stand_in_hub.requests == []
    monkeypatch.delenv("HF_HUB_OFFLINE")
    reload_hub_settings()
    build_backbone("tiny_clip", pretrained=True)  # fills the cache
    n = len(stand_in_hub.requests)
    _offline(monkeypatch)
    _same_vit(build_backbone("tiny_clip", pretrained=True), source)
    assert len(stand_in_hub.requests) == n


def test_image_vit_baseline_downloads(stand_in_hub, tiny_clip, monkeypatch):
    source, path = tiny_clip
    stand_in_hub.add_file(CLIP_REPO, "model.safetensors", path)
    cfg = EncoderConfig(name="image_vit", backbone="tiny_clip", pretrained=True, update="frozen")
    enc = build_encoder(cfg, EnvConfig(image_size=64))
    fc1 = enc.backbone.blocks[0].mlp.fc1.weight
    torch.testing.assert_close(fc1, source.blocks[0].mlp.fc1.weight)
    assert enc(torch.zeros(2, 64, 64, 3, dtype=torch.uint8)).shape == (2, 128)


def test_r3m_and_vc1_download_their_public_copies(stand_in_hub, monkeypatch, tmp_path):
    torch.manual_seed(0)
    off = EncoderConfig(name="r3m", backbone="tiny", update="frozen")
    r3m_src = build_encoder(off, EnvConfig(image_size=64)).backbone
    r3m_file = tmp_path / "r3m_18.pt"
    torch.save({"r3m": {f"module.convnet.{k}": v for k, v in r3m_src.state_dict().items()}},
               r3m_file)
    url = stand_in_hub.add_url("r3m_18.pt", r3m_file)
    monkeypatch.setitem(image_mod.R3M_ARCHS, "tiny_hub",
                        image_mod.ArchSpec("tiny_resnet", strip_prefixes=("module.convnet.",),
                                           url=url))
    r3m = build_encoder(EncoderConfig(name="r3m", backbone="tiny_hub", pretrained=True,
                                      update="frozen"), EnvConfig(image_size=64))
    torch.testing.assert_close(r3m.backbone.conv1.weight, r3m_src.conv1.weight)
    assert (tmp_path / "torch_home" / "hub" / "checkpoints" / "r3m_18.pt").is_file()

    vc1_arch = image_mod.VC1_ARCHS["tiny"]
    vc1_src = build_encoder(EncoderConfig(name="vc1", backbone="tiny", update="frozen"),
                            EnvConfig(image_size=64)).backbone
    vc1_file = tmp_path / "pytorch_model.bin"
    state = {**vc1_src.state_dict(), "decoder_embed.weight": torch.zeros(2),
             "mask_token": torch.zeros(1)}  # MAE parts, skipped
    torch.save({"model": state}, vc1_file)
    stand_in_hub.add_file("facebook/vc1-base", "pytorch_model.bin", vc1_file)
    monkeypatch.setitem(image_mod.VC1_ARCHS, "tiny_hub", image_mod.ArchSpec(
        vc1_arch.timm_name, vc1_arch.kwargs, vc1_arch.strip_prefixes, vc1_arch.ignore_prefixes,
        hub=("facebook/vc1-base", "pytorch_model.bin")))
    vc1 = build_encoder(EncoderConfig(name="vc1", backbone="tiny_hub", pretrained=True,
                                      update="frozen"), EnvConfig(image_size=64))
    torch.testing.assert_close(vc1.backbone.pos_embed, vc1_src.pos_embed)

    stand_in_hub.stop()  # both from their caches now
    cfg = EncoderConfig(name="r3m", backbone="tiny_hub", pretrained=True, update="frozen")
    torch.testing.assert_close(build_encoder(cfg, EnvConfig(image_size=64)).backbone.conv1.weight,
                               r3m_src.conv1.weight)
    with pytest.raises(ValueError, match="no pretrained weights"):
        build_encoder(EncoderConfig(name="r3m", backbone="tiny", pretrained=True), EnvConfig())


def test_every_pretrained_entry_names_a_hub_copy():
    for name, spec in backbones.BACKBONES.items():
        if spec.has_weights and spec.source == backbones.TIMM:
            repo, files = backbones.timm_hub_files(spec.timm_id)
            assert repo.startswith("timm/") and files[0].endswith(".safetensors"), name
    table = image_mod._vit_backbones()
    assert "lift3d_official_clip" not in table
    assert backbones.timm_hub_files(table["clip_vit_b16"].timm_id)[0] == (
        "timm/vit_base_patch16_clip_224.openai")
    assert image_mod.VC1_ARCHS["vit_l16"].hub == ("facebook/vc1-large", "pytorch_model.bin")
    assert image_mod.R3M_ARCHS["resnet50"].url.endswith("/r3m/r3m_50.pt")


# --- the paper preset, end to end against the stand-in -------------------------------

_PAPER_BUILD = """
import json, sys
import torch
from hydra import compose, initialize_config_dir
from safetensors.torch import load_file
from lift3d_rl.config import register_configs
from lift3d_rl.models import make_policy
from lift3d_rl.training.run import as_bc_config

register_configs()
with initialize_config_dir(sys.argv[1], version_base="1.3"):
    cfg = as_bc_config(compose("paper"))
policy = make_policy(cfg.policy, cfg.env, action_dim=4, state_dim=4)
vit = policy.encoder.backbone
served = load_file(sys.argv[2])
pairs = [(vit.pos_embed, "pos_embed"), (vit.blocks[5].mlp.fc1.weight, "blocks.5.mlp.fc1.weight"),
         (vit.norm.weight, "norm.weight")]
err = max((ours - served[key].float()).abs().max().item() for ours, key in pairs)
lora = sum(p.numel() for n, p in vit.named_parameters() if "lora" in n and p.requires_grad)
print(json.dumps({"err": err, "lora": lora, "backbone": cfg.policy.encoder.backbone}))
"""


@pytest.fixture(scope="module")
def clip_b32_file(tmp_path_factory):
    """Random OpenAI-CLIP-B/32-shaped weights in timm's layout (with the 512-d head).

    Stored as float16 (half the bytes to serve; timm casts on load), values exact in fp32.
    """
    path = tmp_path_factory.mktemp("clip") / "model.safetensors"
    save_file(random_timm_state("vit_base_patch32_clip_quickgelu_224", seed=11,
                                dtype=torch.float16), str(path))
    return path


def test_paper_preset_downloads_and_builds(stand_in_hub, clip_b32_file, tmp_path):
    """``--config-name paper`` on a fresh machine with (stand-in) internet: it downloads."""
    stand_in_hub.add_file(CLIP_REPO, "model.safetensors", clip_b32_file)
    env = {k: v for k, v in os.environ.items() if k != "HF_HUB_OFFLINE"}
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT / "src"), env.get("PYTHONPATH", "")])
    # A fresh interpreter: huggingface_hub reads HF_ENDPOINT / HF_HOME from the environment.
    out = subprocess.run(
        [sys.executable, "-c", _PAPER_BUILD, str(ROOT / "recipes" / "conf"), str(clip_b32_file)],
        capture_output=True, text=True, timeout=300, env=env, cwd=tmp_path,
    )
    assert out.returncode == 0, out.stderr[-3000:]
    result = json.loads(out.stdout.strip().splitlines()[-1])
    assert result["backbone"] == "clip_vit_b32" and result["err"] == 0.0 and result["lora"] > 0
    downloads = [r.path for r in stand_in_hub.requests if r.method == "GET" and "_lfs" in r.path]
    assert len(downloads) == 1
    assert list((tmp_path / "hf_home" / "hub").glob("models--timm--*/snapshots/*/*.safetensors"))
