"""Sweeps on analytic scenes: exact plane ranges, box faces, FOV, rings, ego, rolling motion, errors."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from tolid_sim.lidar import LidarSweep, embree_available, make_backend, simulate_sweep
from tolid_sim.lidar.testing import (
    TINY_EGO,
    AgentDef,
    GeomDef,
    make_lidar,
    make_scene,
    plane_scene,
    room_scene,
)
from tolid_sim.scene.core import ConstantVelocityTrajectory, StaticTrajectory

BACKENDS = ["mujoco"] + (["embree"] if embree_available() else [])


def _sweep(compiled, lidar, backend: str, t_end: float = 1.0, seed: int = 0, **kw) -> LidarSweep:  # type: ignore[no-untyped-def]
    b = make_backend(backend, compiled, threads=1)
    return simulate_sweep(compiled, compiled.new_data(), lidar, t_end, np.random.default_rng(seed), b, **kw)


def _assert_valid(s: LidarSweep) -> None:
    n = len(s)
    assert s.points.shape == (n, 3) and s.points.dtype == np.float32
    assert np.isfinite(s.points).all() and np.isfinite(s.intensity).all() and np.isfinite(s.time).all()
    assert s.ring.dtype == np.uint16 and s.column.dtype == np.uint32 and s.time.dtype == np.float64
    assert s.sim_class.dtype == np.int16 and s.instance.dtype == np.int32 and s.range_m.dtype == np.float32
    for f in ("intensity", "ring", "column", "time", "sim_class", "instance", "geom", "range_m"):
        assert getattr(s, f).shape == (n,)


@pytest.mark.parametrize("backend", BACKENDS)
def test_plane_exact_ranges_and_rings(backend: str) -> None:
    h = 1.8
    lidar = make_lidar(
        channels=12, columns=90, elevation=(-24.0, -2.0), height=h, range_m={"min": 0.1, "max": 200}
    )
    s = _sweep(plane_scene(), lidar, backend)
    _assert_valid(s)
    assert len(s) == 12 * 90
    elev = np.deg2rad(np.linspace(-24, -2, 12))
    np.testing.assert_allclose(s.range_m, h / np.sin(-elev[s.ring]), rtol=2e-6, atol=1e-5)
    np.testing.assert_allclose(s.points[:, 2], -h, atol=2e-5)
    ring_elev = np.arctan2(s.points[:, 2], np.linalg.norm(s.points[:, :2], axis=1))
    np.testing.assert_allclose(ring_elev, elev[s.ring], atol=1e-6)
    assert np.unique(s.ring).size == lidar.n_channels
    assert (s.sim_class == 11).all()  # road


@pytest.mark.parametrize("backend", BACKENDS)
def test_room_points_on_faces(backend: str) -> None:
    half, centre = (10.0, 6.0, 4.0), (0.0, 0.0, 2.0)
    scene = room_scene(half, centre)
    lidar = make_lidar(channels=32, columns=180, elevation=(-60.0, 60.0), height=1.5)
    s = _sweep(scene, lidar, backend)
    _assert_valid(s)
    assert len(s) == lidar.rays_per_sweep  # closed room: every ray returns
    assert np.unique(s.ring).size == 32
    w = s.points_world()
    dev = np.abs(np.abs(w - np.asarray(centre)) - np.asarray(half))  # distance to each face plane
    face = np.argmin(dev, axis=1)
    assert dev.min(axis=1).max() < 1e-4
    # The instance id names the face that was hit (+x, -x, +y, -y, top, bottom).
    sign = np.sign(w - np.asarray(centre))[np.arange(len(w)), face]
    expected = np.where(
        face == 0,
        np.where(sign > 0, 1, 2),
        np.where(face == 1, np.where(sign > 0, 3, 4), np.where(sign > 0, 5, 6)),
    )
    np.testing.assert_array_equal(s.instance, expected)


@pytest.mark.parametrize("backend", BACKENDS)
def test_forward_sensor_stays_in_fov(backend: str) -> None:
    lidar = make_lidar(channels=16, columns=120, fov_deg=60.0, elevation=(-20.0, 20.0), height=1.5)
    s = _sweep(room_scene(), lidar, backend)
    assert len(s) == 16 * 120
    az = np.degrees(np.arctan2(s.points[:, 1], s.points[:, 0]))
    assert np.abs(az).max() <= 30.0


def test_same_seed_same_sweep_and_noise_differs_across_seeds() -> None:
    lidar = make_lidar(
        channels=16, columns=180, noise={"range_std_m": 0.05}, drop={"model": "physical", "general_rate": 0.1}
    )
    scene = room_scene()
    a, b, c = (_sweep(scene, lidar, BACKENDS[-1], seed=k) for k in (7, 7, 8))
    for f in ("points", "intensity", "ring", "column", "time", "instance", "range_m"):
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f))
    assert len(a) != len(c) or not np.array_equal(a.range_m, c.range_m)


@pytest.mark.parametrize("backend", BACKENDS)
def test_ego_body_blocks_rays(backend: str) -> None:
    # A big ego under a roof sensor: downward rays meet the roof and return nothing (no pass-through).
    ground = GeomDef("plane", (100.0, 100.0, 1.0), sim_class="road")
    scene = make_scene([ground], ego_size=(4.0, 2.0, 1.5, 1.0))
    lidar = make_lidar(
        channels=16, columns=90, elevation=(-60.0, -5.0), height=1.7, range_m={"min": 0.05, "max": 100}
    )
    s = _sweep(scene, lidar, backend)
    _assert_valid(s)
    assert s.n_ego > 0 and len(s) + s.n_ego == s.n_rays
    assert (s.sim_class != 27).all()  # never the ego class
    w = s.points_world()
    under_ego = (w[:, 0] > -1.0) & (w[:, 0] < 3.0) & (np.abs(w[:, 1]) < 1.0)
    assert not under_ego.any()


@pytest.mark.parametrize("backend", BACKENDS)
def test_rolling_sweep_on_moving_ego(backend: str) -> None:
    v = 10.0
    wall = GeomDef("box", (0.1, 50.0, 10.0), (30.0, 0.0, 5.0), sim_class="wall")
    ego = ConstantVelocityTrajectory((0.0, 0.0, 0.0), 0.0, v)
    scene = make_scene([wall], ego_trajectory=ego, ego_size=TINY_EGO)
    kw = {"channels": 8, "columns": 72, "fov_deg": 90.0, "elevation": (-5.0, 5.0), "height": 2.0}
    t_end = 1.0
    comp = _sweep(scene, make_lidar(**kw), backend, t_end)
    raw = _sweep(scene, make_lidar(**kw, motion_compensate=False), backend, t_end)
    still = _sweep(scene, make_lidar(**kw, rolling=False), backend, t_end)
    assert comp.motion_compensated and not raw.motion_compensated and still.motion_compensated
    np.testing.assert_array_equal(comp.ring, raw.ring)
    x_wall = 30.0 - 0.1 - v * t_end  # wall face in the sensor frame at t_end
    np.testing.assert_allclose(comp.points[:, 0], x_wall, atol=1e-4)
    np.testing.assert_allclose(still.points[:, 0], x_wall, atol=1e-4)
    # Raw points sit where the sensor was at its firing time: displaced by v (t_end - t).
    t = comp.t_start + comp.time
    np.testing.assert_allclose(raw.points[:, 0] - comp.points[:, 0], v * (t_end - t), atol=1e-4)
    assert (raw.points[:, 0] - comp.points[:, 0]).max() > 0.5 * v * (t_end - comp.t_start)
    np.testing.assert_allclose(raw.points_world(), comp.points_world(), atol=1e-4)
    np.testing.assert_allclose(comp.time, np.arange(72)[comp.column] * 0.1 / 72)


@pytest.mark.parametrize("backend", BACKENDS)
def test_time_slices_bound_the_agent_error(backend: str) -> None:
    # An agent wall drives towards the static sensor; fewer slices pose it at the slice's middle column.
    v = 15.0
    agent = AgentDef(7, ConstantVelocityTrajectory((25.0, 0.0, 0.0), math.pi, v), size=(1.0, 40.0, 6.0))
    scene = make_scene([], [agent], ego_trajectory=StaticTrajectory(np.eye(4)), ego_size=TINY_EGO)
    lidar = make_lidar(channels=4, columns=360, fov_deg=60.0, elevation=(-2.0, 2.0), height=2.0)
    exact = _sweep(scene, lidar, backend)
    assert len(exact) == 4 * 360 and (exact.instance == 7).all()
    period = 1.0 / lidar.rate_hz
    # The wall face at each column's own time: x = 25 - 0.5 - v t.
    t = exact.t_start + exact.time
    np.testing.assert_allclose(exact.points_world()[:, 0], 24.5 - v * t, atol=1e-4)
    for slices in (1, 4, 30):
        s = _sweep(scene, lidar, backend, slices=slices)
        err = np.abs(s.points_world()[:, 0] - exact.points_world()[:, 0])
        bound = v * period / (2 * slices)
        assert err.max() <= bound + 1e-3
        assert err.max() >= 0.5 * bound


def test_all_miss_warns_and_returns_empty_sweep() -> None:
    lidar = make_lidar(channels=4, columns=36, elevation=(10.0, 30.0))  # all beams up into an empty sky
    with pytest.warns(RuntimeWarning, match="no ray returned"):
        s = _sweep(plane_scene(), lidar, BACKENDS[-1])
    _assert_valid(s)
    assert len(s) == 0 and s.n_rays == 4 * 36
    # A sensor inside a small closed box: every return is shorter than the minimum range.
    box = GeomDef("box", (0.3, 0.3, 0.3), (0.0, 0.0, 2.0))
    scene = make_scene([box], ego_size=TINY_EGO)
    with pytest.warns(RuntimeWarning, match="inside a geom"):
        s = _sweep(scene, make_lidar(channels=4, columns=36, range_m={"min": 1.0, "max": 50.0}), BACKENDS[-1])
    assert len(s) == 0 and s.n_out_of_range == s.n_rays


def test_no_warning_for_normal_sweeps() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        s = _sweep(room_scene(), make_lidar(channels=4, columns=36), BACKENDS[-1])
    assert len(s) > 0
