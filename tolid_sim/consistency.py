"""Projection consistency between LiDAR points and a rendered camera view (pure numpy, no mujoco).

Each point is projected with :func:`tolid_sim.geometry.project_points` and the rig calibration, then
compared with what the camera recorded at that pixel: its depth image (metric z-depth, 0 = nothing)
and its class image. Used by the rendering tests and by ``tolid-sim verify`` on stored corpora.

Definitions (all per camera):

- *visible*: ``project_points`` says in front of the camera (depth > ``min_depth``) and inside the
  image; a visibility violation is a point reported visible although it lies behind the camera or
  outside the image (must be 0).
- *near an edge*: the rendered depth within ``edge_radius_px`` pixels of the point's pixel varies by
  more than ``edge_jump_m`` (including pixels that saw nothing), or another projected point within
  ``edge_radius_px`` pixels differs in depth by more than ``edge_jump_m``. Edge points are left out of
  the depth and class statistics.
- *occluded*: the camera saw a surface clearly in front of the point (rendered depth below the point's
  depth by more than ``occlusion_rel`` of it plus ``occlusion_abs_m``): the LiDAR sees around an object
  the camera, mounted elsewhere, sees. Counted, and left out of the statistics.
- The rendered depth at a point is interpolated bilinearly in *inverse* depth between the four pixel
  centres around its sub-pixel position (exact for planes); nearest pixel where a neighbour is empty.
  The class is the class of the nearest pixel.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import ndimage
from scipy.spatial import cKDTree

from .geometry import Projection, project_points, transform_points


def _sample_depth(depth: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Bilinear inverse-depth sample of ``depth`` (H, W) at (N, 2) sub-pixel positions; 0 = nothing."""
    H, W = depth.shape
    u = np.clip(uv[:, 0], 0, W - 1)
    v = np.clip(uv[:, 1], 0, H - 1)
    u0 = np.minimum(np.floor(u).astype(np.int64), max(W - 2, 0))
    v0 = np.minimum(np.floor(v).astype(np.int64), max(H - 2, 0))
    u1, v1 = np.minimum(u0 + 1, W - 1), np.minimum(v0 + 1, H - 1)
    a, b = u - u0, v - v0
    d = np.stack([depth[v0, u0], depth[v0, u1], depth[v1, u0], depth[v1, u1]], axis=1).astype(np.float64)
    w = np.stack([(1 - a) * (1 - b), a * (1 - b), (1 - a) * b, a * b], axis=1)
    full = np.all(d > 0, axis=1)
    inv = np.sum(w * np.where(d > 0, 1.0 / np.where(d > 0, d, 1.0), 0.0), axis=1)
    out = np.zeros(len(uv))
    out[full] = 1.0 / inv[full]
    nearest = np.floor(uv + 0.5).astype(np.int64)
    nu = np.clip(nearest[:, 0], 0, W - 1)
    nv = np.clip(nearest[:, 1], 0, H - 1)
    out[~full] = depth[nv[~full], nu[~full]]
    return out


def edge_mask(depth: np.ndarray, radius_px: int = 3, jump_m: float = 0.5) -> np.ndarray:
    """(H, W) bool: the depth within ``radius_px`` (square window) varies by more than ``jump_m``."""
    size = 2 * radius_px + 1
    hi = ndimage.maximum_filter(depth, size=size, mode="nearest")
    lo = ndimage.minimum_filter(depth, size=size, mode="nearest")
    return (hi - lo) > jump_m


def _point_edges(uv: np.ndarray, z: np.ndarray, radius_px: float, jump_m: float) -> np.ndarray:
    """(N,) bool: another point within ``radius_px`` pixels has a depth differing by over ``jump_m``."""
    out = np.zeros(len(uv), dtype=bool)
    if len(uv) < 2:
        return out
    pairs = cKDTree(uv).query_pairs(radius_px, output_type="ndarray")
    if len(pairs):
        jump = np.abs(z[pairs[:, 0]] - z[pairs[:, 1]]) > jump_m
        out[pairs[jump, 0]] = True
        out[pairs[jump, 1]] = True
    return out


