"""Voxelisation of a LiDAR sweep: one point per voxel, and every original point's voxel point; the crop
to the WaffleIron field of view.

Coordinates are metres in whatever frame the caller uses (the training pipeline voxelises the augmented
LiDAR frame, so the voxel size is fixed in the units the network sees).
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "voxelize",
    "voxelize_cropped",
    "nearest_point_cap",
    "cap_voxels",
    "fov_mask",
    "crop_indices",
    "FOV_EPS",
]

FOV_EPS = 1e-4
"""Margin (metres) of the field-of-view crop, as WaffleIron's and ScaLR's ``Crop(eps=1e-4)``."""


def fov_mask(
    points: np.ndarray,
    fov_min: tuple[float, float, float],
    fov_max: tuple[float, float, float],
    eps: float = FOV_EPS,
) -> np.ndarray:
    """``(N,)`` bool: the point lies strictly inside the field of view on all three axes,
    ``fov_min + eps < p < fov_max - eps`` (WaffleIron ``utils/transforms.py`` ``Crop``, dims (0, 1, 2)),
    so that every kept point falls in a grid cell without clamping."""
    pts = np.asarray(points)
    lo = np.asarray(fov_min, dtype=np.float64) + eps
    hi = np.asarray(fov_max, dtype=np.float64) - eps
    return np.all((pts > lo) & (pts < hi), axis=1)


def crop_indices(
    points: np.ndarray,
    fov: tuple[tuple[float, float, float], tuple[float, float, float]] | None,
) -> np.ndarray | None:
    """Indices of the points inside ``fov = (fov_min, fov_max)`` (:func:`fov_mask`), or None when every
    point is inside (or there is no field of view): the caller keeps all points."""
    if fov is None:
        return None
    inside = fov_mask(points, fov[0], fov[1])
    return None if inside.all() else np.flatnonzero(inside).astype(np.int64)


def voxelize_cropped(
    points: np.ndarray, voxel_size: float, inside: np.ndarray | None, rng: np.random.Generator | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`voxelize` of ``points[inside]`` (all points when ``inside`` is None), expressed on the whole
    sweep: ``keep`` indexes ``points``, and ``inverse (N,)`` is -1 for the points cropped away."""
    if inside is None:
        return voxelize(points, voxel_size, rng)
    keep, inv = voxelize(points[inside], voxel_size, rng)
    inverse = np.full(len(points), -1, dtype=np.int64)
    inverse[inside] = inv
    return inside[keep], inverse


def voxelize(
    points: np.ndarray, voxel_size: float, rng: np.random.Generator | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Keep one point per ``voxel_size`` cubic voxel.

    Args:
        points: ``(N, 3)`` coordinates in metres.
        voxel_size: voxel edge in metres (0.1 in the paper); voxel ``floor(p / voxel_size)``.
        rng: with a generator, the point kept in each voxel is drawn at random (training); without, the
            first point of the voxel in the input order is kept (evaluation, deterministic).

    Returns:
        ``keep (M,) int64``: indices into ``points`` of the kept points (one per occupied voxel, in
        increasing voxel-key order), and ``inverse (N,) int64``: for every original point the row in
        ``keep`` of its voxel's point, so ``points[keep][inverse]`` is each point's representative and a
        per-voxel prediction ``pred[inverse]`` is the per-point one.
    """
    pts = np.asarray(points)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError(f"points must be (N, 3), got {pts.shape}")
    n = pts.shape[0]
    if n == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    if voxel_size <= 0:
        raise ValueError(f"voxel_size must be positive, got {voxel_size}")
    order = rng.permutation(n) if rng is not None else np.arange(n)
    cells = np.floor(pts[order].astype(np.float64) / voxel_size).astype(np.int64)
    cells -= cells.min(axis=0)
    dims = cells.max(axis=0) + 1
    if float(dims[0]) * float(dims[1]) * float(dims[2]) < 2**62:  # one int64 key per voxel (fast path)
        key = (cells[:, 0] * dims[1] + cells[:, 1]) * dims[2] + cells[:, 2]
        _, first, inv_sorted = np.unique(key, return_index=True, return_inverse=True)
    else:
        _, first, inv_sorted = np.unique(cells, axis=0, return_index=True, return_inverse=True)
    keep = order[first]
    inverse = np.empty(n, dtype=np.int64)
    inverse[order] = inv_sorted.reshape(-1)
    return keep.astype(np.int64), inverse


def nearest_point_cap(points: np.ndarray, max_points: int, rng: np.random.Generator) -> np.ndarray | None:
    """Indices of the ``max_points`` points nearest (3D Euclidean) a point drawn at random, or ``None`` when
    there are at most ``max_points`` points (keep all). The result is sorted (input order kept)."""
    n = points.shape[0]
    if n <= max_points:
        return None
    centre = points[int(rng.integers(n))]
    d2 = ((points - centre) ** 2).sum(axis=1)
    return np.sort(np.argpartition(d2, max_points - 1)[:max_points]).astype(np.int64)


def cap_voxels(
    points: np.ndarray, keep: np.ndarray, inverse: np.ndarray, max_points: int, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """Keep at most ``max_points`` of the voxel points ``points[keep]`` (:func:`nearest_point_cap`) and
    remap ``inverse (N,)`` to the kept rows: -1 for points whose voxel was capped away (or already -1)."""
    cap = nearest_point_cap(points[keep], max_points, rng)
    if cap is None:
        return keep, inverse
    remap = np.full(len(keep), -1, dtype=np.int64)
    remap[cap] = np.arange(len(cap))
    return keep[cap], np.where(inverse >= 0, remap[inverse], -1)
