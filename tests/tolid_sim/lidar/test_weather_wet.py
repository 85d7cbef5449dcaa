"""A wet road (Hahner et al. CVPR 2022, wet-ground model) in the sweep: the Fresnel reflectance, the road's
diffuse echo falling with the covered share, and mirror ghosts below the road at a box's mirror image."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from tolid_sim.classes import SIM_INDEX
from tolid_sim.conditions import ConditionRef, ConditionSet
from tolid_sim.conditions.registry import CONDITIONS
from tolid_sim.lidar import embree_available, simulate_sweep, weather
from tolid_sim.lidar.kernels import SURFACE_GHOST
from tolid_sim.lidar.testing import TINY_EGO, GeomDef, make_lidar, make_scene

BACKENDS = ["mujoco"] + (["embree"] if embree_available() else [])
BOX_FRONT_X, BOX_HEIGHT = 9.0, 1.5


def _wet(severity: int) -> ConditionSet:
    return ConditionSet((ConditionRef("wet_ground", severity),))


def test_fresnel_reflectance_air_to_water() -> None:
    """(R_s + R_p)/2 against Snell's law and the Fresnel amplitudes written out here: 0.0200 at normal
    incidence ((n − 1)/(n + 1))², 1 at grazing, and at 45° and 80° to 1e-12."""
    n1, n2 = weather.AIR_REFRACTIVE_INDEX, 1.33
    assert weather.fresnel_reflectance(1.0, n1, n2) == pytest.approx(((n2 - n1) / (n2 + n1)) ** 2, rel=1e-12)
    assert weather.fresnel_reflectance(0.0, n1, n2) == pytest.approx(1.0)
    for deg in (45.0, 80.0):
        ti = math.radians(deg)
        tt = math.asin(n1 / n2 * math.sin(ti))
        rs = (math.sin(ti - tt) / math.sin(ti + tt)) ** 2
        rp = (math.tan(ti - tt) / math.tan(ti + tt)) ** 2
        assert weather.fresnel_reflectance(math.cos(ti), n1, n2) == pytest.approx(0.5 * (rs + rp), abs=1e-12)


def _lidar(**kw: object):  # type: ignore[no-untyped-def]
    base: dict[str, object] = dict(
        channels=16, columns=41, fov_deg=20.0, elevation=(-20.0, -3.0), height=1.8, rolling=False,
        intensity={"model": "calibrated", "atmosphere_attenuation": 1e-4, "scale": 1.0},
    )  # fmt: skip
    base.update(kw)
    return make_lidar(**base)  # type: ignore[arg-type]


def _road(box: bool):  # type: ignore[no-untyped-def]
    geoms = [GeomDef("plane", (100.0, 100.0, 1.0), sim_class="road", reflectivity=0.3)]
    if box:  # a box standing on the road, its front face at x = 9 m
        geoms.append(GeomDef("box", (1.0, 3.0, BOX_HEIGHT / 2), (BOX_FRONT_X + 1.0, 0.0, BOX_HEIGHT / 2),
                             sim_class="car", instance=7, reflectivity=0.5))  # fmt: skip
    return make_scene(geoms, ego_size=TINY_EGO)


@pytest.mark.parametrize("backend", BACKENDS)
def test_road_echo_falls_with_the_covered_share(backend: str) -> None:
    """Calibrated intensity (100·w·ρ·|cos θ|): each road point reads the dry one times
    (1 − f) + f·(1 − R(θ))², R the Fresnel reflectance at its incidence, f = 1/6, 5/6, 1 (water 0.2 / 1.0
    / 1.2 mm on 1.2 mm texture), to 1e-5; an open road mirrors the beams into the sky: no ghost."""
    compiled = _road(box=False)
    lidar = _lidar()
    data = mujoco.MjData(compiled.model)
    dry = simulate_sweep(compiled, data, lidar, 0.1, np.random.default_rng(0), backend)
    assert len(dry) == dry.n_rays and (dry.sim_class == SIM_INDEX["road"]).all()
    c = dry.cos_incidence.astype(np.float64)
    R = np.array([weather.fresnel_reflectance(x, weather.AIR_REFRACTIVE_INDEX, 1.33) for x in c])
    means = []
    for sev, f in ((1, 0.2 / 1.2), (2, 1.0 / 1.2), (3, 1.0)):
        assert weather.wet_share(CONDITIONS["wet_ground"].params[sev - 1]) == pytest.approx(f)
        wet = simulate_sweep(
            compiled, data, lidar, 0.1, np.random.default_rng(0), backend, conditions=_wet(sev)
        )
        assert len(wet) == len(dry) and (wet.sim_class == SIM_INDEX["road"]).all()
        np.testing.assert_array_equal(wet.points, dry.points)
        expect = dry.intensity * ((1 - f) + f * (1 - R) ** 2)
        np.testing.assert_allclose(wet.intensity, expect, rtol=1e-5)
        means.append(float(wet.intensity.mean()))
    assert means[0] > means[1] > means[2]


@pytest.mark.parametrize("backend", BACKENDS)
def test_ghosts_lie_below_the_road_at_the_box_mirror_image(backend: str) -> None:
    """Dual returns on a fully wet road (f = 1) before a box: beams that hit the road and whose mirrored
    ray meets the box report, as their farther echo, a ghost of class noise (instance 0, geom -1,
    surface ghost) at range d1 + d2 along the original beam: below the road plane, its mirror image
    (x, y, −z) on the box's front face x = 9 m (1e-3 m) between its foot and top; the dry road has none."""
    compiled = _road(box=True)
    lidar = _lidar(returns="dual", columns=81, fov_deg=30.0)
    data = mujoco.MjData(compiled.model)
    dry = simulate_sweep(compiled, data, lidar, 0.1, np.random.default_rng(0), backend)
    assert not (dry.sim_class == SIM_INDEX["noise"]).any()
    wet = simulate_sweep(compiled, data, lidar, 0.1, np.random.default_rng(0), backend, conditions=_wet(3))
    ghost = wet.surface == SURFACE_GHOST
    assert ghost.sum() >= 50
    assert (wet.sim_class[ghost] == SIM_INDEX["noise"]).all()
    assert (wet.instance[ghost] == 0).all() and (wet.geom[ghost] == -1).all()
    assert (wet.return_index[ghost] == 1).all() and not wet.strongest[ghost].any()
    p = wet.points_world()[ghost]
    assert (p[:, 2] < 0).all()
    np.testing.assert_allclose(p[:, 0], BOX_FRONT_X, atol=1e-3)
    assert (-p[:, 2] <= BOX_HEIGHT + 1e-3).all() and (np.abs(p[:, 1]) <= 3.0 + 1e-3).all()
    # every other point is a road or box point of the dry sweep
    assert np.isin(wet.sim_class[~ghost], [SIM_INDEX["road"], SIM_INDEX["car"]]).all()
