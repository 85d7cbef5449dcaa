"""Both ray-casting backends behind transmissive geoms (glass panes) and from per-ray origins, checked
against analytic ray/box distances of axis-aligned boxes (static, and on moving agents)."""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np
import pytest

from tolid_sim.lidar import embree_available, make_backend
from tolid_sim.lidar.pattern import unit_directions
from tolid_sim.lidar.poses import poser_of
from tolid_sim.lidar.rays import SweepRays
from tolid_sim.lidar.testing import TINY_EGO
from tolid_sim.scene import core

TOL_M = 1e-4
NAMES = ["mujoco"] + (["embree"] if embree_available() else [])
MOUNT = (0.2, -0.1, 1.5)
SPEED = 6.0  # m/s along +x: the agent carrying pane and wall
POST_SPEED = 3.0  # m/s along +y: a small box nearer than the pane

# (name, centre, half sizes) in the world (static scene) or in the agent's frame (moving scene)
PANE = ("pane", (5.0, 0.0, 1.5), (0.01, 3.0, 1.5))
WALL = ("wall", (10.0, 0.0, 2.5), (0.1, 8.0, 2.5))
POST = ("post", (0.0, 0.0, 0.0), (0.3, 0.3, 0.3))
POST_START = (3.2, -2.0, 1.5)


def glass_scene(transmission: float, moving: bool) -> core.CompiledScene:
    """A glass pane (``transmission``) 4.8 m in front of the sensor and a wall behind it, both static or
    both on one agent driving away at SPEED; the moving scene also has a small opaque box (POST)
    crossing in front of the pane."""
    spec = core.new_spec("glass")
    agents = []
    parent = spec.worldbody
    if moving:
        parent = spec.worldbody.add_body(name="carrier", mocap=True)
        traj = core.ConstantVelocityTrajectory((0.0, 0.0, 0.0), 0.0, SPEED)
        agents.append(
            core.Agent(7, core.SIM_INDEX["building"], "carrier", (5.2, 16.0, 5.0), traj, (7.5, 0, 2.5))
        )
        post = spec.worldbody.add_body(name="post", mocap=True)
        g = post.add_geom(name="post", type=mujoco.mjtGeom.mjGEOM_BOX, size=list(POST[2]))
        core.label_geom(g, "car", 8, 0.5)
        traj = core.ConstantVelocityTrajectory(POST_START, np.pi / 2, POST_SPEED)
        agents.append(core.Agent(8, core.SIM_INDEX["car"], "post", (0.6, 0.6, 0.6), traj))
    for i, (name, centre, half) in enumerate((PANE, WALL)):
        g = parent.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_BOX, size=list(half), pos=list(centre))
        core.label_geom(g, "building", i + 1, 0.3, transmission=transmission if name == "pane" else 0.0)
    core.add_ego_body(spec, *TINY_EGO)
    scene = core.Scene(mjspec=spec, ego_trajectory=core.StaticTrajectory(np.eye(4)), agents=agents)
    return scene.compile()


def sweep_rays(
    compiled: core.CompiledScene, offsets: np.ndarray | None = None, C: int = 64, M: int = 16
) -> SweepRays:
    """C columns (azimuth -40..40 deg) of M rays (elevation -12..12 deg) from the sensor at MOUNT,
    one time slice per column over 0.9..1.0 s."""
    az = np.radians(np.linspace(-40.0, 40.0, C))
    el = np.radians(np.linspace(-12.0, 12.0, M))
    dirs = unit_directions(az[:, None], el[None, :]).astype(np.float32)
    T = np.eye(4)
    T[:3, 3] = MOUNT
    t_col = 0.9 + 0.1 * (np.arange(C) + 0.5) / C
    return SweepRays(
        T_world_from_sensor=np.broadcast_to(T, (C, 4, 4)).copy(),
        dirs_sensor=dirs,
        column_azimuth=az,
        ray_azimuth_offset=np.zeros(M),
        ray_elevation=el,
        column_slice=np.arange(C),
        slice_time=t_col,
        poser=poser_of(compiled),
        T_ego_from_sensor=T,
        max_range=200.0,
        key=("transmission-test", C, M, None if offsets is None else offsets.tobytes()),
        origin_offset_sensor=offsets,
    )


