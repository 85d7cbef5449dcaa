"""Frustum Pooling / Attention on the incidence list against plain loop-over-patches references."""

from __future__ import annotations

import math

import pytest
import torch

from tolid.models.frustum import (
    FrustumAttention,
    FrustumIndex,
    FrustumPooling,
    FrustumPoolingInject,
    patch_index_from_uv,
    segment_mean,
    segment_softmax,
)

V, H, W, N = 3, 3, 4, 24


def make_incidences(seed: int = 0) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Random incidences over V views of an H x W grid with empty patches, single-point patches and
    points seen by several views (asserted)."""
    g = torch.Generator().manual_seed(seed)
    pts, views, patches = [], [], []
    for i in range(N):
        n_views = int(torch.randint(1, V + 1, (1,), generator=g))
        for v in torch.randperm(V, generator=g)[:n_views].tolist():
            pts.append(i)
            views.append(v)
            patches.append(int(torch.randint(0, H * W - 3, (1,), generator=g)))  # last 3 patches stay empty
    # a patch with exactly one point in view 0
    keep = [k for k in range(len(pts)) if not (views[k] == 0 and patches[k] == H * W - 3)]
    pts, views, patches = [pts[k] for k in keep], [views[k] for k in keep], [patches[k] for k in keep]
    pts.append(0)
    views.append(0)
    patches.append(H * W - 3)
    p, v, t = (torch.tensor(x, dtype=torch.int64) for x in (pts, views, patches))
    counts = torch.bincount(v * H * W + t, minlength=V * H * W)
    assert (counts == 0).any() and (counts == 1).any() and (counts > 2).any()
    assert (torch.bincount(p, minlength=N) > 1).any()
    return p, v, t


def build_index(seed: int = 0) -> FrustumIndex:
    p, v, t = make_incidences(seed)
    return FrustumIndex.build(p, v, t, V, (H, W), num_points=N)


def frustum_sets(index: FrustumIndex) -> dict[tuple[int, int], list[int]]:
    sets: dict[tuple[int, int], list[int]] = {}
    for i, v, t in zip(
        index.point_idx.tolist(), index.view_idx.tolist(), index.patch_idx.tolist(), strict=True
    ):
        sets.setdefault((v, t), []).append(i)
    return sets


def loop_pooling(mod: FrustumPooling, f: torch.Tensor, index: FrustumIndex) -> torch.Tensor:
    sets = frustum_sets(index)
    out = torch.empty(V, H * W, mod.proj.out_features, dtype=f.dtype)
    for v in range(V):
        for t in range(H * W):
            members = sets.get((v, t), [])
            if not members:
                out[v, t] = mod.empty_token
            else:
                out[v, t] = torch.stack([mod.proj(f[i]) for i in members]).mean(0)
    return out


def loop_attention(
    mod: FrustumAttention, z: torch.Tensor, f: torch.Tensor, index: FrustumIndex
) -> torch.Tensor:
    sets = frustum_sets(index)
    nh, d = mod.num_heads, mod.head_dim
    rows = []
    for v in range(V):
        for t in range(H * W):
            zt = z[v, t]
            members = sets.get((v, t), [])
            if not members:
                rows.append(zt)
                continue
            g = torch.stack([mod.proj(f[i]) for i in members])  # (n, D)
            q = mod.q(zt).view(nh, d)
            k = mod.k(g).view(-1, nh, d)
            val = mod.v(g).view(-1, nh, d)
            heads = []
            for hh in range(nh):
                w = torch.softmax(k[:, hh] @ q[hh] / math.sqrt(d), dim=0)  # (n,)
                heads.append((w[:, None] * val[:, hh]).sum(0))
            rows.append(zt + mod.norm(torch.cat(heads)))
    return torch.stack(rows).view(V, H * W, -1)


def test_index_mask_counts_and_segments() -> None:
    index = build_index()
    sets = frustum_sets(index)
    for v in range(V):
        for t in range(H * W):
            n = len(sets.get((v, t), []))
            assert int(index.counts[v * H * W + t]) == n
            assert bool(index.mask[v, t]) == (n > 0)
    assert index.mask.shape == (V, H * W) and index.num_segments == V * H * W


def test_frustum_pooling_matches_loop() -> None:
    torch.manual_seed(0)
    index = build_index()
    mod = FrustumPooling(5, 8).double()
    f = torch.randn(N, 5, dtype=torch.float64)
    tokens, mask = mod(f, index)
    torch.testing.assert_close(tokens, loop_pooling(mod, f, index), atol=1e-5, rtol=1e-5)
    assert torch.equal(mask, index.mask)
    # float32 as well
    mod32 = mod.float()
    tokens32, _ = mod32(f.float(), index)
    torch.testing.assert_close(tokens32, loop_pooling(mod32, f.float(), index), atol=1e-5, rtol=1e-5)


@pytest.mark.parametrize("seed", [0, 1])
def test_frustum_attention_matches_loop(seed: int) -> None:
    torch.manual_seed(seed)
    index = build_index(seed)
    mod = FrustumAttention(5, 8, num_heads=2).double()
    f = torch.randn(N, 5, dtype=torch.float64, requires_grad=True)
    z = torch.randn(V, H * W, 8, dtype=torch.float64, requires_grad=True)
    out, mask = mod(z, f, index)
    ref = loop_attention(mod, z, f, index)
    torch.testing.assert_close(out, ref, atol=1e-5, rtol=1e-5)
    assert torch.equal(mask, index.mask)
    # empty patches keep their tokens
    assert torch.equal(out[~mask], z[~mask])
    # gradients agree with the loop reference too
    probe = torch.randn_like(out)
    grads = torch.autograd.grad((out * probe).sum(), [z, f, *mod.parameters()])
    grads_ref = torch.autograd.grad((ref * probe).sum(), [z, f, *mod.parameters()])
    for a, b in zip(grads, grads_ref, strict=True):
        torch.testing.assert_close(a, b, atol=1e-5, rtol=1e-5)


def test_frustum_attention_many_incidences_branch() -> None:
    """With more incidences than points the points are projected before the gather: same result."""
    torch.manual_seed(3)
    index = build_index(3)
    assert index.num_incidences > N
    mod = FrustumAttention(5, 8, num_heads=4).double()
    f = torch.randn(N, 5, dtype=torch.float64)
    z = torch.randn(V, H * W, 8, dtype=torch.float64)
    torch.testing.assert_close(mod(z, f, index)[0], loop_attention(mod, z, f, index), atol=1e-5, rtol=1e-5)
    # fewer incidences than points: add unseen points, the other branch
    f_big = torch.cat([f, torch.randn(200, 5, dtype=torch.float64)])
    torch.testing.assert_close(mod(z, f_big, index)[0], mod(z, f, index)[0], atol=1e-12, rtol=0)


def test_frustum_pooling_inject_matches_loop() -> None:
    torch.manual_seed(0)
    index = build_index()
    mod = FrustumPoolingInject(5, 8).double()
    f = torch.randn(N, 5, dtype=torch.float64)
    z = torch.randn(V, H * W, 8, dtype=torch.float64)
    out, _ = mod(z, f, index)
    sets = frustum_sets(index)
    for v in range(V):
        for t in range(H * W):
            members = sets.get((v, t), [])
            ref = (
                z[v, t]
                if not members
                else z[v, t] + mod.norm(torch.stack([mod.proj(f[i]) for i in members]).mean(0))
            )
            torch.testing.assert_close(out[v, t], ref, atol=1e-5, rtol=1e-5)


def test_segment_softmax_stable_and_normalised() -> None:
    seg = torch.tensor([0, 0, 2, 2, 2, 4])
    scores = torch.tensor(
        [[1000.0, 1.0], [999.0, 2.0], [-1000.0, 0.0], [-1001.0, 0.0], [-999.0, 0.0], [5.0, 5.0]]
    )
    attn = segment_softmax(scores, seg, 5)
    assert torch.isfinite(attn).all()
    sums = torch.zeros(5, 2).index_add_(0, seg, attn)
    torch.testing.assert_close(sums[[0, 2, 4]], torch.ones(3, 2))
    torch.testing.assert_close(attn[:2, 0], torch.softmax(torch.tensor([1000.0, 999.0]), 0))
    assert torch.allclose(attn[5], torch.ones(2))
    torch.testing.assert_close(segment_mean(scores, seg, 5)[1], torch.zeros(2))


def test_memory_independent_of_points_per_patch() -> None:
    """The autograd graph holds only O(I + S) tensors: the bytes saved for backward are the same whether
    the incidences spread evenly or all fall into one patch (a padded version would grow with the max)."""
    torch.manual_seed(0)
    n_points, n_inc, views, grid = 4000, 3000, 2, (4, 4)
    point_idx = torch.randperm(n_points)[:n_inc]
    view_idx = torch.randint(0, views, (n_inc,))
    spread = torch.randint(0, 16, (n_inc,))
    crowded = torch.zeros(n_inc, dtype=torch.int64)
    mods = [FrustumAttention(16, 32, 4), FrustumPooling(16, 32)]
    f = torch.randn(n_points, 16, requires_grad=True)
    z = torch.randn(views, 16, 32, requires_grad=True)

    def saved_bytes(patch_idx: torch.Tensor, mod: torch.nn.Module) -> int:
        total = 0

        def pack(t: torch.Tensor) -> torch.Tensor:
            nonlocal total
            total += t.numel() * t.element_size()
            return t

        index = FrustumIndex.build(point_idx, view_idx, patch_idx, views, grid)
        with torch.autograd.graph.saved_tensors_hooks(pack, lambda t: t):
            out = mod(z, f, index)[0] if isinstance(mod, FrustumAttention) else mod(f, index)[0]
        out.sum().backward()
        return total

    for mod in mods:
        a, b = saved_bytes(spread, mod), saved_bytes(crowded, mod)
        assert a == b
        assert a < 16 * 4 * (n_inc * 32 + n_points * 16)


def test_patch_index_from_uv() -> None:
    uv = torch.tensor([[-0.5, -0.5], [13.49, 0.0], [13.5, 27.6], [55.4, 55.4], [55.5, 10.0], [-0.6, 3.0]])
    idx, inside = patch_index_from_uv(uv, 14, (4, 4))
    assert inside.tolist() == [True, True, True, True, False, False]
    assert idx[:4].tolist() == [0, 0, 2 * 4 + 1, 15]


def test_index_validation_errors() -> None:
    p = torch.tensor([0, 1])
    with pytest.raises(ValueError, match="int64"):
        FrustumIndex.build(p.int(), p, p, 2, (2, 2))
    with pytest.raises(ValueError, match="view_idx"):
        FrustumIndex.build(p, torch.tensor([0, 2]), p, 2, (2, 2))
    with pytest.raises(ValueError, match="patch_idx"):
        FrustumIndex.build(p, p, torch.tensor([0, 4]), 2, (2, 2))
    with pytest.raises(ValueError, match="point_idx"):
        FrustumIndex.build(p, p, p, 2, (2, 2), num_points=1)
    with pytest.raises(ValueError, match="same length"):
        FrustumIndex.build(p, p[:1], p, 2, (2, 2))