def _percentile(a: np.ndarray, p: float) -> float:
    """The ``p``-th percentile (0..100) of ``a`` as a float; NaN when ``a`` is empty."""
    return float(np.percentile(a, p)) if len(a) else float("nan")


def _frustum_counts(proj: Projection, image_size: tuple[int, int], min_depth: float) -> tuple[int, int, int]:
    """``(n_behind, n_outside, visibility_violations)`` of a projection onto a (W, H) image.

    Behind: depth (m) at most ``min_depth``. Outside: in front but with ``uv`` off the pixel area
    [-0.5, W - 0.5) x [-0.5, H - 0.5). Violations: points ``proj.visible`` calls visible although they are
    behind or outside (must be 0).
    """
    W, H = image_size
    behind = proj.depth <= min_depth
    inside = (
        (proj.uv[:, 0] >= -0.5)
        & (proj.uv[:, 0] < W - 0.5)
        & (proj.uv[:, 1] >= -0.5)
        & (proj.uv[:, 1] < H - 0.5)
    )
    outside = ~behind & ~inside
    violations = int(np.sum(proj.visible & (behind | ~inside)))
    return int(behind.sum()), int(outside.sum()), violations


@dataclass(frozen=True)
class _VisibleComparison:
    """The visible points (V of them) against the depth image, each array (V,).

    ``rows`` / ``cols``: int64 pixel of each point, clipped into the image. ``depth``: the point's camera
    z-depth (m); ``rendered``: the image's depth sampled at its sub-pixel position (m, 0 = nothing).
    Masks: ``edge`` (near a depth edge of the image or of the points), ``empty`` (the camera saw nothing),
    ``occluded`` (the camera saw a surface clearly in front of the point).
    """

    rows: np.ndarray
    cols: np.ndarray
    depth: np.ndarray
    rendered: np.ndarray
    edge: np.ndarray
    empty: np.ndarray
    occluded: np.ndarray

    @property
    def keep(self) -> np.ndarray:
        """(V,) bool: the points compared (off edges, seen, not occluded)."""
        return ~self.edge & ~self.empty & ~self.occluded


def _compare_visible(
    proj: Projection,
    vis: np.ndarray,
    depth_image: np.ndarray,
    edge_radius_px: int,
    edge_jump_m: float,
    occlusion_rel: float,
    occlusion_abs_m: float,
) -> _VisibleComparison:
    """Compare the points ``vis`` (V,) indices of ``proj`` with ``depth_image`` (H, W) metres (see the
    module docstring for edges and occlusion)."""
    H, W = depth_image.shape
    uv, zv = proj.uv[vis], proj.depth[vis]
    pix = proj.pixels()[vis]
    cols, rows = np.clip(pix[:, 0], 0, W - 1), np.clip(pix[:, 1], 0, H - 1)
    edge = edge_mask(depth_image, edge_radius_px, edge_jump_m)[rows, cols]
    edge |= _point_edges(uv, zv, edge_radius_px, edge_jump_m)
    rendered = _sample_depth(depth_image, uv)
    empty = rendered <= 0
    occluded = ~empty & (rendered < zv * (1 - occlusion_rel) - occlusion_abs_m)
    return _VisibleComparison(rows, cols, zv, rendered, edge, empty, occluded)


