"""Paths and trajectories: smoothness, speed limits, wrap-around, vectorised poses."""

from __future__ import annotations

import numpy as np
import pytest

from tolid_sim.scene import motion


def _yaw(T: np.ndarray) -> np.ndarray:
    return np.unwrap(np.arctan2(T[..., 1, 0], T[..., 0, 0]))


@pytest.mark.parametrize("ccw", [True, False])
def test_rounded_rectangle_is_closed_smooth_and_arc_length_parametrised(ccw):
    p = motion.rounded_rectangle(-40, 40, -30, 30, 8.0, ccw=ccw, start=2)
    expected = 2 * (80 - 16) + 2 * (60 - 16) + 2 * np.pi * 8
    assert p.length == pytest.approx(expected, rel=1e-4)
    assert np.allclose(p.xy[0], p.xy[-1])
    assert p.heading[-1] - p.heading[0] == pytest.approx(2 * np.pi if ccw else -2 * np.pi)
    step = np.diff(p.s)
    assert step.max() <= motion.SAMPLE_STEP + 1e-9
    assert np.abs(np.diff(p.heading)).max() < 0.05  # no heading jumps
    assert set(np.round(np.abs(p.curvature[p.curvature != 0]), 6)) == {round(1 / 8, 6)}


def test_trajectory_speed_limits_and_continuity():
    p = motion.rounded_rectangle(-50, 50, -50, 50, 6.0, ccw=True)
    tr = motion.drive(p, cruise=11.0, lateral_accel=2.0, accel=1.5, decel=2.5, s0=13.0)
    t = np.linspace(0.0, 120.0, 24001)
    T = tr.pose(t)
    v = tr.velocity(t)
    assert T.shape == (t.size, 4, 4) and v.shape == (t.size, 3)
    speed = np.linalg.norm(v, axis=1)
    assert speed.max() <= 11.0 + 1e-9
    assert speed.min() >= np.sqrt(2.0 * 6.0) - 1e-6  # curve speed limit sqrt(a_lat * r)
    dt = t[1] - t[0]
    steps = np.linalg.norm(np.diff(T[:, :3, 3], axis=0), axis=1)
    assert steps.max() <= 11.0 * dt * 1.01  # no jumps, also across the lap wrap
    assert np.abs(np.diff(_yaw(T))).max() < 0.01
    # velocity agrees with the finite difference of the positions
    fd = np.diff(T[:, :3, 3], axis=0) / dt
    assert np.abs(fd - 0.5 * (v[1:] + v[:-1])).max() < 0.3
    # longitudinal acceleration stays within the limits (finite differences of speed)
    acc = np.diff(speed) / dt
    assert acc.max() <= 1.5 + 0.05 and acc.min() >= -2.5 - 0.05
    # periodic: one lap later the pose repeats
    assert np.allclose(tr.pose(3.0), tr.pose(3.0 + tr.period), atol=1e-6)


def test_pose_is_vectorised_and_deterministic():
    p = motion.rounded_rectangle(0, 30, 0, 20, 4.0, ccw=False)
    tr = motion.drive(p, 8.0, 2.0, 1.5, 2.5)
    t = np.arange(12.0).reshape(3, 4) * 0.7
    T = tr.pose(t)
    assert T.shape == (3, 4, 4, 4)
    assert np.allclose(T[1, 2], tr.pose(float(t[1, 2])))
    R = T[..., :3, :3]
    assert np.allclose(np.einsum("...ji,...jk->...ik", R, R), np.eye(3), atol=1e-12)
    assert np.allclose(T[..., 2, 3], 0.0)


def test_open_path_stops_gracefully():
    path = motion.filleted_polyline(np.array([[0.0, 0.0], [60.0, 0.0], [60.0, 40.0]]), 10.0, closed=False)
    tr = motion.drive(path, 10.0, 2.0, 1.5, 2.5)
    end = tr.pose(tr.period + 50.0)
    assert np.allclose(end[:3, 3], [60.0, 40.0, 0.0], atol=1e-6)
    assert np.allclose(tr.velocity(tr.period + 1.0), 0.0)
    speed = np.linalg.norm(tr.velocity(np.linspace(0, tr.period, 2000)), axis=1)
    assert np.all(np.diff(speed[-200:]) <= 1e-9)  # decelerating into the stop


def test_trailer_lag_follows_the_same_path():
    p = motion.rounded_rectangle(-30, 30, -30, 30, 10.0, ccw=True)
    lead = motion.drive(p, 8.0, 2.0, 1.5, 2.5, s0=20.0)
    follow = motion.drive(p, 8.0, 2.0, 1.5, 2.5, s0=20.0, lag=7.0)
    t = np.linspace(0, 30, 301)
    assert np.allclose(follow.arc_length(t), lead.arc_length(t))
    gap = np.linalg.norm(lead.pose(t)[:, :2, 3] - follow.pose(t)[:, :2, 3], axis=1)
    assert gap.max() <= 7.0 + 1e-6 and gap.min() > 6.0  # chord <= arc length


def test_offset_keeps_heading_and_scales_curvature():
    p = motion.rounded_rectangle(-20, 20, -20, 20, 5.0, ccw=True)
    q = p.offset(-2.0)  # to the right of counter-clockwise travel: outward
    assert np.allclose(q.heading, p.heading)
    arc = p.curvature > 0
    assert np.allclose(q.curvature[arc], 1 / 7.0)
    assert q.length == pytest.approx(p.length + 2 * np.pi * 2.0, rel=1e-3)
