"""simulate_sweep under conditions: the clean sweep byte for byte without any, dead channels that change
nothing but their own beams, motion blur that moves points by the vibration offsets, and bad inputs."""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np
import pytest

from tolid_sim.classes import SIM_INDEX
from tolid_sim.conditions import ConditionRef, ConditionSet
from tolid_sim.errors import UserError
from tolid_sim.lidar import embree_available, simulate_sweep
from tolid_sim.lidar.kernels import SURFACE_GHOST
from tolid_sim.lidar.testing import TINY_EGO, GeomDef, make_lidar, make_scene, room_scene, street_scene

_REALISTIC: dict[str, object] = dict(
    noise={"model": "snr", "range_std_m": 0.02},
    drop={"model": "physical", "snr_threshold": 2e-4, "softness": 0.5, "general_rate": 0.01},
    intensity={"model": "calibrated", "atmosphere_attenuation": 1e-4, "scale": 255.0},
    no_return_points="origin",
)


def _fields(sweep) -> dict[str, object]:  # type: ignore[no-untyped-def]
    return {f.name: getattr(sweep, f.name) for f in dataclasses.fields(sweep)}


def _same(a, b) -> None:  # type: ignore[no-untyped-def]
    fa, fb = _fields(a), _fields(b)
    for k, v in fa.items():
        if isinstance(v, np.ndarray):
            assert v.dtype == fb[k].dtype and v.tobytes() == fb[k].tobytes(), k
        else:
            assert v == fb[k], k


@pytest.mark.parametrize("returns", ["strongest", "dual"])
def test_no_conditions_is_the_clean_sweep_byte_for_byte(returns: str) -> None:
    """No argument, None, an empty ConditionSet and an empty dead-channel list (which takes the
    conditioned kernel with no condition active) give identical arrays, and draw the same numbers from
    ``rng``; a condition with its own generator leaves ``rng``'s draws unchanged too."""
    compiled = street_scene(n_agents=3)
    lidar = make_lidar(channels=16, columns=256, returns=returns, divergence={"subrays": 3}, **_REALISTIC)
    data = mujoco.MjData(compiled.model)
    rng = np.random.default_rng(5)
    base = simulate_sweep(compiled, data, lidar, 0.3, rng)
    after = rng.random()
    for kw in (
        {"conditions": None},
        {"conditions": ConditionSet()},
        {"conditions": ConditionSet(), "dead_channels": np.array([], np.int64), "condition_rng": None},
    ):
        rng = np.random.default_rng(5)
        _same(base, simulate_sweep(compiled, data, lidar, 0.3, rng, **kw))  # type: ignore[arg-type]
        assert rng.random() == after
    rng = np.random.default_rng(5)
    snow = ConditionSet((ConditionRef("snow", 2),))
    simulate_sweep(compiled, data, lidar, 0.3, rng, conditions=snow, condition_rng=np.random.default_rng(9))
    assert rng.random() == after


def test_dead_channels_return_nothing_and_leave_every_other_beam_alone() -> None:
    """Channels 0, 5 and 11 dead: their beams are origin points (range 0, intensity 0, as a beam into
    empty sky); every other beam's point is bit-identical to the clean sweep (noise and drop on)."""
    compiled = room_scene()
    lidar = make_lidar(channels=12, columns=180, **_REALISTIC)
    data = mujoco.MjData(compiled.model)
    clean = simulate_sweep(compiled, data, lidar, 0.1, np.random.default_rng(3))
    dead = np.array([0, 5, 11])
    s = simulate_sweep(compiled, data, lidar, 0.1, np.random.default_rng(3), dead_channels=dead)
    assert len(s) == len(clean) == s.n_rays  # one point per beam (origin points included)
    on_dead = np.isin(s.ring, dead)
    assert on_dead.sum() == 3 * 180
    assert (
        (s.range_m[on_dead] == 0).all()
        and (s.points[on_dead] == 0).all()
        and (s.intensity[on_dead] == 0).all()
    )
    live = ~np.isin(clean.ring, dead)
    assert (clean.range_m[~live] > 0).any()  # they did return in the clean sweep
    for f in ("points", "intensity", "ring", "column", "sim_class", "instance", "geom", "range_m", "surface"):
        a, b = getattr(clean, f)[live], getattr(s, f)[~on_dead]
        assert a.tobytes() == b.tobytes(), f
    assert s.n_no_return == clean.n_no_return + int((clean.range_m[~live] > 0).sum())


def test_dead_channels_have_no_fog_echo() -> None:
    """A dead laser fires no pulse, so fog does not return along it either."""
    compiled = room_scene()
    lidar = make_lidar(channels=8, columns=90, no_return_points="origin")
    data = mujoco.MjData(compiled.model)
    fog = ConditionSet((ConditionRef("fog", 3),))
    s = simulate_sweep(
        compiled, data, lidar, 0.1, np.random.default_rng(0), conditions=fog, dead_channels=[2]
    )
    on_dead = s.ring == 2
    assert on_dead.sum() == 90 and (s.range_m[on_dead] == 0).all()
    assert (s.range_m[~on_dead] > 0).all()


