"""Lifting geometry: plane projections land on the matching cells of the 2D grid."""

from __future__ import annotations

import pytest
import torch

from lift3d_rl.models.lifting import (
    MIRROR_PLANES,
    PLANE_SETS,
    PLANES,
    LearnedPositionalEmbedding,
    MultiPlaneLifting,
    sample_grid,
)

G = 7


def cell_coord(index: int) -> float:
    """Face coordinate in [-1, 1] of grid column/row ``index`` (full extent)."""
    return -1.0 + 2.0 * index / (G - 1)


def random_grid(channels: int = 5, seed: int = 0) -> torch.Tensor:
    return torch.randn(channels, G, G, generator=torch.Generator().manual_seed(seed))


def test_front_plane_hits_the_matching_cell_everywhere():
    grid = random_grid()
    lifting = MultiPlaneLifting(1)
    for row in range(G):
        for col in range(G):
            # front face: u = x (columns, left to right), v = z (rows, top = +1)
            centre = torch.tensor([[[cell_coord(col), 0.37, -cell_coord(row)]]])
            torch.testing.assert_close(lifting(centre, grid)[0, 0], grid[:, row, col])


@pytest.mark.parametrize(
    "table, plane",
    [(PLANES, p) for p in PLANES] + [(MIRROR_PLANES, p) for p in MIRROR_PLANES],
)
def test_each_face_maps_its_axes_onto_the_full_grid(table, plane):
    grid = random_grid(seed=1)
    u_axis, v_axis = table[plane]
    planes = torch.tensor([table[plane]])
    row, col = 1, 5
    centre = torch.zeros(3)
    # choose the point whose (u, v) is the centre of cell (row, col)
    for axis in range(3):
        if u_axis[axis]:
            centre[axis] = u_axis[axis] * cell_coord(col)
        if v_axis[axis]:
            centre[axis] = v_axis[axis] * -cell_coord(row)
    uv = torch.einsum("d,pkd->pk", centre, planes)
    torch.testing.assert_close(sample_grid(grid, uv)[0], grid[:, row, col])


def test_six_mirror_planes_average_their_own_cells():
    grid = random_grid(seed=2)
    # x = col 6 (+1), y = col/row 0 (-1), z = row 3 (0): each face reads one exact cell
    centre = torch.tensor([[[1.0, -1.0, 0.0]]])
    expected = torch.stack(
        [
            grid[:, 3, 6],  # front (x, z)
            grid[:, 3, 0],  # back (-x, z)
            grid[:, 3, 6],  # left (-y, z)
            grid[:, 3, 0],  # right (y, z)
            grid[:, 6, 6],  # top (x, y): v = y = -1 -> bottom row
            grid[:, 6, 0],  # bottom (-x, y)
        ]
    ).mean(0)
    torch.testing.assert_close(MultiPlaneLifting(6, "mirror")(centre, grid)[0, 0], expected)


def test_six_position_planes_average_their_own_cells():
    grid = random_grid(seed=2)
    # x = +1 (col/row 6 or 0), y = -1, z = 0 (index 3): each face reads one exact cell
    centre = torch.tensor([[[1.0, -1.0, 0.0]]])
    expected = torch.stack(
        [
            grid[:, 3, 6],  # front (x, z)
            grid[:, 6, 0],  # top (y, -x): u = -1 -> col 0, v = -1 -> bottom row
            grid[:, 0, 3],  # right (z, -y): v = +1 -> top row
            grid[:, 6, 3],  # left (z, y)
            grid[:, 0, 3],  # back (z, x)
            grid[:, 0, 0],  # bottom (y, x)
        ]
    ).mean(0)
    torch.testing.assert_close(MultiPlaneLifting(6)(centre, grid)[0, 0], expected)


def test_between_cells_is_bilinear_and_outside_is_clamped_not_wrapped():
    grid = random_grid(seed=3)
    lifting = MultiPlaneLifting(1)
    half = (cell_coord(2) + cell_coord(3)) / 2
    mid = lifting(torch.tensor([[[half, 0.0, -cell_coord(4)]]]), grid)[0, 0]
    torch.testing.assert_close(mid, (grid[:, 4, 2] + grid[:, 4, 3]) / 2)
    far = lifting(torch.tensor([[[5.0, 0.0, -7.0]]]), grid)[0, 0]
    torch.testing.assert_close(far, grid[:, G - 1, G - 1])  # bottom-right corner, no wrap


def test_token_and_channel_axes_stay_apart():
    """Token t's PE is the mean of the lookups at its own projections (official bug: mixed)."""
    grid = random_grid(channels=11, seed=4)
    centres = torch.rand(3, 9, 3) * 2 - 1
    lifting = MultiPlaneLifting(6)
    out = lifting(centres, grid)
    assert out.shape == (3, 9, 11)
    for b in range(3):
        for t in range(9):
            one = lifting(centres[b, t].view(1, 1, 3), grid)[0, 0]
            torch.testing.assert_close(out[b, t], one)


def test_moving_one_token_changes_only_its_embedding():
    grid = random_grid(seed=5)
    lifting = MultiPlaneLifting(6)
    centres = torch.rand(2, 16, 3) * 2 - 1
    moved = centres.clone()
    moved[1, 7] = torch.tensor([0.9, -0.8, 0.1])
    before, after = lifting(centres, grid), lifting(moved, grid)
    changed = (before - after).abs().amax(-1) > 0
    expected = torch.zeros(2, 16, dtype=torch.bool)
    expected[1, 7] = True
    assert torch.equal(changed, expected)


def test_permuting_tokens_permutes_embeddings():
    grid = random_grid(seed=6)
    lifting = MultiPlaneLifting(4)
    centres = torch.rand(1, 20, 3) * 2 - 1
    perm = torch.randperm(20, generator=torch.Generator().manual_seed(0))
    torch.testing.assert_close(lifting(centres[:, perm], grid), lifting(centres, grid)[:, perm])


@pytest.mark.parametrize("num_planes", sorted(PLANE_SETS))
def test_plane_subsets_follow_the_paper(num_planes):
    assert len(MultiPlaneLifting(num_planes).plane_names) == num_planes
    assert MultiPlaneLifting(num_planes).plane_names[0] == "front"


def test_bad_plane_count_names_the_choices():
    with pytest.raises(ValueError, match=r"\[1, 2, 4, 6\]"):
        MultiPlaneLifting(3)


def test_gradient_reaches_the_grid():
    grid = random_grid().requires_grad_(True)
    MultiPlaneLifting(6)(torch.rand(2, 4, 3) * 2 - 1, grid).sum().backward()
    assert grid.grad is not None and grid.grad.abs().sum() > 0


def test_learned_embedding_shapes():
    pe = LearnedPositionalEmbedding(24)
    assert pe(torch.rand(2, 5, 3), None).shape == (2, 5, 24)
