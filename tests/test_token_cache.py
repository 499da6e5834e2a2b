"""The token cache: cached FPS centres + kNN groups give exactly the live tokens and training."""

from __future__ import annotations

import dataclasses
import warnings

import pytest
import torch
from test_model_policy import SIZES, batch, build, env_cfg, tiny_cfg
from test_training_toys import tiny_bc_config, toy_data_factory

from lift3d_rl import keys
from lift3d_rl.config import BCConfig, EncoderConfig, EnvConfig, PolicyConfig
from lift3d_rl.models import make_policy
from lift3d_rl.models import token_cache as tc
from lift3d_rl.models import tokenizer as tok
from lift3d_rl.models.tokenizer import PointTokenizer
from lift3d_rl.training import make_loss
from lift3d_rl.training.bc import BCObjective


def cloud(b: int = 3, n: int = 128, seed: int = 0) -> torch.Tensor:
    return torch.rand(b, n, 3, generator=torch.Generator().manual_seed(seed)) * 2 - 1


@pytest.mark.parametrize("stages", [1, 2, 3, 4])
def test_indexed_tokenizer_equals_live_with_its_gradients(stages):
    torch.manual_seed(0)
    tok = PointTokenizer(32, num_tokens=8, knn=8, num_stages=stages)
    pts = cloud()
    index = tok.neighbourhoods(pts)
    assert index.shape == (3, tok.index_size(128)) and index.dtype == torch.int64
    live_tokens, live_centres = tok(pts)
    live_tokens.square().sum().backward()
    live_grads = [p.grad.clone() for p in tok.parameters()]
    tok.zero_grad()
    tokens, centres = tok(pts, index.to(torch.int16))  # the cache's storage dtype
    tokens.square().sum().backward()
    assert torch.equal(tokens, live_tokens) and torch.equal(centres, live_centres)
    for p, g in zip(tok.parameters(), live_grads, strict=True):
        assert torch.equal(p.grad, g)


def test_a_wrong_index_is_rejected_naming_the_fix():
    tok = PointTokenizer(32, num_tokens=8, knn=8)
    pts = cloud()
    with pytest.raises(ValueError, match="recompute the token cache"):
        tok(pts, torch.zeros(3, tok.index_size(128) - 1, dtype=torch.long))


def test_policy_reads_the_index_from_the_batch_and_evaluation_needs_none(monkeypatch):
    policy = build()
    td = batch((5,))
    live = policy(td.clone())[keys.ACTION]
    assert tc.attach_token_index(td, policy)
    assert td[keys.TOKEN_INDEX].dtype == torch.int16
    stage = policy.encoder.tokenize.tokenizer.stages[0]

    def no_search(*a):
        raise AssertionError("FPS/kNN ran although the batch has the index")

    monkeypatch.setattr(stage, "groups", no_search)
    assert torch.equal(policy(td.clone())[keys.ACTION], live)
    assert keys.TOKEN_INDEX not in policy.in_keys  # env observations need no index
    with pytest.raises(AssertionError, match="FPS/kNN ran"):  # no index: searched live
        policy(td.exclude(keys.TOKEN_INDEX))
    assert tc.attach_token_index(batch((2, 3)), policy) is False  # histories: live


def _objective(tmp_path, mode: str) -> BCObjective:
    cfg: BCConfig = tiny_bc_config(tmp_path, **{"env.num_points": 64})
    cfg.data.token_cache = mode
    cfg.policy = PolicyConfig(encoder=EncoderConfig(backbone="tiny", num_tokens=8, knn=8))
    cfg.policy.head.hidden = [16]
    torch.manual_seed(0)
    policy = make_policy(cfg.policy, EnvConfig(num_points=64), **SIZES)
    train, val = toy_data_factory(cfg.env, cfg.data)
    return BCObjective(cfg, policy, train, val)


