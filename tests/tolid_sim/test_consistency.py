"""consistency_stats on synthetic depth / class images (no rendering)."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from tolid_sim import geometry
from tolid_sim.consistency import consistency_stats, edge_mask, merge_stats

W, H = 120, 80
K = geometry.intrinsic_matrix(100.0, 90.0, 57.3, 41.2)


def _wall(n=(0.2, -0.1, 1.0), z0=8.0):
    """Depth image of the plane n·X = n_z·z0 and its class image (class 3 left half, 4 right half)."""
    n = np.asarray(n) / np.linalg.norm(n)
    rays = geometry.pixel_rays(K, (W, H))
    depth = (n[2] * z0 / (rays @ n)).astype(np.float32)
    cls = np.where(np.arange(W)[None, :] < W // 2, 3, 4).repeat(H, 0).astype(np.int16)
    return depth, cls, n, z0


def _points_on(n, z0, uv):
    rays = np.c_[(uv[:, 0] - K[0, 2]) / K[0, 0], (uv[:, 1] - K[1, 2]) / K[1, 1], np.ones(len(uv))]
    z = n[2] * z0 / (rays @ n)
    return rays * z[:, None]


def _uv(rng, n, margin=0.0):
    return np.c_[rng.uniform(margin, W - 1 - margin, n), rng.uniform(margin, H - 1 - margin, n)]


def test_mujoco_not_imported():
    code = "import sys, tolid_sim.consistency; print('mujoco' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "False"


def test_points_on_the_rendered_plane_agree_exactly():
    depth, cls, n, z0 = _wall()
    rng = np.random.default_rng(0)
    uv = _uv(rng, 2000)
    pts = _points_on(n, z0, uv)
    pix = np.floor(uv + 0.5).astype(int)
    pc = cls[pix[:, 1], pix[:, 0]]
    s = consistency_stats(pts, pc, depth, cls, K)
    assert s["n_visible"] == 2000 and s["visibility_violations"] == 0
    assert s["n_compared"] > 1900
    assert s["median_abs_depth_error_m"] < 1e-4  # bilinear in inverse depth: exact for planes
    assert s["p99_rel_depth_error"] < 1e-5
    assert s["class_agreement"] == 1.0 and s["n_occluded"] == 0


def test_behind_and_outside_points_are_never_visible():
    depth, cls, n, z0 = _wall()
    pts = np.array(
        [
            [0.0, 0.0, -5.0],  # behind, would project inside
            [1.0, 1.0, -1e-9],
            [0.0, 0.0, 0.0],
            [100.0, 0.0, 5.0],  # far right
            [0.0, -100.0, 5.0],  # above
            [(-0.5 - K[0, 2]) / K[0, 0] * 5, 0.0, 5.0],  # exactly on the left image border: visible
            [(W - 0.5 - K[0, 2]) / K[0, 0] * 5 + 1e-9, 0.0, 5.0],  # just past the right border
        ]
    )
    s = consistency_stats(pts, np.zeros(len(pts)), depth, cls, K)
    assert s["n_behind"] == 3 and s["n_outside"] == 3 and s["n_visible"] == 1
    assert s["visibility_violations"] == 0


def test_transform_and_miscalibration_are_detected():
    depth, cls, n, z0 = _wall(n=(0.6, 0.0, 1.0), z0=6.0)
    rng = np.random.default_rng(1)
    uv = _uv(rng, 3000, margin=2)
    pts_cam = _points_on(n, z0, uv)
    pix = np.floor(uv + 0.5).astype(int)
    pc = cls[pix[:, 1], pix[:, 0]]
    T_cam_from_lidar = geometry.make_transform(geometry.rpy_to_matrix(0.1, -0.05, 0.3), [0.4, -0.2, 1.1])
    pts_lidar = geometry.transform_points(geometry.invert_transform(T_cam_from_lidar), pts_cam)
    good = consistency_stats(pts_lidar, pc, depth, cls, K, T_cam_from_lidar)
    assert good["median_abs_depth_error_m"] < 1e-4 and good["class_agreement"] == 1.0
    # a 1° yaw error of the extrinsics shows in the depth errors of the slanted wall
    bad_T = geometry.make_transform(geometry.yaw_matrix(np.radians(1.0))) @ T_cam_from_lidar
    bad = consistency_stats(pts_lidar, pc, depth, cls, K, bad_T)
    assert bad["median_abs_depth_error_m"] > 0.01 or bad["class_agreement"] < 0.99


def test_edges_and_occlusions_are_left_out():
    depth = np.full((H, W), 10.0, np.float32)
    depth[:, 60:] = 4.0  # a near object on the right half: a depth step at column 59.5
    depth[:10, :] = 0.0  # sky
    cls = np.where(depth == 4.0, 2, 1).astype(np.int16)
    uv = np.array(
        [[20.0, 40.0], [58.0, 40.0], [61.0, 40.0], [90.0, 40.0], [30.0, 12.0], [30.0, 5.0], [90.0, 50.0]]
    )
    z = np.array([10.0, 10.0, 4.0, 4.0, 10.0, 30.0, 9.0])  # last: behind the near object (occluded)
    pts = np.c_[(uv[:, 0] - K[0, 2]) / K[0, 0], (uv[:, 1] - K[1, 2]) / K[1, 1], np.ones(len(uv))] * z[:, None]
    pc = np.array([1, 1, 2, 2, 1, 0, 1])
    s = consistency_stats(pts, pc, depth, cls, K)
    assert s["n_visible"] == 7
    assert s["n_edge"] == 3  # the two columns beside the step and the row beside the sky
    assert s["n_empty"] == 1  # the sky point
    assert s["n_occluded"] == 1 and s["occluded_fraction"] == pytest.approx(1 / 3)
    assert s["n_compared"] == 2 and s["median_abs_depth_error_m"] < 1e-6 and s["class_agreement"] == 1.0
    # point-based edges: two points 2 px apart with a depth jump are both near an edge
    pts2 = np.array([[0.0, 0.0, 10.0], [2.0 / K[0, 0] * 4.0, 0.0, 4.0]])
    flat = np.full((H, W), 10.0, np.float32)
    s2 = consistency_stats(pts2, np.ones(2), flat, None, K)
    assert s2["n_edge"] == 2 and np.isnan(s2["class_agreement"])


def test_edge_mask_window():
    d = np.zeros((20, 20), np.float32)
    d[:, 10:] = 1.0
    m = edge_mask(d, radius_px=3, jump_m=0.5)
    assert m[:, 7:13].all() and not m[:, :7].any() and not m[:, 13:].any()


def test_merge_stats_pools_exactly():
    depth, cls, n, z0 = _wall()
    rng = np.random.default_rng(2)
    parts = []
    for _ in range(3):
        uv = _uv(rng, 500)
        pts = _points_on(n, z0, uv) * 1.001  # 0.1 % too far
        pix = np.floor(uv + 0.5).astype(int)
        parts.append(consistency_stats(pts, cls[pix[:, 1], pix[:, 0]], depth, cls, K, keep_arrays=True))
    m = merge_stats(parts)
    assert m["n_visible"] == 1500 and m["n_compared"] == sum(p["n_compared"] for p in parts)
    assert m["p99_rel_depth_error"] == pytest.approx(1e-3, rel=0.01)
    assert m["class_agreement"] == 1.0
    plain = merge_stats([{k: v for k, v in p.items() if not k.startswith("_")} for p in parts])
    assert plain["p99_rel_depth_error"] >= m["p99_rel_depth_error"] * 0.999
    assert merge_stats([]) == {}


def test_unrendered_class_points_are_left_out_before_counting():
    """Points of the class the cameras never draw (the ego) are not compared: 300 of them floating 1 m in
    front of the camera would otherwise be 300 visible points with a depth error of ~7 m."""
    depth, cls, n, z0 = _wall()
    rng = np.random.default_rng(1)
    wall = _points_on(n, z0, _uv(rng, 500))
    ego = _points_on(np.array([0.0, 0.0, 1.0]), 1.0, _uv(rng, 300))
    pts = np.vstack([wall, ego])
    pc = np.r_[np.full(500, 3), np.full(300, 27)]
    both = consistency_stats(pts, pc, depth, cls, K)
    assert both["n_points"] == 800 and both["p99_rel_depth_error"] > 1.0
    s = consistency_stats(pts, pc, depth, cls, K, unrendered_class=27)
    alone = consistency_stats(wall, pc[:500], depth, cls, K)
    assert s["n_points"] == 500 and s == alone


def test_class_radius_matches_classes_within_a_beam_footprint():
    """A point labelled 3 at 1.6 px right of the class boundary (x = 59.5: class 3 left, 4 right) takes
    class 4 at its nearest pixel; with a class radius of 2 px (20 mrad at fx 100, fy 90 -> 1.8 px: the
    smaller focal length) a class-3 pixel centre lies within reach (x = 59 at 2.1 px: not; with 25 mrad,
    2.25 px: yes), and a point of a class the image never shows disagrees at any radius."""
    depth, cls, n, z0 = _wall()
    uv = np.array([[61.1, 40.0], [61.1, 40.0]])
    pts = _points_on(n, z0, uv)
    labels = np.array([3, 9])
    agree = {
        r: consistency_stats(pts, labels, depth, cls, K, keep_arrays=True, class_radius_rad=r)[
            "_class_ok"
        ].tolist()
        for r in (0.0, 0.020, 0.025, 0.2)
    }
    assert agree[0.0] == [False, False]
    assert agree[0.020] == [False, False]  # 1.8 px: the nearest class-3 centre (59, 40) is 2.1 px away
    assert agree[0.025] == [True, False]  # 2.25 px
    assert agree[0.2] == [True, False]


def test_kept_arrays_name_the_compared_points():
    """``_index`` points into the input: masked-out, behind-camera and unrendered points are skipped, and
    the kept errors are those of the indexed points."""
    depth, cls, n, z0 = _wall()
    rng = np.random.default_rng(5)
    uv = _uv(rng, 200, margin=5)
    pts = _points_on(n, z0, uv)
    pts[::7] *= 1.0 + np.arange(len(pts[::7]))[:, None] * 1e-4  # a known error on every 7th point
    pts[3] = (0.0, 0.0, -1.0)  # behind the camera
    labels = np.where(uv[:, 0] < W // 2, 3, 4)
    labels[10] = 99  # "ego": never drawn
    compared = np.ones(len(pts), bool)
    compared[20:30] = False
    s = consistency_stats(
        pts, labels, depth, cls, K, keep_arrays=True, unrendered_class=99, compared=compared
    )
    idx = s["_index"]
    assert len(idx) == s["n_compared"] == len(s["_abs_err"])
    assert not {3, 10, *range(20, 30)} & set(idx.tolist())
    assert np.all(np.diff(idx) > 0)
    z = pts[idx, 2]
    true_z = _points_on(n, z0, uv[idx])[:, 2]
    np.testing.assert_allclose(s["_abs_err"], np.abs(z - true_z), atol=2e-4)
