"""The 3D point tokenizer: point cloud -> tokens and token centres.

Stages of farthest point sampling (FPS), k-nearest-neighbour grouping and a shared linear
layer with max-pooling over the neighbours (paper: 3 stages, 1024 -> 512 -> 256 -> 128
centres, k = 64, widths 192 -> 384 -> 768 for ViT-B).

Each stage computes, for centre ``i`` and its neighbours ``j``::

    h_i = LayerNorm(ReLU(max_j [W_f f_j + W_p (p_j - p_i)] + b))

which is a shared Linear on ``concat(f_j, p_j - p_i)`` followed by ReLU and max-pooling.
Because ReLU is monotonic and ``W_p p_i`` does not depend on ``j``, the Linear runs once
per *source point* (not per neighbour), and the max over the neighbours is found without
autograd; gradients then flow through a gather of the arg-max rows. This is the same
function and the same (sub)gradient as the direct form at a fraction of its cost (the
official tokenizer took ~75% of a ViT-B/32 training step).

Normalisation is per token (LayerNorm): no statistics are shared across the batch, so a
sample's tokens do not depend on the other samples, in train and eval mode alike. Centres
come from real, deterministic FPS (start index 0), never random.

The FPS centres and kNN groups of every stage depend only on the cloud, not on any weight:
:meth:`PointTokenizer.neighbourhoods` computes them once as one flat integer tensor (the
"token index", :data:`lift3d_rl.keys.TOKEN_INDEX`), and ``forward(xyz, index)`` reuses it
instead of searching again; the result is bit-identical to the live path. Training caches
it per demonstration cloud (:mod:`lift3d_rl.models.token_cache`).
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import cast

import torch
from torch import nn

from lift3d_rl.geometry import farthest_point_sample, gather, knn

# Faster CPU paths of the shared primitives (same results as the torch reference up to ties).
FPS_BACKEND = "auto"
KNN_BACKEND = "auto"  # numpy argpartition on CPU (~3x faster than topk), topk elsewhere
# Cap on the elements of one no-grad (B, m, k, C) neighbour block (128 MiB of float32).
_BLOCK_ELEMENTS = 1 << 25
# Relative offsets inside a neighbourhood are a few hundredths of the [-1, 1] workspace;
# this gain brings them to O(1) before the position Linear (a fixed, sample-independent scale).
POSITION_GAIN = 5.0


def neighbour_max(features: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """Max of ``features`` over each centre's neighbours, differentiable, memory-light.

    The arg-max is found without autograd, over blocks of centres (each block's
    ``(B, m, k, C)`` neighbour values are gathered and reduced in one ``max``); the result
    is then one differentiable ``gather`` of the winning rows, so the gradient equals
    ``torch.amax``'s while autograd never stores the ``(B, M, k, C)`` block. (A running
    maximum over the ``k`` slots was up to ~1.5x faster on an idle 2-core CPU but 4-50x
    slower on a busy one: its 4k small ops stall on thread synchronisation.)

    Args:
        features: ``(B, N, C)`` per-point values.
        idx: ``(B, M, k)`` neighbour indices into ``N``.

    Returns:
        ``(B, M, C)`` with ``out[b, m, c] = max_j features[b, idx[b, m, j], c]``.
    """
    b, m, k = idx.shape
    c = features.shape[-1]
    source = torch.empty(b, m, c, dtype=torch.long, device=features.device)
    chunk = max(1, _BLOCK_ELEMENTS // max(1, b * k * c))
    with torch.no_grad():
        detached = features.detach()
        for start in range(0, m, chunk):
            sub = idx[:, start : start + chunk]  # (B, m', k)
            arg = gather(detached, sub).max(dim=2).indices  # (B, m', C) slots in k
            source[:, start : start + chunk] = sub.gather(2, arg)
    return torch.gather(features, 1, source)


class TokenizerStage(nn.Module):
    """One FPS + kNN + shared-Linear + max-pool stage.

    Args:
        in_dim: feature width of the previous stage's points.
        width: output token width.
        knn: neighbours per centre (all previous points if there are fewer).
    """

    def __init__(self, in_dim: int, width: int, knn: int) -> None:
        super().__init__()
        self.knn = knn
        self.feature = nn.Linear(in_dim, width)
        self.position = nn.Linear(3, width, bias=False)
        self.norm = nn.LayerNorm(width)

    def groups(self, xyz: torch.Tensor, num_centres: int) -> tuple[torch.Tensor, torch.Tensor]:
        """FPS centre indices ``(B, M)`` and kNN neighbour indices ``(B, M, k)`` into ``N``."""
        centre_idx = farthest_point_sample(xyz, num_centres, backend=FPS_BACKEND)
        centres = gather(xyz, centre_idx)
        return centre_idx, knn(centres, xyz, min(self.knn, xyz.shape[1]), backend=KNN_BACKEND)

    def forward(
        self, xyz: torch.Tensor, features: torch.Tensor, num_centres: int,
        groups: tuple[torch.Tensor, torch.Tensor] | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Aggregate ``(B, N, 3)``/``(B, N, in_dim)`` into ``num_centres`` tokens.

        Args:
            groups: precomputed :meth:`groups` of ``xyz`` (the cached path), else searched.

        Returns:
            ``centres (B, M, 3)`` and ``tokens (B, M, width)``.
        """
        centre_idx, neighbours = groups if groups is not None else self.groups(xyz, num_centres)
        centres = gather(xyz, centre_idx)
        per_point = self.feature(features) + self.position(xyz * POSITION_GAIN)
        pooled = neighbour_max(per_point, neighbours) - self.position(centres * POSITION_GAIN)
        return centres, self.norm(torch.relu(pooled))