def test_training_with_the_cache_is_bit_identical_to_live(tmp_path):
    cached, live = _objective(tmp_path, "memory"), _objective(tmp_path, "off")
    assert cached.token_cache == "memory"
    assert cached.train_data.get(keys.TOKEN_INDEX, None) is not None
    assert live.token_cache == "off" and live.train_data.get(keys.TOKEN_INDEX, None) is None
    g = torch.Generator().manual_seed(1)
    for step in range(3):
        idx = torch.randint(0, cached.train_data.batch_size[0], (8,), generator=g)
        a = cached.update(cached.train_data[idx], step)
        b = live.update(live.train_data[idx], step)
        assert torch.equal(a["loss"], b["loss"])
    for (name, p), q in zip(cached.model.named_parameters(), live.model.parameters(),
                            strict=True):
        assert torch.equal(p, q), name
    loss_c, loss_l = make_loss(cached.model), make_loss(live.model)
    assert torch.equal(loss_c(cached.val_data)["loss_bc"], loss_l(live.val_data)["loss_bc"])


def test_augmentation_and_policies_without_a_tokenizer_bypass_the_cache(tmp_path):
    cfg = tiny_bc_config(tmp_path)
    assert tc.cache_mode(cfg) == "memory"
    cfg.data.augment = {"jitter": 0.01}  # the hook an augmentation option sets
    assert tc.cache_mode(cfg) == "off"
    cfg.data.augment = dataclasses.make_dataclass("Aug", [("enabled", bool)])(False)
    assert tc.cache_mode(cfg) == "memory"
    cfg.data.token_cache = "sometimes"
    with pytest.raises(ValueError, match=r"data.token_cache.*'memory', 'disk', 'off'"):
        tc.cache_mode(cfg)
    from test_training_toys import toy_policy_factory

    train, _ = toy_data_factory(cfg.env, cfg.data)
    assert tc.attach_token_index(train, toy_policy_factory(cfg)) is False


def test_disk_cache_is_reused_and_invalidated_by_tokenizer_settings(tmp_path, monkeypatch):
    policy = build()
    td = batch((6,))
    assert tc.attach_token_index(td, policy, cache_dir=tmp_path)
    files = list(tmp_path.glob("*.pt"))
    assert len(files) == 1 and not list(tmp_path.glob("*.tmp*"))
    first = td[keys.TOKEN_INDEX].clone()

    def boom(*a, **k):
        raise AssertionError("recomputed although the cache file matches")

    with monkeypatch.context() as m:
        m.setattr(tc, "token_index", boom)
        again = batch((6,))
        tc.attach_token_index(again, policy, cache_dir=tmp_path)
        assert torch.equal(again[keys.TOKEN_INDEX], first)
    # other clouds or other tokenizer settings: another key
    tc.attach_token_index(batch((6,), seed=1), policy, cache_dir=tmp_path)
    other = make_policy(tiny_cfg(knn=8), env_cfg(), **SIZES)
    tc.attach_token_index(batch((6,)), other, cache_dir=tmp_path)
    assert len(list(tmp_path.glob("*.pt"))) == 3
    # a corrupted file is detected and replaced
    files[0].write_bytes(b"not a tensor")
    fixed = batch((6,))
    with pytest.warns(UserWarning, match="damaged.*cannot be read"):
        tc.attach_token_index(fixed, policy, cache_dir=tmp_path)
    assert torch.equal(fixed[keys.TOKEN_INDEX], first)
    assert torch.equal(torch.load(files[0])["index"], first)


