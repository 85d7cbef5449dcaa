"""Masked bilinear lifting (Eq. 11), the naive variant and the cross-view mean."""

from __future__ import annotations

import torch
import torch.nn.functional as F

from tolid.models.frustum import patch_index_from_uv
from tolid.models.lifting import bilinear_lift, grid_coords_from_uv, lift_to_points, mean_over_views

V, H, W, D = 2, 3, 5, 6


def setup(seed: int = 0, n: int = 40):
    g = torch.Generator().manual_seed(seed)
    tokens = torch.randn(V, H * W, D, generator=g, dtype=torch.float64)
    mask = torch.rand(V, H * W, generator=g) > 0.4
    view_idx = torch.randint(0, V, (n,), generator=g)
    grid_xy = torch.rand(n, 2, generator=g, dtype=torch.float64) * torch.tensor([W + 1.0, H + 1.0]) - 1.0
    return tokens, mask, view_idx, grid_xy


def loop_masked(tokens, mask, view_idx, grid_xy, eps=1e-6):
    out = []
    for v, (gx, gy) in zip(view_idx.tolist(), grid_xy.tolist(), strict=True):
        x0, y0 = int(torch.floor(torch.tensor(gx))), int(torch.floor(torch.tensor(gy)))
        num = torch.zeros(D, dtype=tokens.dtype)
        den = 0.0
        for xn in (x0, x0 + 1):
            for yn in (y0, y0 + 1):
                if not (0 <= xn < W and 0 <= yn < H):
                    continue
                wn = (1 - abs(gx - xn)) * (1 - abs(gy - yn))
                m = float(mask[v, yn * W + xn])
                num = num + wn * m * tokens[v, yn * W + xn]
                den += wn * m
        out.append(num / (den + eps))
    return torch.stack(out)


def test_masked_bilinear_matches_loop() -> None:
    tokens, mask, view_idx, grid_xy = setup()
    ours = bilinear_lift(tokens, mask, (H, W), view_idx, grid_xy, masked=True)
    torch.testing.assert_close(ours, loop_masked(tokens, mask, view_idx, grid_xy), atol=1e-5, rtol=1e-5)


def test_naive_bilinear_equals_grid_sample() -> None:
    tokens, mask, view_idx, grid_xy = setup(1)
    ours = bilinear_lift(tokens, mask, (H, W), view_idx, grid_xy, masked=False)
    img = tokens.view(V, H, W, D).permute(0, 3, 1, 2)  # (V, D, H, W)
    norm = torch.stack([(2 * grid_xy[:, 0] + 1) / W - 1, (2 * grid_xy[:, 1] + 1) / H - 1], -1)
    ref = torch.empty_like(ours)
    for v in range(V):
        sel = view_idx == v
        s = F.grid_sample(
            img[v : v + 1],
            norm[sel].view(1, 1, -1, 2),
            mode="bilinear",
            padding_mode="border",
            align_corners=False,
        )
        ref[sel] = s[0, :, 0].T
    torch.testing.assert_close(ours, ref, atol=1e-5, rtol=1e-5)


def test_masked_ignores_empty_tokens_and_equals_naive_when_full() -> None:
    tokens, mask, view_idx, grid_xy = setup(2)
    spoiled = tokens.clone()
    spoiled[~mask] = 1e6
    a = bilinear_lift(tokens, mask, (H, W), view_idx, grid_xy)
    b = bilinear_lift(spoiled, mask, (H, W), view_idx, grid_xy)
    torch.testing.assert_close(a, b)
    full = torch.ones_like(mask)
    inside = grid_xy[:, 0].ge(0) & grid_xy[:, 0].le(W - 1) & grid_xy[:, 1].ge(0) & grid_xy[:, 1].le(H - 1)
    masked = bilinear_lift(tokens, full, (H, W), view_idx, grid_xy)
    naive = bilinear_lift(tokens, full, (H, W), view_idx, grid_xy, masked=False)
    torch.testing.assert_close(masked[inside], naive[inside], atol=1e-5, rtol=1e-5)


def test_point_in_occupied_patch_renormalises() -> None:
    """A projection's own patch is always among its neighbours: weights renormalise over occupied ones."""
    tokens = torch.arange(4 * 4, dtype=torch.float64).view(1, 16, 1).expand(1, 16, 2).clone()
    mask = torch.zeros(1, 16, dtype=torch.bool)
    uv = torch.tensor([[20.0, 20.0], [30.0, 5.0]])  # pixels, patch 14
    patch, inside = patch_index_from_uv(uv, 14, (4, 4))
    mask[0, patch] = True
    r = bilinear_lift(tokens, mask, (4, 4), torch.zeros(2, dtype=torch.int64), grid_coords_from_uv(uv, 14))
    assert inside.all()
    torch.testing.assert_close(r[:, 0], tokens[0, patch, 0], atol=1e-5, rtol=0)


def test_mean_over_views_and_lift_to_points() -> None:
    tokens, mask, view_idx, grid_xy = setup(3, n=30)
    point_idx = torch.randint(0, 12, (30,), generator=torch.Generator().manual_seed(0))
    per = bilinear_lift(tokens, mask, (H, W), view_idx, grid_xy)
    mean, seen = mean_over_views(per, point_idx, 14)
    for i in range(14):
        rows = per[point_idx == i]
        if rows.shape[0]:
            torch.testing.assert_close(mean[i], rows.mean(0))
            assert seen[i]
        else:
            assert not seen[i] and torch.equal(mean[i], torch.zeros(D, dtype=mean.dtype))
    assert not seen[12:].any()
    lifted, seen2 = lift_to_points(tokens, mask, (H, W), point_idx, view_idx, grid_xy, 14)
    torch.testing.assert_close(lifted, mean)
    assert torch.equal(seen, seen2)
