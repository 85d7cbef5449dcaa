"""Voxelisation (one point per voxel, every point's voxel point), the point cap, and the mixing sampler."""

from __future__ import annotations

import numpy as np

from tolid.data import MixedBatchSampler, nearest_point_cap, voxelize


def test_voxelize_keeps_one_point_per_voxel_and_maps_every_point() -> None:
    rng = np.random.default_rng(0)
    pts = rng.uniform(-1.0, 1.0, (5000, 3)).astype(np.float32)
    pts[100:110] = pts[5]  # duplicates share a voxel
    for draw in (None, rng):
        keep, inverse = voxelize(pts, 0.1, draw)
        cells = np.floor(pts / 0.1).astype(np.int64)
        assert len(np.unique(cells[keep], axis=0)) == len(keep)  # one point per voxel
        assert len(keep) == len(np.unique(cells, axis=0))  # every occupied voxel kept
        np.testing.assert_array_equal(cells[keep][inverse], cells)  # each point -> its own voxel's point
        assert inverse.shape == (5000,) and inverse.min() >= 0 and inverse.max() < len(keep)
    keep_a, _ = voxelize(pts, 0.1, np.random.default_rng(3))
    keep_b, _ = voxelize(pts, 0.1, np.random.default_rng(3))
    np.testing.assert_array_equal(keep_a, keep_b)  # seeded


def test_nearest_point_cap() -> None:
    rng = np.random.default_rng(1)
    pts = rng.normal(size=(1000, 3))
    assert nearest_point_cap(pts, 1000, rng) is None
    idx = nearest_point_cap(pts, 100, np.random.default_rng(2))
    assert idx is not None and len(idx) == 100 and np.all(np.diff(idx) > 0)
    # the kept points are the nearest to some centre: every kept one is nearer than every dropped one
    centre = pts[int(np.random.default_rng(2).integers(1000))]
    d = np.linalg.norm(pts - centre, axis=1)
    dropped = np.setdiff1d(np.arange(1000), idx)
    assert d[idx].max() <= d[dropped].min()


def test_sampler_is_deterministic_weighted_and_splits_global_batches() -> None:
    sizes, weights = [10, 30], [3.0, 1.0]
    one = MixedBatchSampler(sizes, weights, batch_size=4, seed=7, samples_per_epoch=400)
    batches = list(one)
    assert len(batches) == 100 and all(len(b) == 4 for b in batches)
    assert batches == list(MixedBatchSampler(sizes, weights, 4, 7, 400))
    corpus = np.array([k[0] for b in batches for k in b])
    assert abs((corpus == 0).mean() - 0.75) < 0.06  # weight 3 : 1
    small = [k[1] for b in batches for k in b if k[0] == 0]
    assert sorted(small[:10]) == list(range(10))  # a corpus is walked in a permutation
    two = [MixedBatchSampler(sizes, weights, 4, 7, 400, rank=r, world_size=2) for r in (0, 1)]
    for g, (a, b) in zip(batches, zip(*two, strict=True), strict=True):
        assert a + b == g  # ranks take contiguous halves of the global batch
    one.set_epoch(1)
    epoch1 = list(one)
    assert epoch1 != batches
    one.set_epoch(1, start_batch=60)
    assert list(one) == epoch1[60:] and len(one) == 40
