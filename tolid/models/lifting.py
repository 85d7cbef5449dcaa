"""2D -> 3D lifting of ViT tokens to the points (Eq. 11, masked bilinear sampling) and the cross-view mean.

Grid coordinates: the centre of token ``(row, col)`` is at grid coordinate ``(gx, gy) = (col, row)``; a
pixel coordinate ``u`` (OpenCV, pixel centres at integers) maps to ``gx = (u + 0.5) / p - 0.5``. The naive
variant equals ``torch.nn.functional.grid_sample(..., mode="bilinear", padding_mode="border",
align_corners=False)``; the masked variant treats neighbours outside the grid as unoccupied.
"""

from __future__ import annotations

import torch
from torch import Tensor

__all__ = ["grid_coords_from_uv", "bilinear_lift", "mean_over_views", "lift_to_points"]


def grid_coords_from_uv(uv: Tensor, patch_size: int) -> Tensor:
    """``(I, 2)`` pixel coordinates ``(u, v)`` -> ``(I, 2)`` token-grid coordinates ``(gx, gy)``."""
    return (uv + 0.5) / patch_size - 0.5


def bilinear_lift(
    tokens: Tensor,
    mask: Tensor,
    grid_hw: tuple[int, int],
    view_idx: Tensor,
    grid_xy: Tensor,
    masked: bool = True,
    eps: float = 1e-6,
) -> Tensor:
    """Sample each view's token grid at the incidences' projections.

    Masked (Eq. 11): ``r_i^v = sum_n w_n z_n M_n / (sum_n w_n M_n + eps)`` over the four grid neighbours
    ``n`` with bilinear weights ``w_n``; neighbours outside the grid count as unoccupied. Naive: plain
    bilinear interpolation of all four neighbours (indices clamped to the grid border), mask ignored.

    Args:
        tokens: ``(V, h*w, D)`` patch tokens.
        mask: ``(V, h*w)`` bool occupancy ``M``.
        grid_hw: ``(h, w)``.
        view_idx: ``(I,)`` int64 view of each incidence.
        grid_xy: ``(I, 2)`` grid coordinates ``(gx, gy)`` (see :func:`grid_coords_from_uv`).
        masked: masked (Eq. 11) or naive bilinear.

    Returns:
        ``(I, D)`` lifted features ``r_i^v``.
    """
    h, w = grid_hw
    V, P, D = tokens.shape
    flat = tokens.reshape(V * P, D)
    occ = mask.reshape(V * P).to(tokens.dtype)
    x0f = torch.floor(grid_xy[:, 0])
    y0f = torch.floor(grid_xy[:, 1])
    fx = (grid_xy[:, 0] - x0f).to(tokens.dtype)
    fy = (grid_xy[:, 1] - y0f).to(tokens.dtype)
    x0, y0 = x0f.long(), y0f.long()
    num = tokens.new_zeros(view_idx.shape[0], D)
    den = tokens.new_zeros(view_idx.shape[0])
    for dy, wy in ((0, 1.0 - fy), (1, fy)):
        for dx, wx in ((0, 1.0 - fx), (1, fx)):
            xi, yi = x0 + dx, y0 + dy
            inside = (xi >= 0) & (xi < w) & (yi >= 0) & (yi < h)
            idx = view_idx * P + yi.clamp(0, h - 1) * w + xi.clamp(0, w - 1)
            wn = wx * wy
            if masked:
                wn = wn * occ[idx] * inside.to(tokens.dtype)
            num = num + wn.unsqueeze(1) * flat.index_select(0, idx)
            den = den + wn
    if masked:
        return num / (den + eps).unsqueeze(1)
    return num


def mean_over_views(values: Tensor, point_idx: Tensor, num_points: int) -> tuple[Tensor, Tensor]:
    """``r_i = mean({r_i^v})`` over the incidences of each point.

    Args:
        values: ``(I, D)`` per-incidence features.
        point_idx: ``(I,)`` int64.
        num_points: ``N``.

    Returns:
        ``(N, D)`` means (zeros for a point no view sees) and ``seen (N,)`` bool.
    """
    counts = torch.bincount(point_idx, minlength=num_points)
    total = values.new_zeros(num_points, values.shape[1]).index_add_(0, point_idx, values)
    return total / counts.clamp(min=1).to(values.dtype).unsqueeze(1), counts > 0


def lift_to_points(
    tokens: Tensor,
    mask: Tensor,
    grid_hw: tuple[int, int],
    point_idx: Tensor,
    view_idx: Tensor,
    grid_xy: Tensor,
    num_points: int,
    masked: bool = True,
) -> tuple[Tensor, Tensor]:
    """:func:`bilinear_lift` then :func:`mean_over_views`: ``(N, D)`` lifted features and ``seen (N,)``."""
    per_incidence = bilinear_lift(tokens, mask, grid_hw, view_idx, grid_xy, masked=masked)
    return mean_over_views(per_incidence, point_idx, num_points)
