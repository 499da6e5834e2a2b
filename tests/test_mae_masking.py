"""Affordance-guided masking: affordance first, exact ratio, seeded, the over-ratio rule."""

from __future__ import annotations

import pytest
import torch

from lift3d_rl.models.mae import affordance_mask, mask_count, patch_scores, split_indices


def _gen(seed: int = 0) -> torch.Generator:
    return torch.Generator().manual_seed(seed)


def test_affordance_patches_are_always_masked_and_the_ratio_is_exact():
    scores = torch.zeros(64, 49)
    for b in range(64):  # 0..30 affordance patches per frame, at random places
        idx = torch.randperm(49, generator=_gen(b))[: b % 31]
        scores[b, idx] = 0.5 + 0.5 * torch.rand(len(idx), generator=_gen(100 + b))
    mask = affordance_mask(scores, 0.75, 0.5, _gen())
    assert mask.dtype == torch.bool and mask.shape == (64, 49)
    assert mask_count(49, 0.75) == 37 and (mask.sum(1) == 37).all()
    assert mask[scores > 0.5].all()  # every affordance patch is masked


def test_background_is_masked_at_random_and_seeded():
    scores = torch.zeros(2000, 16)
    scores[:, 0] = 1.0
    a = affordance_mask(scores, 0.5, 0.5, _gen(3))
    assert torch.equal(a, affordance_mask(scores, 0.5, 0.5, _gen(3)))
    assert not torch.equal(a, affordance_mask(scores, 0.5, 0.5, _gen(4)))
    assert a[:, 0].all()
    freq = a[:, 1:].float().mean(0)  # 7 of the 15 background patches, uniformly
    assert torch.allclose(freq, torch.full((15,), 7 / 15), atol=0.05)


def test_more_affordance_than_the_ratio_masks_the_highest_scores():
    scores = torch.linspace(0.55, 1.0, 16).unsqueeze(0).repeat(3, 1)  # all 16 are affordance
    mask = affordance_mask(scores, 0.75, 0.5, _gen())
    assert (mask.sum(1) == 12).all()
    assert mask[:, 4:].all() and not mask[:, :4].any()  # the 4 lowest stay visible
    ties = affordance_mask(torch.ones(500, 16), 0.75, 0.5, _gen())  # equal scores: random
    assert (ties.sum(1) == 12).all() and ties.float().mean(0).min() > 0.6


def test_no_affordance_is_plain_random_masking():
    mask = affordance_mask(torch.zeros(4, 49), 0.75, 0.5, _gen())
    assert (mask.sum(1) == 37).all()
    assert len({tuple(r.tolist()) for r in mask}) == 4


def test_patch_scores_average_the_resized_map():
    pixel = torch.zeros(1, 8, 8)
    pixel[0, :4, :2] = 1.0  # half of the top-left 4x4 patch
    assert patch_scores(pixel, 8, 4).tolist() == [[0.5, 0.0, 0.0, 0.0]]
    coarse = torch.tensor([[[1.0, 0.0], [0.0, 0.0]]])  # CLIP-grid map, resized bilinearly
    s = patch_scores(coarse, 8, 4)
    assert s[0, 0] > 0.5 > s[0, 3] and torch.isclose(s[0, 1], s[0, 2])
    with pytest.raises(ValueError, match="multiple"):
        patch_scores(pixel, 9, 4)


def test_split_indices_and_ratio_errors():
    mask = torch.tensor([[True, False, True, False], [False, True, True, False]])
    vis, msk = split_indices(mask)
    assert vis.tolist() == [[1, 3], [0, 3]] and msk.tolist() == [[0, 2], [1, 2]]
    with pytest.raises(ValueError, match="same number"):
        split_indices(torch.tensor([[True, False], [True, True]]))
    with pytest.raises(ValueError, match="mask_ratio"):
        mask_count(49, 1.0)
