"""Fog (Hahner et al. ICCV 2021) in the sweep: the soft-target table against direct quadrature, the
near cluster of fog echoes, and the two-way extinction law on a wall's survival under the drop model."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from tolid_sim.classes import SIM_INDEX
from tolid_sim.conditions import ConditionRef, ConditionSet
from tolid_sim.conditions.registry import CONDITIONS
from tolid_sim.lidar import simulate_sweep, weather
from tolid_sim.lidar.kernels import SURFACE_AIRBORNE
from tolid_sim.lidar.realism import keep_probability
from tolid_sim.lidar.testing import TINY_EGO, GeomDef, make_lidar, make_scene
from tolid_sim.spec import Drop, Intensity

ATT = 1e-4  # clear-air attenuation (1/m)
WALL_X, RHO_WALL = 30.0, 0.5


def _fog(severity: int) -> ConditionSet:
    return ConditionSet((ConditionRef("fog", severity),))


@pytest.mark.parametrize("severity", [1, 3])
def test_fog_table_matches_direct_integration(severity: int) -> None:
    """Peak range and power of the table at several hard-target ranges R0 against Simpson quadrature of
    P_soft(R) = π·β·∫ s·ξ·exp(−2(a + α)R')/R'² dR' on a 1 cm grid of R (peak power to 0.5 %, its
    range to 2 cm); R0 beyond the table's end reads its last entry, the untruncated peak."""
    p = CONDITIONS["fog"].params[severity - 1]
    table = weather.fog_table(p, ATT)
    for r0 in (1.2, 2.0, 3.5, 6.0, 50.0):
        grid = np.arange(0.9, min(r0, 12.0) + 6.1, 0.01)
        direct = np.array([weather.soft_target_power(float(R), r0, p, ATT, n=2001) for R in grid])
        i = min(int(round(r0 / table.step)), len(table.r_peak) - 1)
        assert table.p_peak[i] == pytest.approx(direct.max(), rel=5e-3)
        assert abs(table.r_peak[i] - grid[int(np.argmax(direct))]) <= 0.02


def _open_scene(wall: bool):  # type: ignore[no-untyped-def]
    """Nothing but (optionally) a wall 30 m ahead, 40 m wide and 30 m high (no ground)."""
    geoms = (
        [GeomDef("box", (0.1, 20.0, 15.0), (WALL_X + 0.1, 0.0, 1.5), reflectivity=RHO_WALL)] if wall else []
    )
    return make_scene(geoms, ego_size=TINY_EGO)


def _lidar(**kw: object):  # type: ignore[no-untyped-def]
    base: dict[str, object] = dict(
        channels=16, columns=64, fov_deg=4.0, elevation=(-2.0, 2.0), height=1.5, rolling=False,
        intensity={"model": "physical", "atmosphere_attenuation": ATT, "scale": 1.0},
    )  # fmt: skip
    base.update(kw)
    return make_lidar(**base)  # type: ignore[arg-type]


def test_heavy_fog_gives_a_near_cluster_of_weather_points() -> None:
    """Beams into empty sky return only the fog: every one gives a point of class weather (instance 0,
    geom -1, surface airborne) at the table's peak range (~4.6 m), with the physical intensity P·R²;
    light fog's echo is weaker (its intensity lower) at nearly the same range."""
    compiled = _open_scene(wall=False)
    lidar = _lidar()
    data = mujoco.MjData(compiled.model)
    out = {}
    for sev in (1, 3):
        s = simulate_sweep(compiled, data, lidar, 0.1, np.random.default_rng(0), conditions=_fog(sev))
        table = weather.fog_table(CONDITIONS["fog"].params[sev - 1], ATT)
        assert len(s) == s.n_rays
        assert (
            (s.sim_class == SIM_INDEX["weather"]).all() and (s.instance == 0).all() and (s.geom == -1).all()
        )
        assert (s.surface == SURFACE_AIRBORNE).all()
        np.testing.assert_allclose(s.range_m, table.r_peak[-1], atol=1e-5)
        np.testing.assert_allclose(s.intensity, table.p_peak[-1] * table.r_peak[-1] ** 2, rtol=1e-4)
        np.testing.assert_allclose(np.linalg.norm(s.points, axis=1), table.r_peak[-1], atol=1e-4)
        out[sev] = float(s.intensity.mean())
    assert out[3] > 2.0 * out[1]


def test_extinction_law_on_far_returns() -> None:
    """A wall at 30 m under the physical drop (softness 1): with ``returns: last`` the wall is reported
    whenever it survives, so its share of the beams is its keep probability; in fog it is that of a wall
    whose power is times exp(−2α·d) (α 0.03 /m: 0.165). Measured to 4 sigma of the binomial, and far from
    the clear-air share."""
    compiled = _open_scene(wall=True)
    drop = {"model": "physical", "snr_threshold": 1e-4, "softness": 1.0}
    lidar = _lidar(channels=32, columns=96, drop=drop, returns="last")
    data = mujoco.MjData(compiled.model)
    clear_all = simulate_sweep(compiled, data, _lidar(channels=32, columns=96), 0.1, np.random.default_rng(1))
    wall = clear_all.sim_class == SIM_INDEX["building"]
    assert wall.sum() == clear_all.n_rays  # every beam meets the wall
    d, c = clear_all.range_m.astype(float), clear_all.cos_incidence.astype(float)
    intensity = Intensity(model="physical", atmosphere_attenuation=ATT, scale=1.0)
    alpha = CONDITIONS["fog"].params[1]["extinction_per_m"]
    p_clear = keep_probability(intensity, Drop(**drop), d, c, RHO_WALL).mean()
    p_fog = keep_probability(intensity, Drop(**drop), d, c, RHO_WALL * np.exp(-2 * alpha * d)).mean()
    n = clear_all.n_rays
    for conds, p_expect in ((ConditionSet(), p_clear), (_fog(2), p_fog)):
        s = simulate_sweep(compiled, data, lidar, 0.1, np.random.default_rng(2), conditions=conds)
        share = float((s.sim_class == SIM_INDEX["building"]).sum()) / n
        sigma = math.sqrt(p_expect * (1 - p_expect) / n)
        assert abs(share - p_expect) < 4 * sigma, (share, p_expect, sigma)
    assert p_clear - p_fog > 10 * math.sqrt(0.25 / n)


def test_a_surface_just_behind_the_fog_echo_keeps_its_range() -> None:
    """A bright wall 5 m ahead lies within echo_separation (1 m) of the fog's echo (~4.6 m): the two are
    one pulse, stronger than the fog alone, and the wall (the stronger part) stands for it at its own
    range (5 m minus the noise-free 0), labelled as the wall, not at the fog's nearer range."""
    wall_x = 5.0
    compiled = make_scene(
        [GeomDef("box", (0.1, 20.0, 15.0), (wall_x + 0.1, 0.0, 1.5), reflectivity=0.9)], ego_size=TINY_EGO
    )
    lidar = _lidar()
    data = mujoco.MjData(compiled.model)
    s = simulate_sweep(compiled, data, lidar, 0.1, np.random.default_rng(0), conditions=_fog(3))
    table = weather.fog_table(CONDITIONS["fog"].params[2], ATT)
    assert abs(table.r_peak[int(round(wall_x / table.step))] - wall_x) < 1.0  # the fog echo merges
    wall = s.surface == 0
    assert wall.all() and (s.sim_class != SIM_INDEX["weather"]).all()
    x = s.points[:, 0]
    np.testing.assert_allclose(x, wall_x, atol=2e-3)  # along rays of up to ±2°: x = r·cos, r ≥ 5
