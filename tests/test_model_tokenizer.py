"""The point tokenizer: real FPS centres, per-sample computation, permutation behaviour."""

from __future__ import annotations

import pytest
import torch

from lift3d_rl.geometry import farthest_point_sample, gather
from lift3d_rl.models.tokenizer import PointTokenizer, neighbour_max


def cloud(b: int = 3, n: int = 256, seed: int = 0) -> torch.Tensor:
    return torch.rand(b, n, 3, generator=torch.Generator().manual_seed(seed)) * 2 - 1


def small_tokenizer(**kwargs) -> PointTokenizer:
    torch.manual_seed(0)
    kwargs = {"num_tokens": 16, "knn": 16, **kwargs}
    return PointTokenizer(32, **kwargs)


@pytest.mark.parametrize(
    ("stages", "widths", "schedule"),
    [
        (1, [8], [16]),
        (2, [8, 16], [32, 16]),
        (3, [8, 16, 32], [64, 32, 16]),
        (4, [8, 16, 32, 64], [128, 64, 32, 16]),
    ],
)
def test_stage_schedule_widths_and_shapes(stages, widths, schedule):
    tok = small_tokenizer(num_stages=stages)
    assert tok.widths == widths
    assert tok.centre_schedule(256) == schedule
    tokens, centres = tok(cloud())
    assert tokens.shape == (3, 16, 32) and centres.shape == (3, 16, 3)
    assert isinstance(tok.proj, torch.nn.Linear) == (widths[-1] != 32)


def test_paper_widths_for_vit_b():
    tok = PointTokenizer(768)
    assert tok.widths == [192, 384, 768] and tok.centre_schedule(1024) == [512, 256, 128]
    assert PointTokenizer(768, num_stages=4).widths[-1] == 1536


def test_centres_are_distinct_input_points_from_real_fps():
    pts = cloud()
    tok = small_tokenizer(num_stages=1)
    _, centres = tok(pts)
    expected = gather(pts, farthest_point_sample(pts, 16, backend="torch"))
    torch.testing.assert_close(centres, expected)
    for b in range(3):
        assert torch.unique(centres[b], dim=0).shape[0] == 16


def test_deterministic_and_batch_independent_in_train_mode():
    tok = small_tokenizer().train()
    pts = cloud(b=4)
    tokens, centres = tok(pts)
    again, _ = tok(pts)
    assert torch.equal(tokens, again)
    for b in range(4):
        alone, alone_c = tok(pts[b : b + 1])
        torch.testing.assert_close(alone[0], tokens[b], rtol=1e-5, atol=1e-5)
        torch.testing.assert_close(alone_c[0], centres[b])


def test_permuting_points_only_changes_sampling_order():
    """FPS starts at index 0: keep that point first, shuffle the rest -> same tokens."""
    tok = small_tokenizer()
    pts = cloud(b=1, seed=3)
    perm = torch.cat([torch.zeros(1, dtype=torch.long), 1 + torch.randperm(255)])
    tokens, centres = tok(pts)
    tokens_p, centres_p = tok(pts[:, perm])
    torch.testing.assert_close(centres_p, centres)
    torch.testing.assert_close(tokens_p, tokens, rtol=1e-5, atol=1e-5)


def test_neighbour_max_matches_amax_in_value_and_gradient():
    feats = torch.randn(2, 40, 6, requires_grad=True)
    idx = torch.randint(0, 40, (2, 9, 12), generator=torch.Generator().manual_seed(1))
    fast = neighbour_max(feats, idx)
    (fast * torch.arange(6.0)).sum().backward()
    grad_fast = feats.grad.clone()
    feats.grad = None
    ref = gather(feats, idx).amax(dim=2)
    (ref * torch.arange(6.0)).sum().backward()
    torch.testing.assert_close(fast, ref)
    torch.testing.assert_close(grad_fast, feats.grad)


def test_gradients_reach_every_tokenizer_parameter():
    tok = small_tokenizer()
    tokens, _ = tok(cloud())
    tokens.square().sum().backward()
    missing = [n for n, p in tok.named_parameters() if p.grad is None or not p.grad.any()]
    assert missing == []


def test_bad_inputs_raise_with_the_fix():
    with pytest.raises(ValueError, match="tokenizer_stages"):
        PointTokenizer(32, num_stages=5)
    with pytest.raises(ValueError, match="num_tokens"):
        small_tokenizer()(cloud(n=8))
    with pytest.raises(ValueError, match=r"\(B, N, 3\)"):
        small_tokenizer()(torch.rand(2, 64, 4))


def test_fast_fps_backend_matches_the_torch_reference():
    pts = cloud(b=2, n=300, seed=5)
    ref = farthest_point_sample(pts, 50, start=3, backend="torch")
    assert torch.equal(farthest_point_sample(pts, 50, start=3, backend="fpsample"), ref)
    assert torch.equal(farthest_point_sample(pts, 50, start=3, backend="auto"), ref)
    with pytest.raises(ValueError, match="'torch', 'fpsample', 'triton', 'auto'"):
        farthest_point_sample(pts, 50, backend="cuda")


def test_fast_knn_backend_matches_the_torch_reference():
    from lift3d_rl.geometry import knn

    pts = cloud(b=2, n=300, seed=6)
    query = pts[:, :40]
    ref = knn(query, pts, 16, backend="torch")
    assert torch.equal(knn(query, pts, 16, backend="numpy"), ref)
    assert torch.equal(knn(query, pts, 16, backend="auto"), ref)
    assert torch.equal(knn(query, pts[:, :16], 16, backend="numpy"), knn(query, pts[:, :16], 16))
    with pytest.raises(ValueError, match="'torch', 'numpy', 'auto'"):
        knn(query, pts, 16, backend="faiss")
