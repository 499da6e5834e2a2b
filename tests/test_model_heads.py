"""Policy heads and imitation losses."""

from __future__ import annotations

import math

import pytest
import torch
import torch.nn.functional as F

from lift3d_rl.config import HeadConfig
from lift3d_rl.models.heads import BatchNormMLPHead, MLPHead, build_head
from lift3d_rl.models.losses import ActionMSELoss, PoseActionLoss, build_loss


@pytest.mark.parametrize("name", ["mlp", "bn_mlp"])
def test_heads_map_embedding_and_state_to_actions(name):
    head = build_head(HeadConfig(name=name, hidden=[32, 32, 32]), 16, 4, state_dim=4).eval()
    out = head(torch.randn(5, 16), torch.randn(5, 4))
    assert out.shape == (5, 4)
    linears = [m for m in head.modules() if isinstance(m, torch.nn.Linear)]
    assert [lin.in_features for lin in linears] == [20, 32, 32, 32]  # three hidden layers
    assert head(torch.randn(16), torch.randn(4)).shape == (4,)  # unbatched env step


def test_robot_state_changes_the_action():
    head = MLPHead(8, 4, state_dim=4)
    emb = torch.randn(2, 8)
    assert not torch.allclose(head(emb, torch.zeros(2, 4)), head(emb, torch.ones(2, 4)))


def test_bn_head_starts_at_unit_gamma_and_small_init_scales_the_output_layer():
    torch.manual_seed(0)
    ref = BatchNormMLPHead(8, 4, state_dim=4, hidden=[16])
    torch.manual_seed(0)
    small = BatchNormMLPHead(8, 4, state_dim=4, hidden=[16], output_init_scale=0.01)
    assert torch.equal(small.input_norm.weight, torch.ones(12))
    assert torch.equal(small.input_norm.bias, torch.zeros(12))
    torch.testing.assert_close(small.mlp[-1].weight, ref.mlp[-1].weight * 0.01)
    torch.testing.assert_close(small.mlp[0].weight, ref.mlp[0].weight)


def test_head_input_errors():
    head = MLPHead(8, 4, state_dim=4)
    with pytest.raises(ValueError, match="robot state of size 4"):
        head(torch.randn(2, 8))
    with pytest.raises(ValueError, match="expects 8"):
        head(torch.randn(2, 9), torch.randn(2, 4))
    with pytest.raises(ValueError, match="state_dim=0"):
        MLPHead(8, 4)(torch.randn(2, 8), torch.randn(2, 4))
    with pytest.raises(ValueError, match=r"\['bn_mlp', 'ln_mlp', 'mlp'\]"):
        build_head(HeadConfig(name="gru"), 8, 4)


def test_mse_loss():
    pred, target = torch.randn(6, 4), torch.randn(6, 4)
    torch.testing.assert_close(ActionMSELoss()(pred, target), ((pred - target) ** 2).mean())
    with pytest.raises(ValueError, match="differ"):
        ActionMSELoss()(pred, target[:, :3])


def test_pose_loss_terms():
    loss = PoseActionLoss()
    target = torch.tensor([[0.1, 0.2, 0.3, 0.0, 0.0, 0.0, 1.0, 1.0]])
    pred = target.clone()
    pred[0, 3:7] = torch.tensor([0.0, 0.0, 0.0, 3.0])  # same direction, other norm
    pred[0, 7] = 0.0  # logit 0 -> BCE = log 2
    parts = loss.components(pred, target)
    torch.testing.assert_close(parts["translation"], torch.tensor(0.0))
    torch.testing.assert_close(parts["rotation"], torch.tensor(0.0))
    torch.testing.assert_close(parts["gripper"], torch.tensor(math.log(2.0)))
    flipped = pred.clone()
    flipped[0, 3:7] *= -1
    torch.testing.assert_close(loss.components(flipped, target)["rotation"], torch.tensor(2.0))
    invariant = PoseActionLoss(sign_invariant=True)
    torch.testing.assert_close(invariant.components(flipped, target)["rotation"], torch.tensor(0.0))


def test_pose_loss_weights_and_gradients():
    g = torch.Generator().manual_seed(0)
    pred = torch.randn(5, 8, generator=g, requires_grad=True)
    target = torch.cat([torch.randn(5, 7, generator=g), torch.randint(0, 2, (5, 1)).float()], 1)
    loss = PoseActionLoss(weights=(10.0, 0.1, 0.01))
    value = loss(pred, target)
    expected = (
        10 * F.mse_loss(pred[:, :3], target[:, :3])
        + 0.1 * (1 - F.cosine_similarity(pred[:, 3:7], target[:, 3:7], dim=-1)).mean()
        + 0.01 * F.binary_cross_entropy_with_logits(pred[:, 7], target[:, 7])
    )
    torch.testing.assert_close(value, expected)
    value.backward()
    assert pred.grad is not None and pred.grad.abs().sum() > 0
    with pytest.raises(ValueError, match="8 = 3 \\+ 4 \\+ 1"):
        loss(pred[:, :7], target[:, :7])
    with pytest.raises(ValueError, match=r"\['mse', 'pose'\]"):
        build_loss("l1")
