"""The lifted PE keeps 3D position: mirror sensitivity, recovery, the three plane options."""

from __future__ import annotations

import math

import pytest
import torch
import torch.nn.functional as F

from lift3d_rl.config import EncoderConfig, PolicyConfig
from lift3d_rl.models.checks import policy_problems
from lift3d_rl.models.encoders.lift3d import resolve_lifting
from lift3d_rl.models.lifting import (
    LIFTINGS,
    MIRROR_SETS,
    PLANES,
    POSITION_SETS,
    MultiPlaneLifting,
)
from lift3d_rl.models.lifting_probe import (
    mirror_ratios,
    random_centres,
    random_grid,
    recovery_accuracy,
    sincos_grid,
)

GRIDS = {"sincos": sincos_grid(7, 256), "random": random_grid(7, 256)}

# Measured with 256 channels, 1,000 centres (benchmarks/bench_lifting.py prints 768).
MIN_MIRROR_RATIO = 0.3  # position planes: every axis mirror moves the PE this much
MIN_RECOVERY = 0.9  # position planes, 2/4/6: centres recovered within one lattice step


@pytest.mark.parametrize("grid_name", sorted(GRIDS))
@pytest.mark.parametrize("num_planes", [2, 4, 6])
def test_position_planes_tell_a_centre_from_its_mirror_images(grid_name, num_planes):
    ratios = mirror_ratios(MultiPlaneLifting(num_planes, "position"), GRIDS[grid_name], n=500)
    assert min(ratios) > MIN_MIRROR_RATIO, ratios


@pytest.mark.parametrize("grid_name", sorted(GRIDS))
@pytest.mark.parametrize("num_planes", [2, 4, 6])
def test_position_planes_determine_the_centre(grid_name, num_planes):
    rec = recovery_accuracy(MultiPlaneLifting(num_planes, "position"), GRIDS[grid_name], n=500)
    assert rec.accuracy > MIN_RECOVERY, rec
    assert rec.mean_error < 0.15, rec


def test_one_position_plane_loses_only_its_view_axis():
    lifting = MultiPlaneLifting(1, "position")
    grid = GRIDS["random"]
    ratios = mirror_ratios(lifting, grid, n=300)
    assert ratios[1] == pytest.approx(0.0, abs=1e-6)  # front view: y is the view axis
    assert min(ratios[0], ratios[2]) > MIN_MIRROR_RATIO
    centres = random_centres(50)
    moved = centres.clone()
    moved[:, 1] = -0.3
    torch.testing.assert_close(lifting(centres[None], grid), lifting(moved[None], grid))


@pytest.mark.parametrize("grid_name", sorted(GRIDS))
@pytest.mark.parametrize("num_planes, blind_axes", [(2, (0, 1)), (4, (0, 1)), (6, (0,))])
def test_mirror_option_is_mirror_blind(grid_name, num_planes, blind_axes):
    """The textbook faces, kept for the ablation: exact mirror symmetries (issue 10)."""
    ratios = mirror_ratios(MultiPlaneLifting(num_planes, "mirror"), GRIDS[grid_name], n=300)
    for axis in blind_axes:
        assert ratios[axis] == pytest.approx(0.0, abs=1e-5), ratios
    rec = recovery_accuracy(MultiPlaneLifting(num_planes, "mirror"), GRIDS[grid_name], n=300)
    assert rec.accuracy < 0.6, rec  # half the centres are confused with their mirror image


@pytest.mark.parametrize("grid_name", sorted(GRIDS))
def test_position_recovers_more_than_mirror_and_official(grid_name):
    grid = GRIDS[grid_name]
    acc = {
        name: recovery_accuracy(MultiPlaneLifting(6, name), grid, n=500).accuracy
        for name in LIFTINGS
    }
    assert acc["position"] > acc["mirror"] + 0.3, acc
    assert acc["position"] >= acc["official"], acc


def test_position_faces_are_real_views_of_the_six_cube_faces():
    """Each face is a camera outside the cube, rolled about its axis: never a reflection."""
    normals = set()
    for u, v in PLANES.values():
        n = torch.linalg.cross(torch.tensor(u), torch.tensor(v))
        assert n.abs().sum() == 1.0 and torch.tensor(u).dot(torch.tensor(v)) == 0
        normals.add(tuple(n.tolist()))
    assert len(normals) == 6
    front_u, front_v = PLANES["front"]
    assert torch.linalg.cross(torch.tensor(front_u), torch.tensor(front_v)).tolist() == [0, -1, 0]