def _flip_a_byte_of_the_index(path, index: torch.Tensor) -> None:
    """Flip one bit of the stored index itself (not of the zip's bookkeeping)."""
    data = bytearray(path.read_bytes())
    raw = index.numpy().tobytes()
    start = data.find(raw)
    assert start >= 0, "the index's bytes are not stored as is"
    data[start + len(raw) // 2 + 1] ^= 0x10  # the high byte of an int16 entry mid-index
    path.write_bytes(bytes(data))


def test_a_flipped_byte_in_a_cache_file_is_detected_and_recomputed(tmp_path):
    policy = build()
    clean = batch((6,))
    tc.attach_token_index(clean, policy, cache_dir=tmp_path)
    (path,) = tmp_path.glob("*.pt")
    _flip_a_byte_of_the_index(path, clean[keys.TOKEN_INDEX])
    again = batch((6,))
    with pytest.warns(UserWarning, match=r"token cache file .* damaged \(its digest does not"):
        tc.attach_token_index(again, policy, cache_dir=tmp_path)
    assert torch.equal(again[keys.TOKEN_INDEX], clean[keys.TOKEN_INDEX])
    # the file was replaced by an intact one: it now loads without a warning
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        third = batch((6,))
        tc.attach_token_index(third, policy, cache_dir=tmp_path)
    assert torch.equal(third[keys.TOKEN_INDEX], clean[keys.TOKEN_INDEX])
    assert [p.name for p in tmp_path.iterdir()] == [path.name]  # no temporary left


# every setting the index depends on, each changed from tiny_cfg()/env_cfg()'s value
KEY_SETTINGS = {
    "normalize": ({"normalize": "unit_sphere"}, None),
    "num_tokens": ({"num_tokens": 8}, None),
    "knn": ({"knn": 8}, None),
    "tokenizer_stages": ({"tokenizer_stages": 2}, None),
    "crop_low": ({}, {"crop_low": [-0.6, 0.3, -0.1]}),
    "crop_high": ({}, {"crop_high": [0.6, 1.0, 0.4]}),
}


def _policy_with(encoder: dict, env: dict | None):
    torch.manual_seed(0)
    return make_policy(tiny_cfg(**encoder), dataclasses.replace(env_cfg(), **(env or {})),
                       **SIZES)


@pytest.mark.parametrize("setting", sorted(KEY_SETTINGS))
def test_every_setting_that_changes_the_index_changes_the_cache_key(setting):
    encoder, env = KEY_SETTINGS[setting]
    base, other = tc.find_tokenize(build()), tc.find_tokenize(_policy_with(encoder, env))
    pts = batch((2,))[keys.POINT_CLOUD]
    if setting in ("normalize", "crop_low"):  # the setting really changes the index
        assert not torch.equal(tc.token_index(base, pts), tc.token_index(other, pts))
    assert tc.cache_key(base, pts) != tc.cache_key(other, pts)
    assert tc.cache_key(base, pts) == tc.cache_key(tc.find_tokenize(build(seed=1)), pts)


@pytest.mark.parametrize("backend", ["FPS_BACKEND", "KNN_BACKEND"])
def test_the_search_backends_are_part_of_the_cache_key(backend, monkeypatch):
    tokenize = tc.find_tokenize(build())
    pts = batch((2,))[keys.POINT_CLOUD]
    key = tc.cache_key(tokenize, pts)
    monkeypatch.setattr(tok, backend, "torch")
    assert tc.cache_key(tokenize, pts) != key
    # the cloud count and size too
    monkeypatch.undo()
    assert tc.cache_key(tokenize, pts[:1]) != key
    assert tc.cache_key(tokenize, pts[:, :128]) != key


def test_runs_with_another_normalize_do_not_share_a_disk_cache(tmp_path):
    data = batch((6,))
    workspace, sphere = build(), _policy_with({"normalize": "unit_sphere"}, None)
    a, b = data.clone(), data.clone()
    tc.attach_token_index(a, workspace, cache_dir=tmp_path)
    tc.attach_token_index(b, sphere, cache_dir=tmp_path)
    assert len(list(tmp_path.glob("*.pt"))) == 2
    live = tc.token_index(tc.find_tokenize(sphere), data[keys.POINT_CLOUD])
    assert torch.equal(b[keys.TOKEN_INDEX], live)
    assert not torch.equal(b[keys.TOKEN_INDEX], a[keys.TOKEN_INDEX])
