"""Projection consistency of rendered cameras against ray-cast points on a small hand-built street.

The points come from a minimal ray caster (``mj_multiRay`` from the rig's LiDAR mount), so this test
does not depend on the LiDAR package; the preset tests on the ``urban`` scene with the real LiDAR are
in ``test_camera_presets.py``.
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from tolid_sim import camera, geometry
from tolid_sim.classes import SIM_INDEX
from tolid_sim.consistency import consistency_stats, merge_stats
from tolid_sim.scene import core
from tolid_sim.spec import load_rig


def _street(moving: bool) -> core.Scene:
    spec = core.new_spec("street")
    g = spec.worldbody.add_geom(name="ground", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[80, 80, 0.1])
    core.label_geom(g, "road")
    rng = np.random.default_rng(3)
    for i in range(24):
        a, r = rng.uniform(0, 2 * np.pi), rng.uniform(9, 40)
        kind = ["building", "vegetation", "pole"][i % 3]
        gtype = [mujoco.mjtGeom.mjGEOM_BOX, mujoco.mjtGeom.mjGEOM_SPHERE, mujoco.mjtGeom.mjGEOM_CYLINDER][
            i % 3
        ]
        size = [[3, 2.5, 4], [1.5, 0, 0], [0.15, 3, 0]][i % 3]
        g = spec.worldbody.add_geom(name=f"o{i}", type=gtype, size=size)
        g.pos = [r * np.cos(a), r * np.sin(a), [4, 2.5, 3][i % 3]]
        core.label_geom(g, kind, 0)
    spec.worldbody.add_light(pos=[0, 0, 30], dir=[0.3, 0.2, -1])
    core.add_ego_body(spec, 4.0, 1.8, 1.5, 1.0)
    ego = (
        core.ConstantVelocityTrajectory((-5, 0, 0), 0.1, 10.0) if moving else core.StaticTrajectory(np.eye(4))
    )
    return core.Scene(spec, ego, name="street")


def cast_sweep(compiled: core.CompiledScene, data: mujoco.MjData, lidar, t: float):
    """All rays of ``lidar`` fired at time ``t`` (no rolling, no noise): (points in the LiDAR frame,
    sim class per point)."""
    compiled.set_time(data, t)
    el = lidar.beams.elevations()
    az = lidar.azimuth.angles()
    E, A = np.meshgrid(el, az, indexing="ij")
    dirs = np.stack([np.cos(E) * np.cos(A), np.cos(E) * np.sin(A), np.sin(E)], -1).reshape(-1, 3)
    T_wl = compiled.T_world_from_ego(t) @ lidar.T_ego_from_lidar()
    dirs_w = dirs @ T_wl[:3, :3].T
    n = len(dirs)
    geomid = np.zeros(n, np.int32)
    dist = np.zeros(n)
    mujoco.mj_multiRay(
        compiled.model, data, T_wl[:3, 3].copy(), dirs_w.reshape(-1).copy(), None, 1,
        compiled.ego_body_id, geomid, dist, None, n, lidar.range_m.max,
    )  # fmt: skip
    hit = (geomid >= 0) & (dist >= lidar.range_m.min) & (dist <= lidar.range_m.max)
    return dirs[hit] * dist[hit, None], compiled.geom_class[geomid[hit]]


def rig_consistency(compiled, rig, data, t_sweep: float, t_cams: dict[str, float]) -> dict[str, dict]:
    """Per camera consistency stats of one sweep against the rig's images rendered at ``t_cams``."""
    lidar = rig.lidar
    pts, cls = cast_sweep(compiled, data, lidar, t_sweep)
    T_world_from_lidar = compiled.T_world_from_ego(t_sweep) @ lidar.T_ego_from_lidar()
    out = {}
    with camera.RigRenderer(compiled, rig) as rr:
        for cam in rig.cameras:
            f = rr.render(data, cam.name, t_cams[cam.name], rgb=False)
            T_cam_from_lidar = geometry.invert_transform(f.T_world_from_cam) @ T_world_from_lidar
            out[cam.name] = consistency_stats(
                pts, cls, f.depth, f.sim_class, f.K, T_cam_from_lidar, keep_arrays=True
            )
    return out


@pytest.fixture(scope="module")
def rig():
    return camera.scale_rig(load_rig("nuscenes"), 0.25)


@pytest.mark.parametrize("moving", [False, True], ids=["static-ego", "moving-ego"])
def test_street_consistency(rig, moving):
    compiled = camera.compile_for_rig(_street(moving), rig)
    data = compiled.new_data()
    t = 1.0
    stats = rig_consistency(compiled, rig, data, t, {c.name: t for c in rig.cameras})
    total = merge_stats(list(stats.values()))
    for name, s in stats.items():
        assert s["visibility_violations"] == 0, name
        assert s["n_compared"] > 200, (name, s["n_compared"])
    assert total["median_abs_depth_error_m"] < 0.01
    assert total["p99_rel_depth_error"] < 0.01
    assert total["class_agreement"] >= 0.99
    # the cameras cover 360° in azimuth: most points (all but the steepest beams) are in some image
    assert total["n_visible"] >= 0.6 * total["n_points"] / len(stats)


def test_cameras_at_their_own_timestamps_with_moving_ego(rig):
    """Each camera at its own time: static geometry stays consistent through the ego poses."""
    compiled = camera.compile_for_rig(_street(True), rig)
    data = compiled.new_data()
    t_cams = {c.name: 1.0 + 0.013 * (i + 1) for i, c in enumerate(rig.cameras)}  # ego moves 13 cm per step
    stats = merge_stats(list(rig_consistency(compiled, rig, data, 1.0, t_cams).values()))
    assert stats["median_abs_depth_error_m"] < 0.01 and stats["class_agreement"] >= 0.99
    # ignoring the motion (the sweep-time pose for every camera) is caught
    lidar = rig.lidar
    pts, cls = cast_sweep(compiled, data, lidar, 1.0)
    with camera.RigRenderer(compiled, rig) as rr:
        f = rr.render(data, "CAM_FRONT", 1.2, rgb=False)  # 2 m further on
    T_wrong = geometry.invert_transform(
        compiled.T_world_from_ego(1.0) @ rig.camera("CAM_FRONT").T_ego_from_cam()
    )
    T_wrong = T_wrong @ compiled.T_world_from_ego(1.0) @ lidar.T_ego_from_lidar()
    off_ground = cls != SIM_INDEX["road"]  # a flat ground looks the same from 2 m further on
    wrong = consistency_stats(pts[off_ground], cls[off_ground], f.depth, f.sim_class, f.K, T_wrong)
    assert wrong["median_abs_depth_error_m"] > 0.1 and wrong["p99_rel_depth_error"] > 0.02


def test_ego_is_invisible_but_its_points_excluded(rig):
    compiled = camera.compile_for_rig(_street(False), rig)
    data = compiled.new_data()
    with camera.RigRenderer(compiled, rig) as rr:
        for cam in rig.cameras:
            f = rr.render(data, cam.name, 0.0, rgb=False)
            assert not np.any(f.sim_class == SIM_INDEX["ego"])
            # the lowest rows of the side cameras look at the ground right beside the car
            assert (f.sim_class[-1] == SIM_INDEX["road"]).mean() > 0.5