def test_plane_sets_are_nested_and_start_with_front():
    for sets in (POSITION_SETS, MIRROR_SETS):
        assert sorted(sets) == [1, 2, 4, 6]
        for small, large in ((1, 2), (2, 4), (4, 6)):
            assert set(sets[small]) < set(sets[large])
        assert sets[1] == ("front",)


def _official_reference(centres: torch.Tensor, grid: torch.Tensor) -> torch.Tensor:
    """The official PCViews.get_pos_2d + grid lookup, written out (token/channel kept apart)."""
    views = [(k * math.pi / 2, 0.0, math.pi / 2) for k in range(4)]
    views += [(0.0, -math.pi / 2, math.pi / 2), (0.0, math.pi / 2, math.pi / 2)]
    out = []
    for a, b, c in views:
        ca, sa, cb, sb = math.cos(a), math.sin(a), math.cos(b), math.sin(b)
        cc, sc = math.cos(c), math.sin(c)
        rx = torch.tensor([[1, 0, 0], [0, ca, -sa], [0, sa, ca]])
        ry = torch.tensor([[cb, 0, sb], [0, 1, 0], [-sb, 0, cb]])
        rz = torch.tensor([[cc, -sc, 0], [sc, cc, 0], [0, 0, 1]])
        rot_mat = (rx @ ry @ rz).T.float()  # euler2mat(angle).transpose(1, 2)
        pts = centres @ rot_mat - torch.tensor([0.0, 0.0, -1.6])  # point_transform
        px = (pts[:, 0] / pts[:, 2] + 1) * 224 / 2 - 0.5  # points2pos_2d, size_x = 1
        py = (pts[:, 1] / pts[:, 2] + 1) * 224 / 2 - 0.5
        xy = torch.stack([2 * px / 223 - 1, 2 * py / 223 - 1], dim=-1)  # bilinear_..._3d_to_2d
        s = F.grid_sample(grid[None], xy[None, :, None], mode="bilinear",
                          padding_mode="zeros", align_corners=True)
        out.append(s[0, :, :, 0].T)
    return torch.stack(out).mean(0)


def test_official_option_matches_the_official_views():
    grid = GRIDS["random"]
    centres = random_centres(200, seed=3) * 0.45  # inside every view: no wrap, no clamp
    ours = MultiPlaneLifting(6, "official")(centres[None], grid)[0]
    torch.testing.assert_close(ours, _official_reference(centres, grid), atol=1e-5, rtol=1e-5)


@pytest.mark.parametrize("num_planes", [1, 2, 4])
def test_official_option_has_six_views_only(num_planes):
    with pytest.raises(ValueError, match="num_planes=6"):
        MultiPlaneLifting(num_planes, "official")


def test_unknown_lifting_names_the_choices():
    with pytest.raises(ValueError, match="policy.encoder.lifting"):
        MultiPlaneLifting(6, "orthographic")


def test_auto_lifting_follows_the_backbone():
    assert resolve_lifting(EncoderConfig(backbone="tiny")) == "position"
    assert resolve_lifting(EncoderConfig(backbone="clip_vit_b32")) == "position"
    assert resolve_lifting(EncoderConfig(backbone="lift3d_official_clip")) == "official"
    pinned = EncoderConfig(backbone="lift3d_official_clip", lifting="mirror")
    assert resolve_lifting(pinned) == "mirror"


def test_validation_names_bad_lifting_settings():
    bad = policy_problems(PolicyConfig(encoder=EncoderConfig(lifting="cube")))
    assert any("policy.encoder.lifting" in p for p in bad)
    four = policy_problems(PolicyConfig(encoder=EncoderConfig(lifting="official", num_planes=4)))
    assert any("num_planes=4" in p for p in four)
    assert policy_problems(PolicyConfig(encoder=EncoderConfig(lifting="official"))) == []
    learned = EncoderConfig(lifting="official", num_planes=4, positional_embedding="learned")
    assert policy_problems(PolicyConfig(encoder=learned)) == []


def test_two_position_planes_collide_only_on_the_documented_plane():
    """Front (x, z) + top (y, -x): (x, y, -y) and (y, x, -x) swap their two lookups."""
    grid, lifting = GRIDS["random"], MultiPlaneLifting(2, "position")
    on = torch.tensor([[[0.3, 0.5, -0.5], [0.5, 0.3, -0.3]]])
    off = torch.tensor([[[0.3, 0.5, -0.2], [0.5, 0.3, -0.3]]])
    pe_on, pe_off = lifting(on, grid)[0], lifting(off, grid)[0]
    torch.testing.assert_close(pe_on[0], pe_on[1])
    assert (pe_off[0] - pe_off[1]).norm() > 0.1 * pe_off[0].norm()
