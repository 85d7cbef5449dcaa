"""Point-to-token operators on the flat incidence list: Frustum Pooling (Eq. 3) and Frustum Attention
(Eqs. 4-6) of the TOLiD paper.

Incidence list convention
-------------------------
A batch of camera views is described by ``V`` views, each with an ``h x w`` token grid (``h*w = N_p``),
and ``I`` incidences, each a triple of int64 indices:

* ``point_idx (I,)``: row of the point in the flat point-feature matrix ``f (N, C_w)``;
* ``view_idx (I,)``: view in ``[0, V)``;
* ``patch_idx (I,)``: patch of the view, flat row-major in the ``h x w`` grid (``row * w + col``).

A *segment* is a (view, patch) pair with id ``seg = view * h * w + patch``; the frustum set
``N^v(t)`` of the paper is the set of incidences of segment ``v * h * w + t``. Every reduction is a
segment reduction (``index_add_`` / ``scatter_reduce``), so nothing is padded to a maximum number of
points per patch and memory is linear in ``I``. A point seen by several views has one incidence per view;
a point should appear at most once per view.

Outputs per view are token grids ``(V, h*w, D)`` and the occupancy mask ``M (V, h*w)`` (bool, ``M_t^v = 1``
iff ``N^v(t)`` is not empty).

Image coordinates follow OpenCV: pixel ``(c, r)`` has its centre at ``(u, v) = (c, r)`` and covers
``[c - 0.5, c + 0.5)``; a patch of size ``p`` in column ``j`` covers pixels ``j*p .. j*p + p - 1``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor, nn

__all__ = [
    "FrustumIndex",
    "FrustumPooling",
    "FrustumAttention",
    "FrustumPoolingInject",
    "patch_index_from_uv",
    "segment_sum",
    "segment_mean",
    "segment_softmax",
]


def patch_index_from_uv(uv: Tensor, patch_size: int, grid_hw: tuple[int, int]) -> tuple[Tensor, Tensor]:
    """Flat patch index of pixel coordinates.

    Args:
        uv: ``(I, 2)`` float pixel coordinates ``(u, v)`` (u = column, v = row) in the model input image,
            OpenCV convention (pixel centres at integers).
        patch_size: ViT patch size ``p`` in pixels.
        grid_hw: token grid ``(h, w)``.

    Returns:
        ``(patch_idx (I,) int64, inside (I,) bool)``; ``patch_idx`` is ``row * w + col`` and is only
        meaningful where ``inside`` is true (the projection falls inside the ``h*p x w*p`` image).
    """
    h, w = grid_hw
    col = torch.floor((uv[:, 0] + 0.5) / patch_size).long()
    row = torch.floor((uv[:, 1] + 0.5) / patch_size).long()
    inside = (col >= 0) & (col < w) & (row >= 0) & (row < h)
    return row.clamp(0, h - 1) * w + col.clamp(0, w - 1), inside


def segment_sum(values: Tensor, seg: Tensor, num_segments: int) -> Tensor:
    """Sum of ``values (I, ...)`` per segment ``seg (I,)``; returns ``(num_segments, ...)``."""
    out = values.new_zeros((num_segments, *values.shape[1:]))
    return out.index_add_(0, seg, values)


def segment_mean(values: Tensor, seg: Tensor, num_segments: int, counts: Tensor | None = None) -> Tensor:
    """Mean of ``values (I, ...)`` per segment; empty segments give 0. ``counts (S,)`` may be passed."""
    if counts is None:
        counts = torch.bincount(seg, minlength=num_segments)
    total = segment_sum(values, seg, num_segments)
    denom = counts.clamp(min=1).to(values.dtype)
    return total / denom.view(-1, *([1] * (values.dim() - 1)))


def segment_softmax(scores: Tensor, seg: Tensor, num_segments: int) -> Tensor:
    """Softmax of ``scores (I, H)`` within each segment, independently per column ``H``.

    The per-segment maximum (``scatter_reduce`` amax) is only a numerical shift and is detached: the
    softmax, and so its gradient, do not depend on it.
    """
    with torch.no_grad():
        seg_max = scores.new_full((num_segments, *scores.shape[1:]), -math.inf)
        index = seg.view(-1, *([1] * (scores.dim() - 1))).expand_as(scores)
        seg_max.scatter_reduce_(0, index, scores, reduce="amax", include_self=True)
    e = torch.exp(scores - seg_max[seg])
    denom = segment_sum(e, seg, num_segments)
    return e / denom[seg]


@dataclass(frozen=True)
class FrustumIndex:
    """The incidence list of a batch of views with its derived segment quantities (build once, reuse
    at every stage).

    Attributes:
        point_idx, view_idx, patch_idx: ``(I,)`` int64, see the module docstring.
        num_views: ``V``.
        grid_hw: token grid ``(h, w)``.
        seg: ``(I,)`` int64 segment ids ``view * h * w + patch``.
        counts: ``(V*h*w,)`` int64 frustum sizes ``|N^v(t)|``.
    """

    point_idx: Tensor
    view_idx: Tensor
    patch_idx: Tensor
    num_views: int
    grid_hw: tuple[int, int]
    seg: Tensor
    counts: Tensor

    @classmethod
    def build(
        cls,
        point_idx: Tensor,
        view_idx: Tensor,
        patch_idx: Tensor,
        num_views: int,
        grid_hw: tuple[int, int],
        num_points: int | None = None,
        validate: bool = True,
    ) -> FrustumIndex:
        """Validate the three index tensors and compute segment ids and frustum sizes.

        ``validate`` checks dtypes, shapes and index ranges (``num_points`` bounds ``point_idx`` when
        given); it synchronises with the device, so a hot loop may turn it off.
        """
        h, w = int(grid_hw[0]), int(grid_hw[1])
        if validate:
            for name, t in (("point_idx", point_idx), ("view_idx", view_idx), ("patch_idx", patch_idx)):
                if t.dtype != torch.int64 or t.dim() != 1:
                    raise ValueError(f"{name} must be a 1-D int64 tensor, got {t.dtype} {tuple(t.shape)}")
            if not (point_idx.shape == view_idx.shape == patch_idx.shape):
                raise ValueError(
                    "point_idx, view_idx, patch_idx must have the same length, got "
                    f"{point_idx.numel()}, {view_idx.numel()}, {patch_idx.numel()}"
                )
            if point_idx.numel():
                if int(view_idx.min()) < 0 or int(view_idx.max()) >= num_views:
                    raise ValueError(f"view_idx out of range [0, {num_views})")
                if int(patch_idx.min()) < 0 or int(patch_idx.max()) >= h * w:
                    raise ValueError(f"patch_idx out of range [0, {h * w}) for grid {h}x{w}")
                too_big = num_points is not None and int(point_idx.max()) >= num_points
                if int(point_idx.min()) < 0 or too_big:
                    raise ValueError(f"point_idx out of range [0, {num_points})")
        seg = view_idx * (h * w) + patch_idx
        counts = torch.bincount(seg, minlength=num_views * h * w)
        return cls(point_idx, view_idx, patch_idx, int(num_views), (h, w), seg, counts)

    @property
    def num_segments(self) -> int:
        """``S = V * h * w``."""
        return self.num_views * self.grid_hw[0] * self.grid_hw[1]

    @property
    def num_incidences(self) -> int:
        return int(self.seg.numel())

    @property
    def mask(self) -> Tensor:
        """Occupancy mask ``M (V, h*w)`` bool."""
        return (self.counts > 0).view(self.num_views, -1)


class FrustumPooling(nn.Module):
    """Frustum Pooling (Eq. 3): ``z_t^v = mean_{i in N^v(t)} W_p f_i``, empty patches get a learnable
    token ``e``.

    Because ``W_p`` is linear, the mean is taken over the point features first and projected once per
    occupied patch (identical to Eq. 3, cheaper).

    Args:
        point_dim: ``C_w``, width of the LiDAR point features.
        embed_dim: ``C_S``, width of the ViT tokens.
    """

    def __init__(self, point_dim: int, embed_dim: int) -> None:
        super().__init__()
        self.proj = nn.Linear(point_dim, embed_dim, bias=False)  # W_p
        self.empty_token = nn.Parameter(torch.zeros(embed_dim))  # e
        nn.init.trunc_normal_(self.empty_token, std=0.02)

    def forward(self, point_feats: Tensor, index: FrustumIndex) -> tuple[Tensor, Tensor]:
        """Args:
            point_feats: ``(N, C_w)`` point features ``f_i`` (row ``i`` = ``point_idx`` value ``i``).
            index: the incidence list.

        Returns:
            ``tokens (V, h*w, C_S)`` and ``mask (V, h*w)`` bool.
        """
        gathered = point_feats.index_select(0, index.point_idx)  # (I, C_w)
        pooled = segment_mean(gathered, index.seg, index.num_segments, index.counts)  # (S, C_w)
        z = self.proj(pooled)  # (S, C_S)
        mask = index.mask
        z = torch.where(mask.view(-1, 1), z, self.empty_token.to(z.dtype).expand_as(z))
        return z.view(index.num_views, -1, z.shape[-1]), mask


class FrustumAttention(nn.Module):
    """Frustum Attention (Eqs. 4-6): each patch token cross-attends to the points of its frustum.

    ``g_i = W_p f_i``; ``Q_t = W_Q z_t``, ``K_i = W_K g_i``, ``V_i = W_V g_i`` (Eq. 4);
    ``dz_t = sum_{i in N(t)} softmax_{i in N(t)}(Q_t.K_i / sqrt(d)) V_i`` per head, heads concatenated,
    ``d = C_S / n_h`` (Eq. 5); ``z_t <- z_t + LN(dz_t)`` (Eq. 6).

    Eq. 6 is applied to occupied patches only: an empty frustum has no context (``dz = 0``) and its token
    is left unchanged (``LN(0)`` would otherwise add the LayerNorm bias). No output projection is used
    beyond the LayerNorm, as in Eq. 5-6. All projections are bias-free, as written in Eq. 4.

    Args:
        point_dim: ``C_w``.
        embed_dim: ``C_S``.
        num_heads: ``n_h`` (12 in the paper).
    """

    def __init__(self, point_dim: int, embed_dim: int, num_heads: int) -> None:
        super().__init__()
        if embed_dim % num_heads:
            raise ValueError(f"embed_dim {embed_dim} not divisible by num_heads {num_heads}")
        self.num_heads = num_heads
        self.head_dim = embed_dim // num_heads
        self.proj = nn.Linear(point_dim, embed_dim, bias=False)  # W_p^(j)
        self.q = nn.Linear(embed_dim, embed_dim, bias=False)  # W_Q
        self.k = nn.Linear(embed_dim, embed_dim, bias=False)  # W_K
        self.v = nn.Linear(embed_dim, embed_dim, bias=False)  # W_V
        self.norm = nn.LayerNorm(embed_dim)

    def forward(self, tokens: Tensor, point_feats: Tensor, index: FrustumIndex) -> tuple[Tensor, Tensor]:
        """Args:
            tokens: ``(V, h*w, C_S)`` patch tokens ``z`` (no CLS or register tokens).
            point_feats: ``(N, C_w)`` point features.
            index: the incidence list.

        Returns:
            updated ``tokens (V, h*w, C_S)`` and ``mask (V, h*w)`` bool.
        """
        V, P, D = tokens.shape
        H, d = self.num_heads, self.head_dim
        S = index.num_segments
        z = tokens.reshape(S, D)
        q = self.q(z).view(S, H, d)  # (S, H, d)
        if index.num_incidences <= point_feats.shape[0]:  # gather, then project the I incidences
            g = self.proj(point_feats.index_select(0, index.point_idx))  # (I, D)
            k, v = self.k(g), self.v(g)
        else:  # points seen by several views: project the N points once, then gather
            g = self.proj(point_feats)  # (N, D)
            k = self.k(g).index_select(0, index.point_idx)
            v = self.v(g).index_select(0, index.point_idx)
        k, v = k.view(-1, H, d), v.view(-1, H, d)  # (I, H, d)
        scores = (q.index_select(0, index.seg) * k).sum(-1) / math.sqrt(d)  # (I, H)
        attn = segment_softmax(scores, index.seg, S)  # (I, H)
        dz = segment_sum(attn.unsqueeze(-1) * v, index.seg, S).view(S, D)  # (S, D)
        mask = index.mask
        update = torch.where(mask.view(-1, 1), self.norm(dz), torch.zeros_like(dz))
        return (z + update).view(V, P, D), mask


class FrustumPoolingInject(nn.Module):
    """Frustum Pooling used at a deeper stage (the FP-only ablation of FA): ``z_t <- z_t + LN(z_t^FP)`` on
    occupied patches, with ``z_t^FP`` the stage's Eq. 3 mean of ``W_p f_i`` (same interface and the same
    LayerNorm-ed residual as :class:`FrustumAttention`, without the token-conditioned weights).
    """

    def __init__(self, point_dim: int, embed_dim: int) -> None:
        super().__init__()
        self.proj = nn.Linear(point_dim, embed_dim, bias=False)  # W_p^(j)
        self.norm = nn.LayerNorm(embed_dim)

    def forward(self, tokens: Tensor, point_feats: Tensor, index: FrustumIndex) -> tuple[Tensor, Tensor]:
        """``tokens (V, h*w, C_S)``, ``point_feats (N, C_w)`` -> updated tokens and ``mask (V, h*w)``."""
        V, P, D = tokens.shape
        gathered = point_feats.index_select(0, index.point_idx)
        pooled = self.proj(segment_mean(gathered, index.seg, index.num_segments, index.counts))  # (S, D)
        mask = index.mask
        update = torch.where(mask.view(-1, 1), self.norm(pooled), torch.zeros_like(pooled))
        return tokens + update.view(V, P, D), mask