def _class_agreement(
    class_image: np.ndarray | None,
    comparison: _VisibleComparison,
    visible_class: np.ndarray,
    uv: np.ndarray,
    radius_px: float = 0.0,
) -> tuple[np.ndarray, float]:
    """``(class_ok, agreement)``: per compared point whether its nearest pixel in ``class_image`` (H, W),
    or any pixel whose centre lies within ``radius_px`` of its sub-pixel position ``uv`` (V, 2), holds its
    class ``visible_class`` (V,), and the fraction that do (NaN with no compared point or no class image,
    when ``class_ok`` is empty)."""
    if class_image is None:
        return np.zeros(0, dtype=bool), float("nan")
    keep = comparison.keep
    image = np.asarray(class_image)
    wanted = visible_class[keep]
    class_ok = image[comparison.rows[keep], comparison.cols[keep]] == wanted
    if radius_px > 0.5 and not class_ok.all():
        H, W = image.shape
        miss = np.flatnonzero(~class_ok)
        u, v = uv[keep][miss].T
        u0, v0 = np.rint(u).astype(np.int64), np.rint(v).astype(np.int64)
        reach = int(np.ceil(radius_px))
        for dy in range(-reach, reach + 1):
            for dx in range(-reach, reach + 1):
                c, r = u0 + dx, v0 + dy
                near = ((c - u) ** 2 + (r - v) ** 2 <= radius_px**2) & (c >= 0) & (c < W) & (r >= 0) & (r < H)
                hit = near & (image[np.clip(r, 0, H - 1), np.clip(c, 0, W - 1)] == wanted[miss])
                class_ok[miss[hit]] = True
    return class_ok, float(np.mean(class_ok)) if int(keep.sum()) else float("nan")


def consistency_stats(
    points: np.ndarray,
    point_class: np.ndarray,
    depth_image: np.ndarray,
    class_image: np.ndarray | None,
    K: np.ndarray,
    T_cam_from_points: np.ndarray | None = None,
    *,
    edge_radius_px: int = 3,
    edge_jump_m: float = 0.5,
    occlusion_rel: float = 0.05,
    occlusion_abs_m: float = 0.2,
    min_depth: float = 1e-3,
    keep_arrays: bool = False,
    unrendered_class: int | None = None,
    compared: np.ndarray | None = None,
    class_radius_rad: float = 0.0,
) -> dict[str, Any]:
    """Compare (N, 3) points (frame mapped to the OpenCV camera by ``T_cam_from_points``, camera frame
    when None) with a depth image (H, W) in metres and a class image (H, W) of the same class ids as
    ``point_class`` (N,). ``K`` (3, 3) pixels.

    Returns a dict of plain floats / ints: ``n_points``, ``n_visible``, ``n_behind``, ``n_outside``,
    ``visibility_violations``, ``n_edge``, ``n_empty`` (visible, camera saw nothing), ``n_occluded``,
    ``n_compared`` (visible, off edges, seen, not occluded), ``median_abs_depth_error_m``,
    ``p99_abs_depth_error_m``, ``p99_rel_depth_error`` (|Δz| / z), ``max_rel_depth_error``,
    ``class_agreement`` (fraction of compared points whose pixel has their class; NaN without a class
    image) and ``occluded_fraction`` (of visible points off edges). With ``keep_arrays`` it also holds
    the per-point arrays ``_abs_err``, ``_rel_err`` and ``_class_ok`` of the compared points, which
    :func:`merge_stats` uses for exact pooled percentiles, and ``_index``, their indices into
    ``points``.

    Points of class ``unrendered_class`` (the ego, whose geoms the cameras never draw: a LiDAR with
    ``ego_returns: keep``) have no image surface to compare with and are left out before anything is
    counted, and so are the points where the (N,) bool mask ``compared`` is False (echoes on or behind
    glass and foliage, whose surface need not be the one an image shows). With ``class_radius_rad`` > 0
    (half a LiDAR beam's divergence, rad: its echo comes from the nearest surface anywhere in its
    footprint) a point's class also agrees when a pixel centre within ``class_radius_rad · min(fx, fy)``
    pixels of it holds the class.
    """
    depth_image = np.asarray(depth_image)
    H, W = depth_image.shape
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if T_cam_from_points is not None:
        pts = transform_points(T_cam_from_points, pts)
    point_class = np.asarray(point_class).reshape(-1)
    drawn = np.ones(len(pts), bool) if compared is None else np.asarray(compared, bool).reshape(-1)
    if unrendered_class is not None:
        drawn = drawn & (point_class != unrendered_class)
    index = np.flatnonzero(drawn)
    if not drawn.all():
        pts, point_class = pts[drawn], point_class[drawn]
    proj = project_points(pts, K, (W, H), None, min_depth=min_depth)
    n_behind, n_outside, violations = _frustum_counts(proj, (W, H), min_depth)
    vis = np.nonzero(proj.visible)[0]
    c = _compare_visible(proj, vis, depth_image, edge_radius_px, edge_jump_m, occlusion_rel, occlusion_abs_m)
    keep = c.keep
    err = np.abs(c.rendered[keep] - c.depth[keep])
    rel = err / c.depth[keep]
    n_keep = int(keep.sum())
    radius_px = float(class_radius_rad) * float(min(K[0, 0], K[1, 1]))
    class_ok, agree = _class_agreement(class_image, c, point_class[vis], proj.uv[vis], radius_px)
    off_edge = int((~c.edge & ~c.empty).sum())
    n_occluded = int((~c.edge & c.occluded).sum())
    out: dict[str, Any] = {
        "n_points": len(pts),
        "n_visible": len(vis),
        "n_behind": n_behind,
        "n_outside": n_outside,
        "visibility_violations": violations,
        "n_edge": int(c.edge.sum()),
        "n_empty": int((~c.edge & c.empty).sum()),
        "n_occluded": n_occluded,
        "n_compared": n_keep,
        "median_abs_depth_error_m": _percentile(err, 50),
        "p99_abs_depth_error_m": _percentile(err, 99),
        "p99_rel_depth_error": _percentile(rel, 99),
        "max_rel_depth_error": float(rel.max()) if n_keep else float("nan"),
        "class_agreement": agree,
        "occluded_fraction": float(n_occluded / off_edge) if off_edge else 0.0,
    }
    if keep_arrays:
        out.update(_abs_err=err, _rel_err=rel, _class_ok=class_ok, _index=index[vis[keep]])
    return out


