"""Falling snow (Hahner et al. CVPR 2022) in the sweep: flake counts per beam against the Poisson
density, heavier snow occluding more, flake echoes near the sensor, and a wall's echo losing exactly the
share the flakes in front of it occlude."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from tolid_sim.classes import SIM_INDEX
from tolid_sim.conditions import ConditionRef, ConditionSet
from tolid_sim.conditions.registry import CONDITIONS
from tolid_sim.lidar import simulate_sweep, weather
from tolid_sim.lidar.kernels import SURFACE_AIRBORNE, SURFACE_OPAQUE
from tolid_sim.lidar.testing import TINY_EGO, GeomDef, make_lidar, make_scene

WALL_X = 40.0
THETA = weather.ROBO3D_BEAM_DIVERGENCE_RAD


def _snow(severity: int) -> ConditionSet:
    return ConditionSet((ConditionRef("snow", severity),))


@pytest.mark.parametrize("severity", [1, 2, 3])
def test_flake_count_per_beam_matches_the_number_density(severity: int) -> None:
    """Over 20000 beams, the mean number of flakes within the range R where n·π·(θ/2)²·R³/3 = 3 is 3
    to 4 sigma (sigma = sqrt(3 / 20000), Poisson), and its variance is the mean's to 5 %."""
    p = CONDITIONS["snow"].params[severity - 1]
    n, _ = weather.snow_number_density(p)
    R = (9.0 / (n * math.pi * (THETA / 2) ** 2)) ** (1 / 3)
    assert weather.expected_flakes(p, THETA, R) == pytest.approx(3.0)
    r, w, t = weather.draw_flakes(20000, p, THETA, np.random.default_rng(severity), k=16)
    assert (np.diff(r, axis=1) >= 0).all() and (w >= 0).all() and (np.diff(t, axis=1) <= 0).all()
    counts = (r < R).sum(axis=1)
    assert counts.max() < 16
    assert abs(counts.mean() - 3.0) < 4 * math.sqrt(3.0 / 20000)
    assert counts.var() == pytest.approx(3.0, rel=0.05)


def test_heavier_snow_occludes_more() -> None:
    """Robo3D's heavy snow has fewer but larger flakes (Gunn-Marshall), and more of the beam occluded
    per metre: the mean transmission to 10 m over 60000 sampled beams falls with severity (each step
    > 4 standard errors), and matches the mean field exp(−n·π·<D²>/4 · 10 m) to 0.002 (flakes near the
    sensor that would occlude more than the whole footprint count once, so sampling sits slightly above)."""
    trans = []
    for sev in (1, 2, 3):
        p = CONDITIONS["snow"].params[sev - 1]
        r, _, t = weather.draw_flakes(60000, p, THETA, np.random.default_rng(sev), k=16)
        k = (r < 10.0).sum(axis=1)
        assert k.max() < 16
        t10 = np.where(k > 0, t[np.arange(len(k)), np.maximum(k - 1, 0)], 1.0)
        trans.append((t10.mean(), t10.std() / math.sqrt(len(t10))))
        assert t10.mean() == pytest.approx(math.exp(-weather.snow_tail_extinction(p) * 10.0), abs=0.002)
    for (a, sa), (b, sb) in zip(trans[:-1], trans[1:], strict=True):
        assert a - b > 4 * math.hypot(sa, sb)


def _wall_scene():  # type: ignore[no-untyped-def]
    wall = GeomDef("box", (0.1, 40.0, 30.0), (WALL_X + 0.1, 0.0, 1.5), reflectivity=0.5)
    return make_scene([wall], ego_size=TINY_EGO)


def _lidar(**kw: object):  # type: ignore[no-untyped-def]
    base: dict[str, object] = dict(
        channels=16, columns=200, fov_deg=20.0, elevation=(-3.0, 3.0), height=1.5, rolling=False,
        intensity={"model": "calibrated", "atmosphere_attenuation": 1e-4, "scale": 1.0},
    )  # fmt: skip
    base.update(kw)
    return make_lidar(**base)  # type: ignore[arg-type]


