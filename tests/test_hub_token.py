"""``HF_TOKEN`` is honoured by downloads: the stand-in hub gates its repos behind a token."""

from __future__ import annotations

import pytest
from test_model_hub import CLIP_REPO, _same_vit, tiny_clip  # noqa: F401 - fixture

from lift3d_rl.models.backbones import build_backbone
from lift3d_rl.models.hub import WeightsUnavailableError
from lift3d_rl.testing.hub import reload_hub_settings

TOKEN = "hf_standin_0123456789"


def _resolves(hub):
    return [r for r in hub.requests if "/resolve/" in r.path]


def test_hf_token_is_sent_with_every_hub_request(stand_in_hub, tiny_clip, monkeypatch):  # noqa: F811
    source, path = tiny_clip
    stand_in_hub.add_file(CLIP_REPO, "model.safetensors", path)
    stand_in_hub.require_token(TOKEN)
    monkeypatch.setenv("HF_TOKEN", TOKEN)
    reload_hub_settings()
    _same_vit(build_backbone("tiny_clip", pretrained=True), source)
    assert _resolves(stand_in_hub)
    assert {r.authorization for r in _resolves(stand_in_hub)} == {f"Bearer {TOKEN}"}


def test_without_hf_token_a_gated_repo_names_the_way_in(stand_in_hub, tiny_clip):  # noqa: F811
    _, path = tiny_clip
    stand_in_hub.add_file(CLIP_REPO, "model.safetensors", path)
    stand_in_hub.require_token(TOKEN)  # the fixture removed HF_TOKEN from the environment
    with pytest.raises(WeightsUnavailableError, match=r"gated repo.*HF_TOKEN"):
        build_backbone("tiny_clip", pretrained=True)
    assert all(r.authorization == "" for r in _resolves(stand_in_hub))
