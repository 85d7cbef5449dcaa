"""Masked vs naive lifting in the deployment model: identical wherever every bilinear neighbour with a
non-zero weight is an occupied token, different exactly where one is empty.

Neighbours outside the grid do not count: the naive variant clamps them to the border token (grid_sample's
``padding_mode="border"``), which is also an in-grid neighbour of the point, so the masked renormalisation
gives the same value whenever that token is occupied."""

from __future__ import annotations

from pathlib import Path

import torch

from tolid.downstream import DeploymentModel, load_backbone, open_labelled
from tolid.downstream.engine import load_batch
from tolid.models.lifting import grid_coords_from_uv


def _empty_neighbour(mask: torch.Tensor, grid_hw: tuple[int, int], view_idx, grid_xy) -> torch.Tensor:
    """(I,) bool: some in-grid neighbour with a positive bilinear weight is unoccupied."""
    h, w = grid_hw
    x0, y0 = torch.floor(grid_xy[:, 0]), torch.floor(grid_xy[:, 1])
    fx, fy = grid_xy[:, 0] - x0, grid_xy[:, 1] - y0
    out = torch.zeros(len(view_idx), dtype=torch.bool)
    for dy, wy in ((0, 1 - fy), (1, fy)):
        for dx, wx in ((0, 1 - fx), (1, fx)):
            xi, yi = x0.long() + dx, y0.long() + dy
            inside = (xi >= 0) & (xi < w) & (yi >= 0) & (yi < h)
            occ = mask[view_idx, (yi.clamp(0, h - 1) * w + xi.clamp(0, w - 1))]
            out |= (wx * wy > 0) & inside & ~occ
    return out


def test_masked_and_naive_differ_exactly_where_neighbours_are_empty(separable_corpus: Path):
    backbone = load_backbone(None, "tiny")
    corpus = open_labelled(f"nuscenes:{separable_corpus}", backbone.geometry)
    batch = load_batch(corpus, [0, 1], None, None)
    masked = DeploymentModel(backbone.model, "masked")
    naive = DeploymentModel(backbone.model, "naive")
    with torch.no_grad():
        fm, seen = masked(batch)
        fn, seen_n = naive(batch)
        out = backbone.model(
            batch.feats, batch.coords, batch.knn, batch.frustum_index(), sample_idx=batch.sample_idx
        )
    assert torch.equal(seen, seen_n) and bool(seen.any()) and not bool(seen.all())
    c_w = backbone.model.cfg.wi_width
    torch.testing.assert_close(fm[:, :c_w], fn[:, :c_w], rtol=0, atol=0)  # point features f_i untouched
    grid_xy = grid_coords_from_uv(batch.uv, masked.patch_size)
    empty = _empty_neighbour(out.mask, batch.grid_hw, batch.view_idx, grid_xy)
    n = batch.num_points
    point_empty = torch.zeros(n, dtype=torch.bool).index_put_((batch.point_idx,), empty, accumulate=True)
    diff = (fm[:, c_w:] - fn[:, c_w:]).abs().amax(1)
    assert bool(point_empty.any()) and bool((seen & ~point_empty).any())  # both cases occur
    assert float(diff[seen & ~point_empty].max()) < 1e-4  # all neighbours occupied: the same
    assert bool((diff[point_empty] > 1e-4).all())  # an empty neighbour: different
    assert float(diff[~seen].max()) == 0.0  # unseen points: r_i = 0 in both
