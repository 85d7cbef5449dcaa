"""Pins MuJoCo's camera intrinsics to the OpenCV pinhole model of tolid_sim.geometry.

fx != fy, an off-centre principal point and the pixel-centre convention (centres at integers) are
checked three ways: the rendered depth of tilted planes against the analytic depth at every pixel
centre, the centroid of a small sphere against project_points, and the exact column / row at which a
box edge placed at fractional pixel positions starts to cover pixels.
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from tolid_sim import camera, geometry
from tolid_sim.classes import SIM_INDEX
from tolid_sim.scene import core
from tolid_sim.spec import load_rig_dict

W, H = 96, 64
FX, FY, CX, CY = 90.0, 70.0, 40.3, 37.8  # fx != fy, principal point well off the centre (47.5, 31.5)


def _rig(cameras: list[dict]):
    return load_rig_dict(
        {
            "name": "pin",
            "lidar": {
                "name": "L",
                "mount": {"translation": [0, 0, 2]},
                "beams": {"elevation_deg": [0.0]},
                "azimuth": {"columns": 8},
            },
            "cameras": cameras,
            "render": {"shadows": False, "quality": "low"},
        }
    )


def _cam(name="C", size=(W, H), K=(FX, FY, CX, CY), yaw=0.0, pitch=0.0):
    fx, fy, cx, cy = K
    return {
        "name": name,
        "size": list(size),
        "intrinsics": {"fx": fx, "fy": fy, "cx": cx, "cy": cy},
        "mount": {"translation": [1.0, 0.2, 1.5], "rpy_deg": [0.0, pitch, yaw]},
    }


def _scene(add) -> core.Scene:
    spec = core.new_spec("pin")
    core.add_ego_body(spec, 4.0, 1.8, 1.5, 1.0)
    add(spec)
    return core.Scene(spec, core.StaticTrajectory(np.eye(4)))


def _add_plane_in_cam(spec, T_world_from_cam, normal_cv, dist, name="wall"):
    """A large thin box whose face n·X = dist (OpenCV camera frame, n pointing away from the camera)."""
    n = np.asarray(normal_cv, float) / np.linalg.norm(normal_cv)
    # Box frame: z axis = -n (pointing back at the camera), face at +z half-size.
    z = -n
    x = np.cross([0.0, 1.0, 0.0], z)
    x /= np.linalg.norm(x)
    R_cam_box = np.stack([x, np.cross(z, x), z], axis=1)
    half = 0.05
    centre_cam = n * (dist + half)
    T_cam_box = geometry.make_transform(R_cam_box, centre_cam)
    T = T_world_from_cam @ T_cam_box
    g = spec.worldbody.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_BOX, size=[60, 60, half])
    g.pos = list(T[:3, 3])
    g.quat = list(geometry.matrix_to_quat(T[:3, :3]))
    core.label_geom(g, "wall", 7)


def test_principal_pixel_formula_documented():
    rig = _rig([_cam()])
    assert camera.principal_pixel(rig.cameras[0]) == pytest.approx(((W - 1) / 2 - CX, (H - 1) / 2 - CY))


@pytest.mark.parametrize("normal", [(0.35, 0.0, 1.0), (0.0, -0.3, 1.0), (-0.2, 0.25, 1.0)])
def test_tilted_plane_depth_is_exact_at_pixel_centres(normal):
    # Two cameras of different sizes: the smaller one renders into part of the offscreen buffer.
    big = _cam("BIG", size=(160, 100), K=(150.0, 150.0, 79.5, 49.5))
    rig = _rig([_cam(), big])
    cam = rig.cameras[0]
    T_wc = cam.T_ego_from_cam()
    n = np.asarray(normal) / np.linalg.norm(normal)
    dist = 6.0 * n[2]  # plane through (0, 0, 6) in the camera frame
    compiled = camera.compile_for_rig(_scene(lambda s: _add_plane_in_cam(s, T_wc, n, dist)), rig)
    data = compiled.new_data(0.0)
    with camera.RigRenderer(compiled, rig) as rr:
        rr.render(data, "BIG", 0.0)
        frame = rr.render(data, "C", 0.0)
    rays = geometry.pixel_rays(cam.K(), cam.size)  # (H, W, 3), z = 1
    expected = dist / (rays @ n)  # n·(z ray) = dist
    assert expected.min() > 1.0
    assert frame.depth.shape == (H, W) and frame.depth.dtype == np.float32
    rel = np.abs(frame.depth - expected) / expected
    assert rel.max() < 1e-5, rel.max()
    assert np.all(frame.sim_class == SIM_INDEX["wall"]) and np.all(frame.instance == 7)
    np.testing.assert_allclose(frame.K, cam.K())
    np.testing.assert_allclose(frame.T_world_from_cam, T_wc, atol=1e-9)


def test_sphere_centroid_matches_project_points():
    rig = _rig([_cam()])
    cam = rig.cameras[0]
    T_wc = cam.T_ego_from_cam()
    targets_cam = np.array([[-1.3, 0.4, 5.0], [0.9, -0.7, 6.0], [0.05, 0.6, 4.0], [1.4, 1.0, 7.0]])
    targets = geometry.transform_points(T_wc, targets_cam)

    def add(spec):
        for i, p in enumerate(targets):
            g = spec.worldbody.add_geom(name=f"s{i}", type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.3, 0, 0])
            g.pos = list(p)
            core.label_geom(g, "pole", i + 1)

    compiled = camera.compile_for_rig(_scene(add), rig)
    data = compiled.new_data(0.0)
    with camera.RigRenderer(compiled, rig) as rr:
        frame = rr.render(data, "C", 0.0, rgb=False)
    proj = geometry.project_points(targets, cam.K(), cam.size, geometry.invert_transform(T_wc))
    assert proj.visible.all()
    v, u = np.mgrid[0:H, 0:W]
    for i in range(len(targets)):
        mask = frame.instance == i + 1
        assert mask.sum() > 20
        centroid = np.array([u[mask].mean(), v[mask].mean()])
        err = np.linalg.norm(centroid - proj.uv[i])
        assert err < 0.25, (centroid, proj.uv[i])
        # depth at the centre pixel: sphere front surface, about r in front of the centre
        pu, pv = proj.pixels()[i]
        assert frame.depth[pv, pu] == pytest.approx(targets_cam[i, 2] - 0.3, abs=0.03)


@pytest.mark.parametrize("frac", [0.2, 0.4, 0.6, 0.8])
def test_edge_coverage_follows_pixel_centre_convention(frac):
    """A half-plane whose edge projects to column u_e covers exactly the columns with centre < u_e."""
    rig = _rig([_cam()])
    cam = rig.cameras[0]
    T_wc = cam.T_ego_from_cam()
    z = 5.0
    u_edge, v_edge = 30 + frac, 20 + frac
    x_edge = (u_edge - CX) / FX * z
    y_edge = (v_edge - CY) / FY * (z + 1.0)  # box B lies 1 m behind box A

    def add(spec):
        # box A covers x < x_edge (columns left of the edge); box B covers y < y_edge, further away.
        # Paper-thin, so that their side faces (visible at the edge) add < 0.02 px.
        for name, centre, size in (
            ("A", [x_edge - 20, 0.0, z + 0.001], [20, 20, 0.001]),
            ("B", [0.0, y_edge - 20, z + 1.001], [20, 20, 0.001]),
        ):
            T = T_wc @ geometry.make_transform(np.eye(3), centre)
            g = spec.worldbody.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_BOX, size=size)
            g.pos = list(T[:3, 3])
            g.quat = list(geometry.matrix_to_quat(T[:3, :3]))
            core.label_geom(g, "wall" if name == "A" else "building", 1 if name == "A" else 2)

    compiled = camera.compile_for_rig(_scene(add), rig)
    data = compiled.new_data(0.0)
    with camera.RigRenderer(compiled, rig) as rr:
        frame = rr.render(data, "C", 0.0, rgb=False, depth=False)
    row = frame.instance[H - 1]  # bottom row: y > y_edge, so only A can be seen there (B is behind A)
    covered = np.nonzero(row == 1)[0]
    assert covered.max() == int(np.floor(u_edge)) and covered.min() == 0
    col = frame.instance[:, W - 1]  # right column: x > x_edge, only B
    covered = np.nonzero(col == 2)[0]
    assert covered.max() == int(np.floor(v_edge)) and covered.min() == 0


def test_camera_pose_follows_moving_ego_at_render_time():
    rig = _rig([_cam(yaw=30.0, pitch=5.0)])
    cam = rig.cameras[0]
    spec = core.new_spec("moving")
    core.add_ego_body(spec, 4.0, 1.8, 1.5, 1.0)
    g = spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[100, 100, 0.1])
    core.label_geom(g, "road")
    scene = core.Scene(spec, core.ConstantVelocityTrajectory((0.0, 0.0, 0.0), 0.4, 10.0))
    compiled = camera.compile_for_rig(scene, rig)
    data = compiled.new_data(0.0)
    with camera.RigRenderer(compiled, rig) as rr:
        for t in (0.0, 0.37, 1.25):
            frame = rr.render(data, "C", t, rgb=False, segmentation=False)
            assert frame.timestamp == t
            expected = compiled.T_world_from_ego(t) @ cam.T_ego_from_cam()
            np.testing.assert_allclose(frame.T_world_from_cam, expected, atol=1e-9)
            # ground depth at the bottom row matches the plane z = 0 seen from the posed camera
            rays = geometry.pixel_rays(cam.K(), cam.size)[H - 1]  # (W, 3)
            d_world = rays @ expected[:3, :3].T
            z_expected = -expected[2, 3] / d_world[:, 2]
            np.testing.assert_allclose(frame.depth[H - 1], z_expected, rtol=1e-5)


def test_naive_principal_pixel_formulas_are_measurably_wrong():
    """The half-pixel term matters: W/2 − cx (or the opposite sign) shifts the image by ≥ 0.5 px."""
    rig = _rig([_cam()])
    cam = rig.cameras[0]
    T_wc = cam.T_ego_from_cam()
    n = np.array([0.3, 0.25, 1.0]) / np.linalg.norm([0.3, 0.25, 1.0])
    dist = 6.0 * n[2]
    scene = _scene(lambda s: _add_plane_in_cam(s, T_wc, n, dist))
    expected = dist / (geometry.pixel_rays(cam.K(), cam.size) @ n)
    errors = {}
    for name, pp in {
        "pinned": ((W - 1) / 2 - CX, (H - 1) / 2 - CY),
        "W/2 - cx": (W / 2 - CX, H / 2 - CY),
        "cx - W/2": (CX - W / 2, CY - H / 2),
    }.items():
        compiled = camera.compile_for_rig(scene, rig)
        compiled.model.cam_intrinsic[0, 2:] = np.asarray(pp) * camera.PIXEL_PITCH_M  # lengths, not pixels
        with camera.RigRenderer(compiled, rig) as rr:
            depth = rr.render(compiled.new_data(), "C", 0.0, rgb=False, segmentation=False).depth
        errors[name] = float(np.max(np.abs(depth - expected) / expected))
    assert errors["pinned"] < 1e-5
    assert errors["W/2 - cx"] > 1e-3 and errors["cx - W/2"] > 1e-3, errors