class PointTokenizer(nn.Module):
    """Multi-stage point tokenizer.

    Stage ``s`` (0-based) of ``S`` keeps ``num_tokens * 2**(S - 1 - s)`` centres (capped by
    the points available) and has width ``base_width * 2**s``; a final Linear projects to
    ``out_dim`` when the last width differs (the paper's 1/2/4-stage ablation: 192, 384,
    1536 -> 768). Before the first stage a per-point MLP embeds xyz.

    Args:
        out_dim: token width (the backbone's embed dim).
        num_tokens: tokens produced by the last stage.
        num_stages: 1 to 4.
        knn: neighbours per centre (paper: 64).
        base_width: width of the first stage; default ``out_dim // 4`` (192 for ViT-B).
    """

    def __init__(
        self,
        out_dim: int,
        *,
        num_tokens: int = 128,
        num_stages: int = 3,
        knn: int = 64,
        base_width: int | None = None,
    ) -> None:
        super().__init__()
        if not 1 <= num_stages <= 4:
            raise ValueError(f"tokenizer_stages must be 1, 2, 3 or 4; got {num_stages}")
        if num_tokens < 1 or knn < 1:
            raise ValueError(f"num_tokens and knn must be positive; got {num_tokens}, {knn}")
        base = base_width or max(out_dim // 4, 8)
        widths = [base * 2**s for s in range(num_stages)]
        embed = max(base // 2, 8)
        self.num_tokens = num_tokens
        self.knn = knn
        self.out_dim = out_dim
        self.widths = widths
        self.embed = nn.Sequential(
            nn.Linear(3, embed), nn.LayerNorm(embed), nn.GELU(), nn.Linear(embed, embed)
        )
        ins = [embed, *widths[:-1]]
        self.stages = nn.ModuleList(
            TokenizerStage(i, w, knn) for i, w in zip(ins, widths, strict=True)
        )
        self.proj = nn.Linear(widths[-1], out_dim) if widths[-1] != out_dim else nn.Identity()

    def _stages(self) -> Iterable[TokenizerStage]:
        """``stages``, typed (to a type checker a ``ModuleList`` holds plain modules)."""
        return cast("Iterable[TokenizerStage]", self.stages)

    def centre_schedule(self, num_points: int) -> list[int]:
        """Centres kept by each stage for a cloud of ``num_points`` points."""
        if num_points < self.num_tokens:
            raise ValueError(
                f"the cloud has {num_points} points but the tokenizer makes {self.num_tokens} "
                "tokens; lower policy.encoder.num_tokens or raise env.num_points"
            )
        n_stages = len(self.stages)
        sched, prev = [], num_points
        for s in range(n_stages):
            prev = min(self.num_tokens * 2 ** (n_stages - 1 - s), prev)
            sched.append(prev)
        return sched

    def index_layout(self, num_points: int) -> list[tuple[int, int]]:
        """``(centres, neighbours per centre)`` of each stage for ``num_points`` points."""
        out: list[tuple[int, int]] = []
        prev = num_points
        for m in self.centre_schedule(num_points):
            out.append((m, min(self.knn, prev)))  # every stage has the same k
            prev = m
        return out

    def index_size(self, num_points: int) -> int:
        """Length of one cloud's token index: ``sum(M_s * (1 + k_s))`` over the stages."""
        return sum(m * (1 + k) for m, k in self.index_layout(num_points))

    @torch.no_grad()
    def neighbourhoods(self, xyz: torch.Tensor) -> torch.Tensor:
        """Every stage's FPS centres and kNN groups of ``(B, N, 3)`` normalised points.

        Returns:
            ``(B, L)`` int64, :meth:`index_size` long: per stage, the ``M`` centre indices
            then the ``M * k`` neighbour indices (row-major), each into that stage's input
            points. Depends on the cloud only (no weight), so it can be computed once.
        """
        if xyz.dim() != 3 or xyz.shape[-1] != 3:
            raise ValueError(f"points must have shape (B, N, 3); got {tuple(xyz.shape)}")
        parts = []
        for stage, (m, _) in zip(self._stages(), self.index_layout(xyz.shape[1]), strict=True):
            centre_idx, neighbours = stage.groups(xyz, m)
            parts += [centre_idx, neighbours.flatten(1)]
            xyz = gather(xyz, centre_idx)
        return torch.cat(parts, dim=1)

    def split_index(self, index: torch.Tensor, num_points: int
                    ) -> list[tuple[torch.Tensor, torch.Tensor]]:
        """A ``(B, L)`` token index -> each stage's ``(centres (B, M), neighbours (B, M, k))``."""
        expected = self.index_size(num_points)
        if index.dim() != 2 or index.shape[1] != expected:
            raise ValueError(
                f"token index has shape {tuple(index.shape)}; expected (B, {expected}) for "
                f"{num_points} points with this tokenizer (recompute the token cache)")
        index = index.long()
        out, at = [], 0
        for m, k in self.index_layout(num_points):
            centre_idx = index[:, at : at + m]
            neighbours = index[:, at + m : at + m * (1 + k)].reshape(-1, m, k)
            out.append((centre_idx, neighbours))
            at += m * (1 + k)
        return out

    def forward(
        self, xyz: torch.Tensor, index: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Tokenize normalised points.

        Args:
            xyz: ``(B, N, 3)`` points (normalised to about ``[-1, 1]^3``).
            index: ``(B, L)`` :meth:`neighbourhoods` of ``xyz`` (any integer dtype), or
                ``None`` to search them now. The tokens are the same either way.

        Returns:
            ``tokens (B, num_tokens, out_dim)`` and ``centres (B, num_tokens, 3)`` (a
            subset of the input points, same frame).
        """
        if xyz.dim() != 3 or xyz.shape[-1] != 3:
            raise ValueError(f"points must have shape (B, N, 3); got {tuple(xyz.shape)}")
        sched = self.centre_schedule(xyz.shape[1])
        groups = (self.split_index(index, xyz.shape[1]) if index is not None
                  else [None] * len(sched))
        feats = self.embed(xyz)
        for stage, m, g in zip(self._stages(), sched, groups, strict=True):
            xyz, feats = stage(xyz, feats, m, g)
        return self.proj(feats), xyz