@pytest.mark.parametrize("severity", [1, 3])
def test_wall_echo_keeps_the_share_the_flakes_pass(severity: int) -> None:
    """A wall 40 m ahead, calibrated intensity (100·w·ρ·|cos θ|): where the wall is still the strongest
    echo its intensity is the clean one times the transmission of the flakes in front of it (the same
    flakes, redrawn from the same generator; beyond the last sampled one, the mean transmission), to
    1e-5, unless a flake within the echo separation joins its pulse (then more); elsewhere a flake near
    the sensor outshone it: class weather, instance 0, geom -1, surface airborne, at a
    flake's range."""
    compiled = _wall_scene()
    lidar = _lidar()
    data = mujoco.MjData(compiled.model)
    clean = simulate_sweep(compiled, data, lidar, 0.1, np.random.default_rng(0))
    assert (clean.sim_class == SIM_INDEX["building"]).all() and len(clean) == clean.n_rays
    p = CONDITIONS["snow"].params[severity - 1]
    s = simulate_sweep(compiled, data, lidar, 0.1, np.random.default_rng(0), conditions=_snow(severity),
                       condition_rng=np.random.default_rng(11))  # fmt: skip
    r, _, t = weather.draw_flakes(clean.n_rays, p, THETA, np.random.default_rng(11))
    beam = s.column.astype(np.int64) * 16 + s.ring
    assert (
        np.diff(clean.column.astype(np.int64) * 16 + clean.ring) == 1
    ).all()  # one point per beam, in order
    d = clean.range_m.astype(np.float64)[beam]
    wall = s.sim_class == SIM_INDEX["building"]
    k = (r[beam] < d[:, None]).sum(axis=1)
    K = weather.FLAKES_PER_BEAM
    T = np.where(k > 0, t[beam, np.maximum(k - 1, 0)], 1.0).astype(np.float64)
    # a beam without a point is one a flake inside the receiver's blind zone (< 0.9 m) fills wholly
    lost = np.setdiff1d(np.arange(clean.n_rays), beam)
    assert len(lost) < 0.01 * clean.n_rays
    for b in lost:
        assert t[b, 0] == 0.0 and r[b, 0] < weather.SNOW_OVERLAP_START_M
    tail = np.where(k == K, np.exp(-weather.snow_tail_extinction(p) * (d - r[beam, K - 1])), 1.0)
    expect = clean.intensity.astype(np.float64)[beam]
    # a flake within the echo separation in front of the wall joins its pulse (adds its power): left out
    sep = lidar.echo_separation_m
    alone = wall & ~((r[beam] >= d[:, None] - sep) & (r[beam] < d[:, None])).any(axis=1)
    assert alone.sum() > 0.3 * len(s)
    np.testing.assert_allclose(s.intensity[alone], (expect * T * tail)[alone], rtol=1e-5)
    assert (s.intensity[wall & ~alone] > (expect * T * tail)[wall & ~alone] * (1 - 1e-5)).all()
    assert (s.surface[wall] == SURFACE_OPAQUE).all()
    assert wall.mean() > 0.3 and (T[wall] < 1).any()
    flake = ~wall
    assert flake.any()
    assert (s.sim_class[flake] == SIM_INDEX["weather"]).all() and (s.geom[flake] == -1).all()
    assert (s.instance[flake] == 0).all() and (s.surface[flake] == SURFACE_AIRBORNE).all()
    on_flake = np.abs(r[beam[flake]] - s.range_m[flake, None]).min(axis=1)
    assert on_flake.max() < 1e-5 and s.range_m[flake].max() < WALL_X
    assert (s.range_m[flake] >= weather.SNOW_OVERLAP_START_M).all()  # no echo before the overlap


@pytest.mark.parametrize("severity", [1, 3])
def test_snow_loses_far_echoes(severity: int) -> None:
    """Physical drop: the wall at 40 m survives clear air on practically every beam; in snow (strongest
    return) it loses beams to occlusion and to flake echoes that outshine it (near flakes: small ones
    in light snow, a few large ones in heavy): its share falls by more than 8 standard errors."""
    compiled = _wall_scene()
    drop = {"model": "physical", "snr_threshold": 3.0e-5, "softness": 0.3}
    lidar = _lidar(drop=drop, intensity={"model": "physical", "atmosphere_attenuation": 1e-4, "scale": 1.0})
    data = mujoco.MjData(compiled.model)
    n = 16 * 200
    clean = simulate_sweep(compiled, data, lidar, 0.1, np.random.default_rng(4))
    p_clean = (clean.sim_class == SIM_INDEX["building"]).sum() / n
    s = simulate_sweep(compiled, data, lidar, 0.1, np.random.default_rng(4), conditions=_snow(severity),
                       condition_rng=np.random.default_rng(5))  # fmt: skip
    p_snow = (s.sim_class == SIM_INDEX["building"]).sum() / n
    assert p_clean > 0.99
    assert p_clean - p_snow > 8 * math.sqrt(p_snow * (1 - p_snow) / n)
    assert ((s.sim_class == SIM_INDEX["building"]) | (s.sim_class == SIM_INDEX["weather"])).all()