def test_motion_blur_moves_a_wall_by_the_column_offsets(monkeypatch: pytest.MonkeyPatch) -> None:
    """Columns cast from the nominal pose displaced by their (sensor-frame) offsets but reported with the
    nominal pose: a wall at x = 10 m reads x = 10 − δx of its column's offset (1e-4 m), so the points'
    x spread is the offsets' spread; the offsets come from ``condition_rng`` with the registry's params."""
    from tolid_sim.conditions import faults

    seen: list[dict[str, float]] = []

    def offsets(n_columns: int, params: dict[str, float], rng: np.random.Generator) -> np.ndarray:
        seen.append(params)
        return rng.normal(0.0, params["translation_std_m"], (n_columns, 3))

    monkeypatch.setattr(faults, "vibration_offsets", offsets, raising=False)
    wall = GeomDef("box", (0.1, 20.0, 15.0), (10.1, 0.0, 1.5))
    compiled = make_scene([wall], ego_size=TINY_EGO)
    lidar = make_lidar(channels=8, columns=60, fov_deg=30.0, elevation=(-5.0, 5.0), height=1.5)
    data = mujoco.MjData(compiled.model)
    blur = ConditionSet((ConditionRef("motion_blur", 3),))
    s = simulate_sweep(compiled, data, lidar, 0.1, np.random.default_rng(0), conditions=blur,
                       condition_rng=np.random.default_rng(7))  # fmt: skip
    assert seen == [{"translation_std_m": 0.10}]
    off = np.random.default_rng(7).normal(0.0, 0.10, (60, 3))
    assert len(s) == 8 * 60
    np.testing.assert_allclose(s.points[:, 0] + off[s.column, 0], 10.0, atol=1e-4)
    assert np.ptp(s.points[:, 0]) == pytest.approx(np.ptp(off[:, 0]), abs=1e-4)
    clean = simulate_sweep(compiled, data, lidar, 0.1, np.random.default_rng(0))
    np.testing.assert_allclose(clean.points[:, 0], 10.0, atol=1e-4)
    np.testing.assert_array_equal(s.T_world_from_lidar_columns, clean.T_world_from_lidar_columns)


def test_bad_condition_inputs_are_one_line_user_errors() -> None:
    compiled = room_scene()
    lidar = make_lidar(channels=8, columns=36)
    data = mujoco.MjData(compiled.model)
    with pytest.raises(UserError, match="dead_channels: channel 8 is outside 0..7"):
        simulate_sweep(compiled, data, lidar, 0.1, np.random.default_rng(0), dead_channels=[1, 8])
    with pytest.raises(UserError, match="condition_rng: condition snow draws random numbers"):
        simulate_sweep(compiled, data, lidar, 0.1, np.random.default_rng(0),
                       conditions=ConditionSet((ConditionRef("snow", 1),)))  # fmt: skip


@pytest.mark.parametrize("backend", ["mujoco"] + (["embree"] if embree_available() else []))
def test_all_conditions_together_do_not_depend_on_threads(backend: str) -> None:
    """Fog, snow, a wet road, motion blur and dead channels at once on a street with moving cars: the
    sweep cast and post-processed in 2 column chunks on 2 threads is byte-identical to 1 thread, and
    carries weather points, mirror ghosts and no point on a dead channel."""
    compiled = street_scene(n_agents=3)
    lidar = make_lidar(channels=16, columns=512, returns="dual", **_REALISTIC)
    data = mujoco.MjData(compiled.model)
    conds = ConditionSet(tuple(ConditionRef(n, 2) for n in ("fog", "snow", "wet_ground", "motion_blur")))
    runs = [
        simulate_sweep(compiled, data, lidar, 0.3, np.random.default_rng(1), backend, threads=t,
                       conditions=conds, condition_rng=np.random.default_rng(2), dead_channels=[3, 9])
        for t in (1, 2)
    ]  # fmt: skip
    _same(*runs)
    s = runs[0]
    assert (s.sim_class == SIM_INDEX["weather"]).sum() > 0.05 * s.n_rays
    assert (s.surface == SURFACE_GHOST).sum() > 0
    assert (s.range_m[np.isin(s.ring, [3, 9])] == 0).all()


def test_motion_blur_with_the_faults_stage_offsets() -> None:
    """With :func:`tolid_sim.conditions.faults.vibration_offsets` itself: the wall points' x is 10 m minus
    the x offset its column was cast from (1e-4 m), offsets drawn from ``condition_rng`` alone."""
    from tolid_sim.conditions import faults

    wall = GeomDef("box", (0.1, 20.0, 15.0), (10.1, 0.0, 1.5))
    compiled = make_scene([wall], ego_size=TINY_EGO)
    lidar = make_lidar(channels=8, columns=60, fov_deg=30.0, elevation=(-5.0, 5.0), height=1.5)
    blur = ConditionSet((ConditionRef("motion_blur", 2),))
    s = simulate_sweep(compiled, mujoco.MjData(compiled.model), lidar, 0.1, np.random.default_rng(0),
                       conditions=blur, condition_rng=np.random.default_rng(3))  # fmt: skip
    off = faults.vibration_offsets(60, blur.get("motion_blur") or {}, np.random.default_rng(3))
    assert len(s) == 8 * 60 and np.ptp(off[:, 0]) > 0.01
    np.testing.assert_allclose(s.points[:, 0], 10.0 - off[s.column, 0], atol=1e-4)