def box_hits(
    o: np.ndarray, d: np.ndarray, centre: np.ndarray, half: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(t (n,) entry distance or inf, axis (n,) of the face entered) of rays o + t d (origins outside)
    and axis-aligned boxes, both (n, 3) or broadcastable."""
    with np.errstate(divide="ignore", invalid="ignore"):
        t1, t2 = (centre - half - o) / d, (centre + half - o) / d
    near, far = np.minimum(t1, t2), np.maximum(t1, t2)
    t_in, t_out = near.max(axis=-1), far.min(axis=-1)
    hit = (t_out >= t_in) & (t_in >= 0)
    return np.where(hit, t_in, np.inf), near.argmax(axis=-1)


def analytic(compiled: core.CompiledScene, rays: SweepRays, moving: bool, transmissive: bool):  # type: ignore[no-untyped-def]
    """(first, behind) as (dist (C, M), geom (C, M), face axis (C, M)) by hand."""
    C, M = rays.n_columns, rays.rays_per_column
    o = np.broadcast_to(np.asarray(MOUNT), (C, M, 3)) if rays.origins_world is None else rays.origins_world
    d = rays.dirs_sensor.astype(np.float64)  # the sensor is not rotated
    shift = np.zeros((C, 1, 3))
    if moving:
        shift[:, 0, 0] = SPEED * rays.slice_time
    boxes = [(PANE, shift, transmissive), (WALL, shift, False)]
    if moving:
        post = np.zeros((C, 1, 3))
        post[:, 0] = POST_START
        post[:, 0, 1] += POST_SPEED * rays.slice_time
        boxes.append((POST, post, False))
    out = []
    for opaque_only in (False, True):
        best = np.full((C, M), np.inf), np.full((C, M), -1), np.zeros((C, M), int)
        for (name, centre, half), at, trans in boxes:
            if opaque_only and trans:
                continue
            t, axis = box_hits(o, d, np.asarray(centre) + at, np.asarray(half))
            nearer = t < best[0]
            gid = mujoco.mj_name2id(compiled.model, mujoco.mjtObj.mjOBJ_GEOM, name)
            best[0][nearer], best[1][nearer], best[2][nearer] = t[nearer], gid, axis[nearer]
        out.append(best)
    return out


def check(hits_d, hits_g, hits_n, want) -> None:  # type: ignore[no-untyped-def]
    dist, geom, axis = want
    np.testing.assert_array_equal(hits_g, geom)
    hit = geom >= 0
    assert np.all(np.isinf(hits_d[~hit]))
    np.testing.assert_allclose(hits_d[hit], dist[hit], atol=TOL_M, rtol=0)
    n = np.asarray(hits_n, dtype=np.float64)[hit]
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    np.testing.assert_allclose(np.abs(n[np.arange(len(n)), axis[hit]]), 1.0, atol=1e-5)


@pytest.mark.parametrize("moving", [False, True])
@pytest.mark.parametrize("name", NAMES)
def test_pane_in_front_of_a_wall(name: str, moving: bool) -> None:
    scene = glass_scene(0.9, moving)
    rays = sweep_rays(scene)
    hits = make_backend(name, scene, threads=1).cast_sweep(rays)
    first, behind = analytic(scene, rays, moving, transmissive=True)
    pane = mujoco.mj_name2id(scene.model, mujoco.mjtObj.mjOBJ_GEOM, "pane")
    wall = mujoco.mj_name2id(scene.model, mujoco.mjtObj.mjOBJ_GEOM, "wall")
    through = first[1] == pane
    # The scene does what it says: many rays through the pane onto the wall (the lowest ones pass under it).
    assert (behind[1][through] == wall).sum() > 150 and np.all(np.isin(behind[1][through], [wall, -1]))
    assert ((first[1] == wall) & (behind[1] == wall)).sum() > 50 and (first[1] < 0).sum() > 10
    check(hits.dist, hits.geom, hits.normal, first)
    check(hits.dist_behind, hits.geom_behind, hits.normal_behind, behind)
    assert np.all(np.isinf(hits.ego_dist))
    if moving:
        assert (first[1] == mujoco.mj_name2id(scene.model, mujoco.mjtObj.mjOBJ_GEOM, "post")).sum() > 5


@pytest.mark.parametrize("moving", [False, True])
def test_opaque_scenes_have_no_behind_and_cast_once(moving: bool, monkeypatch: pytest.MonkeyPatch) -> None:
    """Without transmissive geoms the behind fields are None, the first hits are those of the glass
    scene, and each backend casts exactly as often as before (half the casts of the glass scene)."""
    from tolid_sim.lidar import embree_backend, mujoco_backend

    calls = {"embree": 0, "mujoco": 0}
    trace, multi = embree_backend.EmbreeMesh.trace, mujoco.mj_multiRay

    def count_trace(self, *a, **kw):  # type: ignore[no-untyped-def]
        calls["embree"] += 1
        return trace(self, *a, **kw)

    def count_multi(*a, **kw):  # type: ignore[no-untyped-def]
        calls["mujoco"] += 1
        return multi(*a, **kw)

    monkeypatch.setattr(embree_backend.EmbreeMesh, "trace", count_trace)
    monkeypatch.setattr(mujoco_backend.mujoco, "mj_multiRay", count_multi)
    glass, opaque = glass_scene(0.9, moving), glass_scene(0.0, moving)
    for name in NAMES:
        results, counts = [], []
        for scene in (opaque, glass):
            b = make_backend(name, scene, threads=1)
            rays = sweep_rays(scene)
            b.ego_distances(rays)
            calls[name] = 0
            results.append(b.cast_sweep(rays))
            counts.append(calls[name])
        plain, through = results
        assert plain.dist_behind is None and plain.geom_behind is None and plain.normal_behind is None
        np.testing.assert_array_equal(plain.geom, through.geom)
        np.testing.assert_allclose(plain.dist, through.dist, atol=1e-6)
        # MuJoCo: one mj_multiRay per column, two with glass; Embree: one trace of the static scene
        # (and one of the movers), plus one of each scene holding glass (the movers' when moving).
        assert counts == ([64, 128] if name == "mujoco" else [1 + moving, 2 + moving]), (name, counts)


@pytest.mark.parametrize("moving", [False, True])
def test_rays_from_offset_origins(moving: bool) -> None:
    """Every ray from its own origin (up to 0.5 m from the sensor's): distances by hand, in front of
    and behind the pane, moving boxes included (their culling spheres grow by the offsets)."""
    scene = glass_scene(0.9, moving)
    rng = np.random.default_rng(4)
    offsets = rng.uniform(-0.3, 0.3, (64, 16, 3)).astype(np.float32)
    rays = sweep_rays(scene, offsets)
    assert 0.3 < rays.origin_reach <= 0.3 * np.sqrt(3)
    first, behind = analytic(scene, rays, moving, transmissive=True)
    plain = analytic(scene, sweep_rays(scene), moving, transmissive=True)[0]
    assert (first[1] != plain[1]).sum() > 5  # the offsets change which geom some rays meet
    for name in NAMES:
        hits = make_backend(name, scene, threads=1).cast_sweep(rays)
        check(hits.dist, hits.geom, hits.normal, first)
        check(hits.dist_behind, hits.geom_behind, hits.normal_behind, behind)


def test_offset_origins_on_a_rotated_sensor() -> None:
    """Offsets are in the column's sensor frame: a sensor yawed by 90 deg turns them."""
    scene = glass_scene(0.0, False)
    C, M = 8, 4
    base = sweep_rays(scene, C=C, M=M)
    R = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # yaw +90 deg
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, MOUNT
    offsets = np.zeros((C, M, 3), np.float32)
    offsets[..., 1] = -0.25  # sensor -y is world +x after the turn: 0.25 m nearer the wall
    rays = dataclasses.replace(
        base,
        T_world_from_sensor=np.broadcast_to(T, (C, 4, 4)).copy(),
        dirs_sensor=(base.dirs_sensor.astype(np.float64) @ R).astype(np.float32),  # world: base's
        column_azimuth=base.column_azimuth - np.pi / 2,
        T_ego_from_sensor=T,
        key=("rotated", C, M),
        origin_offset_sensor=offsets,
    )
    np.testing.assert_allclose(rays.origins_world[..., 0], MOUNT[0] + 0.25, atol=1e-7)
    d = base.dirs_sensor.astype(np.float64)  # the world directions
    pane = mujoco.mj_name2id(scene.model, mujoco.mjtObj.mjOBJ_GEOM, "pane")
    on_pane = box_hits(rays.origins_world, d, np.asarray(PANE[1]), np.asarray(PANE[2]))[0]
    assert np.isfinite(on_pane).sum() > 16
    want = (PANE[1][0] - PANE[2][0] - (MOUNT[0] + 0.25)) / d[..., 0]
    for name in NAMES:
        hits = make_backend(name, scene, threads=1).cast_sweep(rays)
        front = hits.geom == pane
        np.testing.assert_array_equal(front, np.isfinite(on_pane))
        np.testing.assert_allclose(hits.dist[front], want[front], atol=TOL_M, rtol=0)


def test_ego_distances_from_offset_origins() -> None:
    """Rays from offset origins above a car-sized ego: ego distances by hand from its two boxes."""
    spec = core.new_spec("ego")
    dims = (4.0, 1.8, 1.5, 1.0)
    core.add_ego_body(spec, *dims)
    scene = core.Scene(mjspec=spec, ego_trajectory=core.StaticTrajectory(np.eye(4))).compile()
    C, M = 16, 8
    az = np.linspace(-np.pi, np.pi, C, endpoint=False)
    el = np.radians(np.linspace(-60.0, -20.0, M))
    dirs = unit_directions(az[:, None], el[None, :]).astype(np.float32)
    T = np.eye(4)
    T[:3, 3] = (1.0, 0.0, 1.8)
    offsets = np.random.default_rng(2).uniform(-0.2, 0.2, (C, M, 3)).astype(np.float32)
    rays = SweepRays(
        np.broadcast_to(T, (C, 4, 4)).copy(), dirs, az, np.zeros(M), el, np.arange(C), np.zeros(C),
        poser_of(scene), T, 200.0, ("ego-offsets",), origin_offset_sensor=offsets,
    )  # fmt: skip
    o = offsets.astype(np.float64) + T[:3, 3]
    want = np.full((C, M), np.inf)
    for half, centre in core.ego_boxes(*dims):
        want = np.minimum(want, box_hits(o, dirs.astype(np.float64), np.asarray(centre), np.asarray(half))[0])
    assert np.isfinite(want).sum() > 40
    for name in NAMES:
        got = make_backend(name, scene, threads=1).ego_distances(rays)
        np.testing.assert_array_equal(np.isfinite(got), np.isfinite(want))
        np.testing.assert_allclose(got[np.isfinite(want)], want[np.isfinite(want)], atol=TOL_M, rtol=0)
