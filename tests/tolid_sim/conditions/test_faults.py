"""Sensor faults: dead channels, mount vibration, the cross-sensor spec, crosstalk points, rig checks."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from tolid_sim.classes import SIM_INDEX
from tolid_sim.conditions import ConditionRef, ConditionSet, faults
from tolid_sim.errors import SpecError, UserError
from tolid_sim.lidar import make_backend, simulate_sweep
from tolid_sim.lidar.pattern import pattern_of
from tolid_sim.lidar.testing import make_lidar, plane_scene
from tolid_sim.scene.core import ConstantVelocityTrajectory
from tolid_sim.spec import load_rig, load_rig_dict

# --- beam_missing ---


@pytest.mark.parametrize(("severity", "dead"), [(1, 8), (2, 16), (3, 24)])
def test_dead_channels_robo3d_counts(severity: int, dead: int) -> None:
    lidar = load_rig("nuscenes").lidar  # 32 beams: Robo3D nuscenes_c drops 8 / 16 / 24
    out = faults.dead_channels(lidar, severity, seed=7)
    assert out.dtype == np.int64 and out.shape == (dead,)
    assert np.all(np.diff(out) > 0) and out.min() >= 0 and out.max() < 32
    np.testing.assert_array_equal(out, faults.dead_channels(lidar, severity, seed=7))  # one draw per seed


def test_dead_channels_uniform_over_channels_and_seeds() -> None:
    lidar = make_lidar(channels=16, columns=8)
    state = np.random.get_state()
    counts = np.zeros(16)
    n = 2000
    for seed in range(n):
        counts[faults.dead_channels(lidar, 2, seed)] += 1
    assert np.random.get_state()[1].tobytes() == state[1].tobytes()  # the global generator is untouched
    # each channel is dead with probability 8/16 = 0.5: binomial sd sqrt(0.25 / 2000) = 0.011; 5 sd
    np.testing.assert_allclose(counts / n, 0.5, atol=0.056)
    assert len({tuple(faults.dead_channels(lidar, 2, s)) for s in range(50)}) > 40  # seeds differ


# --- motion_blur ---


def test_vibration_offsets_laws() -> None:
    s = 0.08
    params = {"translation_std_m": s}
    out = faults.vibration_offsets(200_000, params, np.random.default_rng(3))
    assert out.shape == (200_000, 3) and out.dtype == np.float64
    ref = np.random.default_rng(3)
    offset = ref.normal(0.0, s, 3)  # the whole-sweep offset is drawn first
    np.testing.assert_allclose(out.mean(axis=0), offset, atol=5 * 0.1 * s / math.sqrt(200_000))
    jitter_sd = out.std(axis=0)
    np.testing.assert_allclose(jitter_sd, [0.1 * s, 0.1 * s, 0.05 * s], rtol=0.01)  # sd of sd ~0.16 %
    assert np.abs(out - offset).max() <= 3 * s
    # the whole-sweep offset has sd s per axis: 4000 short sweeps, sd of an sd estimate ~1.1 %
    means = np.array(
        [faults.vibration_offsets(4, params, np.random.default_rng(k)).mean(axis=0) for k in range(4000)]
    )
    np.testing.assert_allclose(means.std(axis=0), s, rtol=0.05)


# --- cross_sensor ---


def _elevation_positions(lidar, kept):  # type: ignore[no-untyped-def]
    order = np.argsort(lidar.beams.elevations(), kind="stable")
    rank = np.empty_like(order)
    rank[order] = np.arange(order.size)
    return np.sort(rank[kept])


def test_cross_sensor_matches_robo3d_patterns_on_32_beams() -> None:
    lidar = load_rig("nuscenes").lidar
    light = _elevation_positions(lidar, faults.cross_sensor_kept(lidar, 1))
    moderate = _elevation_positions(lidar, faults.cross_sensor_kept(lidar, 2))
    heavy = _elevation_positions(lidar, faults.cross_sensor_kept(lidar, 3))
    # Robo3D gen_cross_sensor.py: drop arange(1, 32, 4) (light), arange(1, 32, 2) (moderate)
    np.testing.assert_array_equal(light, np.setdiff1d(np.arange(32), np.arange(1, 32, 4)))
    np.testing.assert_array_equal(moderate, np.setdiff1d(np.arange(32), np.arange(1, 32, 2)))
    np.testing.assert_array_equal(heavy, np.arange(0, 32, 4))


@pytest.mark.parametrize("preset", ["semantickitti", "ouster128", "pandaset64", "nuscenes"])
@pytest.mark.parametrize("severity", [1, 2, 3])
def test_cross_sensor_spec_tables_consistent(preset: str, severity: int) -> None:
    lidar = load_rig(preset).lidar
    small = faults.cross_sensor_lidar(lidar, severity)
    kept = faults.cross_sensor_kept(lidar, severity)
    J = lidar.n_channels
    assert small.n_channels == len(kept) == faults.cross_sensor_channels(J, severity)
    b, s = lidar.beams, small.beams
    np.testing.assert_allclose(s.elevations(), b.elevations()[kept], atol=1e-12)
    np.testing.assert_allclose(s.azimuth_offsets(), b.azimuth_offsets()[kept], atol=1e-12)
    np.testing.assert_allclose(s.time_offsets(), b.time_offsets()[kept], atol=1e-15)
    np.testing.assert_allclose(s.origin_offsets(), b.origin_offsets()[kept], atol=1e-12)
    for name in ("azimuth_offset_deg", "time_offset_us", "origin_offset_m"):
        assert (getattr(s, name) is None) == (getattr(b, name) is None)
    assert small.azimuth.n_columns == round(lidar.azimuth.n_columns / 2)
    assert (small.azimuth.columns is None) == (lidar.azimuth.columns is None)
    a, c = lidar.model_dump(), small.model_dump()
    for d in (a, c):
        d.pop("beams")
        d["azimuth"].pop("columns")
        d["azimuth"].pop("resolution_deg")
    assert a == c  # everything else is unchanged
    pattern = pattern_of(small)  # and the sweep machinery takes it
    assert pattern.n_channels * pattern.n_columns == small.rays_per_sweep


def test_lidar_under_conditions() -> None:
    lidar = load_rig("nuscenes").lidar
    assert faults.lidar_under_conditions(lidar, ConditionSet()) is lidar
    assert faults.lidar_under_conditions(lidar, ConditionSet((ConditionRef("fog", 2),))) is lidar
    cut = faults.lidar_under_conditions(lidar, ConditionSet((ConditionRef("cross_sensor", 2),)))
    assert cut.n_channels == 16 and cut.azimuth.n_columns == 542 and cut.name == lidar.name


def _rig_with_channels(n: int):  # type: ignore[no-untyped-def]
    data = load_rig("nuscenes").to_dict()
    lid = data["lidars"][0]
    lid["beams"] = {"elevation_deg": {"min": -20.0, "max": 10.0, "count": n}}
    return data


def test_check_rig_conditions_refuses_too_small_sensors() -> None:
    rig = load_rig_dict(_rig_with_channels(8))
    assert rig.with_conditions([ConditionRef("cross_sensor", 2)]).lidar.n_channels == 8  # keeps 4: fine
    with pytest.raises(SpecError, match=r"cross_sensor:3.*would keep 2"):
        rig.with_conditions([ConditionRef("cross_sensor", 3)])
    one = load_rig_dict(_rig_with_channels(1))
    one.with_conditions([ConditionRef("beam_missing", 1)])  # round(0.25) = 0 dead
    with pytest.raises(SpecError, match=r"beam_missing:2.*lose all"):
        one.with_conditions([ConditionRef("beam_missing", 2)])


# --- crosstalk ---


def _sweep(lidar, moving: bool = False, seed: int = 0):  # type: ignore[no-untyped-def]
    traj = ConstantVelocityTrajectory((0.0, 0.0, 0.0), 0.3, 15.0) if moving else None
    compiled = plane_scene(ego_trajectory=traj) if moving else plane_scene()
    backend = make_backend("mujoco", compiled, threads=1)
    return simulate_sweep(compiled, compiled.new_data(), lidar, 1.0, np.random.default_rng(seed), backend)


FIELDS = ("points", "intensity", "ring", "column", "time", "sim_class", "instance", "geom", "range_m",
          "return_index", "strongest", "surface", "cos_incidence")  # fmt: skip


def _check_crosstalk(before, after, lidar, k: int) -> np.ndarray:  # type: ignore[no-untyped-def]
    """Asserts the invariants; returns the mask of crosstalk points in ``after``."""
    J = lidar.n_channels
    noise = after.geom == -1
    assert noise.sum() == k
    chosen = after.column[noise].astype(np.int64) * J + after.ring[noise]
    assert np.unique(chosen).size == k  # one point per drawn beam, beams without replacement
    key_before = before.column.astype(np.int64) * J + before.ring
    kept = ~np.isin(key_before, chosen)
    key_after = after.column.astype(np.int64) * J + after.ring
    assert not np.isin(key_after[~noise], chosen).any()  # every point of a drawn beam is gone
    for f in FIELDS:  # every other point unchanged, in order
        a, b = getattr(after, f), getattr(before, f)
        assert a.dtype == b.dtype
        np.testing.assert_array_equal(a[~noise], b[kept])
    assert np.all(np.diff(key_after) >= 0)  # beam order kept
    assert (after.sim_class[noise] == SIM_INDEX["noise"]).all() and (after.instance[noise] == 0).all()
    assert after.strongest[noise].all() and (after.return_index[noise] == 0).all()
    assert (after.surface[noise] == 0).all() and (after.cos_incidence[noise] == 0).all()
    hi = faults.CROSSTALK_MAX_INTENSITY * lidar.intensity.scale
    assert (after.intensity[noise] >= 0).all() and (after.intensity[noise] <= hi).all()
    assert len(after) == len(before) - int((~kept).sum()) + k
    return noise


def test_crosstalk_count_and_untouched_points() -> None:
    lidar = make_lidar(channels=16, columns=360, elevation=(-25.0, -2.0))
    before = _sweep(lidar)
    params = ConditionRef("crosstalk", 3).params  # 0.010 of the 5760 beams
    after = faults.add_crosstalk(before, lidar, params, np.random.default_rng(1))
    noise = _check_crosstalk(before, after, lidar, k=round(0.010 * 16 * 360))
    assert noise.sum() == 58
    pattern = pattern_of(lidar)
    t = pattern.column_time[after.column[noise]] + pattern.time_offset[after.ring[noise]]
    np.testing.assert_allclose(after.time[noise], t)


def test_crosstalk_ranges_uniform_and_on_the_beam_of_a_moving_sensor() -> None:
    lidar = make_lidar(channels=16, columns=360, elevation=(-25.0, -2.0), range_m={"min": 0.5, "max": 120.0})
    before = _sweep(lidar, moving=True)
    assert before.motion_compensated
    after = faults.add_crosstalk(before, lidar, {"beam_fraction": 0.4}, np.random.default_rng(5))
    noise = _check_crosstalk(before, after, lidar, k=round(0.4 * 5760))
    r = after.range_m[noise].astype(np.float64)
    # uniform on [0.5, 120]: KS at a fixed seed (p = 0.16 measured), mean within 4 standard errors
    # (1.6 measured)
    assert stats.kstest(r, stats.uniform(0.5, 119.5).cdf).pvalue > 0.01
    assert abs(r.mean() - 60.25) < 4 * 119.5 / math.sqrt(12 * r.size)
    # in the world each point lies at its range along its beam from the sensor pose of its column
    pattern = pattern_of(lidar)
    col, ring = after.column[noise], after.ring[noise]
    T = after.T_world_from_lidar_columns[col]
    d = pattern.directions(subrays=False)[col, ring]
    expected = T[:, :3, 3] + np.einsum("nij,nj->ni", T[:, :3, :3], r[:, None] * d)
    np.testing.assert_allclose(after.points_world()[noise], expected, atol=2e-4)  # float32 storage


def test_crosstalk_counters_with_no_return_points_and_exclusions() -> None:
    lidar = make_lidar(channels=8, columns=200, elevation=(-20.0, 10.0), no_return_points="origin")
    before = _sweep(lidar)
    assert before.n_no_return > 0 and len(before) == 8 * 200
    dead = np.array([0, 3], dtype=np.int64)
    after = faults.add_crosstalk(before, lidar, {"beam_fraction": 0.3}, np.random.default_rng(2), dead)
    noise = _check_crosstalk(before, after, lidar, k=round(0.3 * 1600))
    assert not np.isin(after.ring[noise], dead).any()
    assert after.n_no_return == int(np.count_nonzero(after.range_m[~noise] == 0))
    assert len(after) == 8 * 200  # one point per beam still
    assert (after.n_hits, after.n_rays, after.n_dropped) == (before.n_hits, before.n_rays, before.n_dropped)


def test_crosstalk_refuses_another_spec() -> None:
    lidar = make_lidar(channels=8, columns=100, elevation=(-20.0, -2.0))
    sweep = _sweep(lidar)
    with pytest.raises(ValueError, match="lidar_under_conditions"):
        faults.add_crosstalk(sweep, make_lidar(channels=4, columns=100), {"beam_fraction": 0.01},
                             np.random.default_rng(0))  # fmt: skip


def test_cross_sensor_uniform_beams_and_an_invalid_cut() -> None:
    lidar = make_lidar(channels=32, columns=1000, elevation=(-30.0, 10.0))
    small = faults.cross_sensor_lidar(lidar, 2)
    assert isinstance(small.beams.elevation_deg, list) and small.n_channels == 16
    np.testing.assert_allclose(small.beams.elevations(), lidar.beams.elevations()[::2], atol=1e-12)
    assert small.azimuth.columns == 500
    narrow = make_lidar(channels=16, columns=1, fov_deg=1.0, azimuth={"fov_deg": 1.0, "resolution_deg": 0.6})
    with pytest.raises(UserError, match=r"cross_sensor:1: LiDAR 'TEST_LIDAR'.*resolution_deg"):
        faults.cross_sensor_lidar(narrow, 1)


def test_crosstalk_time_of_a_sweep_without_rolling() -> None:
    lidar = make_lidar(channels=8, columns=100, elevation=(-20.0, -2.0), rolling=False)
    before = _sweep(lidar)
    after = faults.add_crosstalk(before, lidar, {"beam_fraction": 0.1}, np.random.default_rng(0))
    noise = _check_crosstalk(before, after, lidar, k=80)
    np.testing.assert_array_equal(after.time[noise], pattern_of(lidar).period)
    np.testing.assert_array_equal(np.unique(before.time), pattern_of(lidar).period)