def merge_stats(stats: list[dict[str, Any]]) -> dict[str, Any]:
    """Pool several :func:`consistency_stats` results (cameras, frames): counts are summed; with the
    per-point arrays (``keep_arrays=True``) percentiles and agreement are exact over the pooled points,
    otherwise the worst camera's percentile and the count-weighted mean agreement."""
    if not stats:
        return {}
    out: dict[str, Any] = {k: int(sum(s[k] for s in stats)) for k in stats[0] if k.startswith("n_")}
    out["visibility_violations"] = int(sum(s["visibility_violations"] for s in stats))
    if all("_abs_err" in s for s in stats):
        err = np.concatenate([s["_abs_err"] for s in stats])
        rel = np.concatenate([s["_rel_err"] for s in stats])
        ok = np.concatenate([s["_class_ok"] for s in stats])
        has = len(err) > 0
        out["median_abs_depth_error_m"] = float(np.median(err)) if has else float("nan")
        out["p99_abs_depth_error_m"] = float(np.percentile(err, 99)) if has else float("nan")
        out["p99_rel_depth_error"] = float(np.percentile(rel, 99)) if has else float("nan")
        out["max_rel_depth_error"] = float(rel.max()) if has else float("nan")
        out["class_agreement"] = float(ok.mean()) if len(ok) else float("nan")
    else:
        w = np.array([s["n_compared"] for s in stats], dtype=np.float64)
        for k in (
            "median_abs_depth_error_m",
            "p99_abs_depth_error_m",
            "p99_rel_depth_error",
            "max_rel_depth_error",
        ):
            v = np.array([s[k] for s in stats], dtype=np.float64)[w > 0]
            out[k] = float(np.max(v)) if len(v) else float("nan")
        ca = np.array([s["class_agreement"] for s in stats], dtype=np.float64)
        good = (w > 0) & np.isfinite(ca)
        out["class_agreement"] = (
            float(np.sum(ca[good] * w[good]) / w[good].sum()) if good.any() else float("nan")
        )
    off = out["n_compared"] + out["n_occluded"]
    out["occluded_fraction"] = float(out["n_occluded"] / off) if off else 0.0
    return out
