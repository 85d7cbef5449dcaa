"""Projection consistency of every preset rig on the ``urban`` scene, with the real LiDAR.

For each preset: one sweep (noise, drop, divergence and rolling sweep off) and every camera rendered at
the sweep's time; each point projected with ``project_points`` and the rig calibration and compared
with the rendered depth and class at its pixel (``tolid_sim.consistency``). Once with a static ego,
once with the ego driving its trajectory. Full resolution for the static ego; half resolution (same
field of view) for the moving ego, to keep the suite fast.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from tolid_sim import camera, geometry
from tolid_sim.consistency import consistency_stats, merge_stats
from tolid_sim.presets import preset_names
from tolid_sim.scene import core
from tolid_sim.spec import RigSpec, load_rig

lidar_mod = pytest.importorskip("tolid_sim.lidar")
builder = pytest.importorskip("tolid_sim.scene.builder")

T_SWEEP = 2.0
PRESETS = [n for n in preset_names("sensors") if load_rig(n).cameras]


def ideal_lidar(rig: RigSpec) -> RigSpec:
    """The rig with its main LiDAR free of noise, drop, divergence and rolling sweep."""
    lid = rig.lidar
    lid = lid.model_copy(
        update={
            "noise": lid.noise.model_copy(update={"range_std_m": 0.0}),
            "drop": lid.drop.model_copy(update={"model": "none", "general_rate": 0.0}),
            "divergence": None,
            "rolling": False,
        }
    )
    return rig.model_copy(update={"lidars": [lid, *rig.lidars[1:]]})


@pytest.fixture(scope="module")
def urban():
    return builder.build_scene("urban", 0)


def _static(scene: core.Scene) -> core.Scene:
    T = np.asarray(scene.ego_trajectory.pose(T_SWEEP)).reshape(4, 4)
    return dataclasses.replace(scene, ego_trajectory=core.StaticTrajectory(T))


def preset_consistency(scene: core.Scene, rig: RigSpec) -> tuple[dict, dict]:
    """(pooled stats, per-camera stats) of one ideal sweep against all cameras at the sweep time."""
    compiled = camera.compile_for_rig(scene, rig)
    data = compiled.new_data(0.0)
    sweep = lidar_mod.simulate_sweep(compiled, data, rig.lidar, T_SWEEP, np.random.default_rng(0))
    assert len(sweep) > 1000
    T_world_from_lidar = sweep.T_world_from_lidar_end
    np.testing.assert_allclose(
        T_world_from_lidar, compiled.T_world_from_ego(T_SWEEP) @ rig.lidar.T_ego_from_lidar(), atol=1e-9
    )
    per = {}
    with camera.RigRenderer(compiled, rig) as rr:
        for cam in rig.cameras:
            f = rr.render(data, cam.name, T_SWEEP, rgb=False)
            # the rig calibration (not the renderer's pose) maps LiDAR points into the camera
            T_cam_from_lidar = geometry.invert_transform(cam.T_ego_from_cam()) @ rig.lidar.T_ego_from_lidar()
            np.testing.assert_allclose(
                geometry.invert_transform(f.T_world_from_cam) @ T_world_from_lidar,
                T_cam_from_lidar,
                atol=1e-6,
            )
            per[cam.name] = consistency_stats(
                sweep.points,
                sweep.sim_class,
                f.depth,
                f.sim_class,
                cam.K(),
                T_cam_from_lidar,
                keep_arrays=True,
            )
    return merge_stats(list(per.values())), per


def _check(total: dict, per: dict) -> None:
    for name, s in per.items():
        assert s["visibility_violations"] == 0, name
    assert total["n_compared"] > 500
    assert total["median_abs_depth_error_m"] < 0.01, total
    assert total["p99_rel_depth_error"] < 0.01, total
    assert total["class_agreement"] >= 0.99, total


@pytest.mark.parametrize("preset", PRESETS)
def test_preset_consistency_static_ego_full_resolution(urban, preset):
    rig = ideal_lidar(load_rig(preset))
    total, per = preset_consistency(_static(urban), rig)
    _check(total, per)


@pytest.mark.parametrize("preset", PRESETS)
def test_preset_consistency_moving_ego(urban, preset):
    rig = camera.scale_rig(ideal_lidar(load_rig(preset)), 0.5)
    speed = np.linalg.norm(urban.ego_trajectory.velocity(T_SWEEP))
    assert speed > 1.0, "the urban ego should be driving"
    total, per = preset_consistency(urban, rig)
    _check(total, per)
