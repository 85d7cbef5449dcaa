"""Mirrored rays of both backends (``cast_sweep(rays, mirror)``): a beam on a mirror (wet) ground is
reflected and meets what stands on it; its total path d1 + d2 equals the distance along the unreflected
beam to the mirror image of that object (the image of a box on the plane z = 0 is the box flipped to
z < 0), checked by hand on static and moving boxes, behind glass and against the ego body."""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np
import pytest

from tolid_sim.lidar import LidarError, embree_available, make_backend
from tolid_sim.lidar.pattern import unit_directions
from tolid_sim.lidar.poses import poser_of
from tolid_sim.lidar.rays import SweepRays
from tolid_sim.lidar.testing import TINY_EGO
from tolid_sim.scene import core

TOL_M = 1e-4
NAMES = ["mujoco"] + (["embree"] if embree_available() else [])
MOUNT = (0.0, 0.0, 1.5)
BOX_SPEED = 3.0  # m/s along +x (away from the sensor) when the box rides on an agent
# (name, centre, half sizes); the box and pane stand on the ground (top face at z = 0)
GROUND = ("ground", (0.0, 0.0, -0.5), (150.0, 150.0, 0.5))
BOX = ("box", (12.0, 0.0, 1.5), (0.5, 4.0, 1.5))
PANE = ("pane", (6.0, 0.0, 0.3), (0.01, 6.0, 0.3))  # low glass: reflected beams cross it


def ground_scene(moving: bool, ego: tuple[float, float, float, float] = TINY_EGO, wall: bool = False):  # type: ignore[no-untyped-def]
    """The mirror ground, a glass pane (transmission 0.9) and a box standing on the ground, static or
    on an agent starting at BOX's centre and driving along +x at BOX_SPEED; with ``wall`` also a
    5 m wall behind the ego (x < -8)."""
    spec = core.new_spec("wet")
    agents = []
    for name, centre, half in (GROUND, PANE) + (
        (("wall", (-8.5, 0.0, 2.5), (0.5, 20.0, 2.5)),) if wall else ()
    ):
        g = spec.worldbody.add_geom(
            name=name, type=mujoco.mjtGeom.mjGEOM_BOX, size=list(half), pos=list(centre)
        )
        core.label_geom(
            g, "road" if name == "ground" else "building", 1, 0.3, transmission=0.9 * (name == "pane")
        )
    name, centre, half = BOX
    if moving:
        body = spec.worldbody.add_body(name="carrier", mocap=True)
        g = body.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_BOX, size=list(half))
        traj = core.ConstantVelocityTrajectory(centre, 0.0, BOX_SPEED)
        agents.append(core.Agent(7, core.SIM_INDEX["car"], "carrier", tuple(2 * h for h in half), traj))
    else:
        g = spec.worldbody.add_geom(
            name=name, type=mujoco.mjtGeom.mjGEOM_BOX, size=list(half), pos=list(centre)
        )
    core.label_geom(g, "car", 7, 0.5)
    core.add_ego_body(spec, *ego)
    scene = core.Scene(mjspec=spec, ego_trajectory=core.StaticTrajectory(np.eye(4)), agents=agents)
    return scene.compile()


def gid(compiled: core.CompiledScene, name: str) -> int:
    return mujoco.mj_name2id(compiled.model, mujoco.mjtObj.mjOBJ_GEOM, name)


def mirror_of(compiled: core.CompiledScene) -> np.ndarray:
    """The road geoms (the ground) as mirrors."""
    return compiled.geom_class == core.SIM_INDEX["road"]


def sweep_rays(compiled: core.CompiledScene, C: int = 48, M: int = 24) -> SweepRays:
    """C columns (azimuth -40..40 deg) of M rays (elevation -24..4 deg) from MOUNT, one time slice
    per column over 0.9..1.0 s."""
    az = np.radians(np.linspace(-40.0, 40.0, C))
    el = np.radians(np.linspace(-24.0, 4.0, M))
    dirs = unit_directions(az[:, None], el[None, :]).astype(np.float32)
    T = np.eye(4)
    T[:3, 3] = MOUNT
    return SweepRays(
        np.broadcast_to(T, (C, 4, 4)).copy(), dirs, az, np.zeros(M), el, np.arange(C),
        0.9 + 0.1 * (np.arange(C) + 0.5) / C, poser_of(compiled), T, 120.0, ("mirror-test", C, M),
    )  # fmt: skip


def box_hits(
    o: np.ndarray, d: np.ndarray, centre: np.ndarray, half: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(t entry distance or inf, axis of the face entered) of rays o + t d and axis-aligned boxes."""
    with np.errstate(divide="ignore", invalid="ignore"):
        t1, t2 = (centre - half - o) / d, (centre + half - o) / d
    near, far = np.minimum(t1, t2), np.maximum(t1, t2)
    t_in, t_out = near.max(axis=-1), far.min(axis=-1)
    return np.where((t_out >= t_in) & (t_in >= 0), t_in, np.inf), near.argmax(axis=-1)


def image(centre: np.ndarray) -> np.ndarray:
    """Centre of the mirror image (in the plane z = 0) of a box centred at ``centre``."""
    return centre * np.array([1.0, 1.0, -1.0])


def expected(compiled: core.CompiledScene, rays: SweepRays, moving: bool):  # type: ignore[no-untyped-def]
    """(ghost (C, M): total path to the box's mirror image, inf where the first hit is not the ground
    or the reflected beam misses the box; axis (C, M) of the face met; on_ground (C, M))."""
    C, M = rays.n_columns, rays.rays_per_column
    o = np.broadcast_to(np.asarray(MOUNT), (C, M, 3))
    d = rays.dirs_world.astype(np.float64)
    at = np.zeros((C, 1, 3)) + np.asarray(BOX[1])
    if moving:
        at[:, 0, 0] += BOX_SPEED * rays.slice_time
    half = np.asarray(BOX[2])
    t_box = box_hits(o, d, at, half)[0]
    t_pane = box_hits(o, d, np.asarray(PANE[1]), np.asarray(PANE[2]))[0]
    t_ground = np.where(d[..., 2] < 0, -MOUNT[2] / d[..., 2], np.inf)
    on_ground = (t_ground < t_box) & (t_ground < t_pane) & (t_ground <= rays.max_range)
    t_img, axis = box_hits(o, d, image(at), half)
    ghost = np.where(on_ground & (t_img <= rays.max_range), t_img, np.inf)
    return ghost, axis, on_ground


@pytest.mark.parametrize("moving", [False, True])
@pytest.mark.parametrize("name", NAMES)
def test_ghost_path_is_the_mirror_image_distance(name: str, moving: bool) -> None:
    scene = ground_scene(moving)
    rays = sweep_rays(scene)
    hits = make_backend(name, scene, threads=1).cast_sweep(rays, mirror_of(scene))
    ghost, axis, on_ground = expected(scene, rays, moving)
    box, ground = gid(scene, "box"), gid(scene, "ground")
    ok = np.isfinite(ghost)
    # The scene does what it says: many ghosts, rays on the ground whose reflection misses the box,
    # rays on the box or the pane first, and reflected rays that cross the pane to reach the box.
    assert ok.sum() > 80 and (on_ground & ~ok).sum() > 300 and (~on_ground).sum() > 300
    assert (hits.geom == gid(scene, "pane")).sum() > 100
    d = rays.dirs_world.astype(np.float64)
    x_ground = MOUNT[0] - MOUNT[2] * d[..., 0] / d[..., 2]  # where each beam would meet the ground
    x_pane = PANE[1][0] - PANE[2][0]
    z_at_pane = (x_pane - x_ground) * -d[..., 2] / d[..., 0]  # the reflected beam's height there
    assert (ok & (x_ground < x_pane) & (z_at_pane < 2 * PANE[2][2])).sum() > 10
    np.testing.assert_array_equal(hits.geom == ground, on_ground)
    np.testing.assert_array_equal(hits.geom_mirror, np.where(ok, box, -1))
    np.testing.assert_allclose(hits.dist_mirror[ok], ghost[ok], atol=TOL_M, rtol=0)
    assert np.all(np.isinf(hits.dist_mirror[~ok])) and hits.dist_mirror.dtype == np.float32
    # Unit normal of the face met (the image's face is the box's own: both vertical), facing the
    # reflected beam d' = (dx, dy, -dz), and |cos| of its incidence.
    n = hits.normal_mirror[ok].astype(np.float64)
    np.testing.assert_allclose(np.abs(n[np.arange(len(n)), axis[ok]]), 1.0, atol=1e-5)
    d_ref = rays.dirs_world[ok].astype(np.float64) * np.array([1.0, 1.0, -1.0])
    np.testing.assert_array_less(np.einsum("ij,ij->i", n, d_ref), 0.0)
    np.testing.assert_allclose(hits.cos_mirror[ok], np.abs(d_ref[np.arange(len(n)), axis[ok]]), atol=1e-5)
    assert not hits.normal_mirror[~ok].any() and not hits.cos_mirror[~ok].any()
    assert hits.geom_mirror.dtype == np.int32 and hits.normal_mirror.shape == rays.dirs_sensor.shape


@pytest.mark.parametrize("name", NAMES)
def test_one_beam_by_hand(name: str) -> None:
    """The beam straight ahead at -15 deg meets the ground 5.598 m ahead and, reflected at +15 deg,
    the box's front face (x = 11.5) 1.58 m up: 11.5 m / cos 15 deg = 11.9055 m of total path."""
    scene = ground_scene(False)
    base = sweep_rays(scene, C=1, M=1)
    el = np.radians(-15.0)
    rays = dataclasses.replace(
        base, dirs_sensor=np.array([[[np.cos(el), 0.0, np.sin(el)]]], np.float32),
        column_azimuth=np.zeros(1), ray_elevation=np.array([el]), key=("one beam",),
    )  # fmt: skip
    want = 11.5 / np.cos(np.float32(el))
    hits = make_backend(name, scene, threads=1).cast_sweep(rays, mirror_of(scene))
    assert hits.geom[0, 0] == gid(scene, "ground") and hits.geom_mirror[0, 0] == gid(scene, "box")
    assert abs(hits.dist[0, 0] - 1.5 / np.sin(-el)) < TOL_M
    assert abs(hits.dist_mirror[0, 0] - want) < TOL_M
    np.testing.assert_allclose(hits.normal_mirror[0, 0], (-1.0, 0.0, 0.0), atol=1e-6)
    assert abs(hits.cos_mirror[0, 0] - np.cos(el)) < 1e-6


@pytest.mark.parametrize("name", NAMES)
def test_the_ego_blocks_reflected_beams(name: str) -> None:
    """Beams from points in front of a car-sized ego (origin offsets), aimed back and down at the
    ground: reflected, those in line with the car meet its front (the lower body reaches 0.8 m) and
    give nothing; those 3 m to its side reach the wall behind it at its mirror-image distance."""
    scene = ground_scene(False, ego=(4.0, 1.8, 1.5, 1.0), wall=True)
    C, M = 2, 5
    T = np.eye(4)
    T[:3, 3] = (0.0, 0.0, 1.8)
    dirs = np.zeros((C, M, 3), np.float32)
    dirs[...] = np.array([-1.0, 0.0, -0.25]) / np.sqrt(1.0625)
    offsets = np.zeros((C, M, 3), np.float32)
    offsets[..., 0], offsets[..., 2] = 5.0, 0.3 - 1.8  # 0.3 m above the ground, 5 m ahead: ground at x = 3.8
    offsets[0, :, 1] = np.linspace(-0.6, 0.6, M)  # column 0 in line with the car, column 1 beside it
    offsets[1, :, 1] = 3.0 + np.linspace(0.0, 1.0, M)
    rays = SweepRays(
        np.broadcast_to(T, (C, 4, 4)).copy(), dirs, np.zeros(C), np.zeros(M), np.zeros(M), np.arange(C),
        np.ones(C), poser_of(scene), T, 120.0, ("ego-mirror",), origin_offset_sensor=offsets,
    )  # fmt: skip
    hits = make_backend(name, scene, threads=1).cast_sweep(rays, mirror_of(scene))
    assert np.all(hits.geom == gid(scene, "ground")) and np.all(np.isinf(hits.ego_dist))
    np.testing.assert_allclose(hits.dist, 1.2 * np.sqrt(1.0625), atol=TOL_M)
    assert np.all(np.isinf(hits.dist_mirror[0])) and np.all(hits.geom_mirror[0] == -1)
    o = offsets[1].astype(np.float64) + T[:3, 3]
    t_img, _ = box_hits(
        o, dirs[1].astype(np.float64), np.array([-8.5, 0.0, -2.5]), np.array([0.5, 20.0, 2.5])
    )
    np.testing.assert_array_equal(hits.geom_mirror[1], gid(scene, "wall"))
    np.testing.assert_allclose(hits.dist_mirror[1], t_img, atol=TOL_M)


@pytest.mark.parametrize("moving", [False, True])
def test_without_mirrors_nothing_changes(moving: bool, monkeypatch: pytest.MonkeyPatch) -> None:
    """mirror=None: the hits of today, no mirror fields, no extra cast; with mirrors the first-hit and
    behind fields are the same arrays' values, and Embree traces the reflected beams in one call per
    scene (static, movers, ego), MuJoCo one mj_ray per reflected beam (and one more for each that
    passes near the ego's bounding sphere: none here)."""
    from tolid_sim.lidar import embree_backend

    calls = {"embree": 0, "mujoco": 0}
    trace, ray = embree_backend.EmbreeMesh.trace, mujoco.mj_ray

    def count_trace(self, *a, **kw):  # type: ignore[no-untyped-def]
        calls["embree"] += 1
        return trace(self, *a, **kw)

    def count_ray(*a, **kw):  # type: ignore[no-untyped-def]
        calls["mujoco"] += 1
        return ray(*a, **kw)

    monkeypatch.setattr(embree_backend.EmbreeMesh, "trace", count_trace)
    monkeypatch.setattr(mujoco, "mj_ray", count_ray)
    scene = ground_scene(moving)
    rays = sweep_rays(scene)
    for name in NAMES:
        b = make_backend(name, scene, threads=1)
        b.ego_distances(rays)
        counts, results = [], []
        for mirror in (None, mirror_of(scene)):
            calls[name] = 0
            results.append(b.cast_sweep(rays, mirror))
            counts.append(calls[name])
        plain, wet = results
        assert plain.dist_mirror is None and plain.geom_mirror is None
        assert plain.normal_mirror is None and plain.cos_mirror is None
        for f in ("dist", "geom", "normal", "ego_dist", "dist_behind", "geom_behind", "normal_behind"):
            np.testing.assert_array_equal(getattr(plain, f), getattr(wet, f))
        n_wet = int((plain.geom == gid(scene, "ground")).sum())
        assert n_wet > 200
        if name == "embree":
            assert counts[1] - counts[0] == 2 + moving, counts
        else:
            assert counts == [0, n_wet], counts
        # No mirror geom: every field inf / -1 / 0.
        none = b.cast_sweep(rays, np.zeros(scene.model.ngeom, bool))
        assert np.all(np.isinf(none.dist_mirror)) and np.all(none.geom_mirror == -1)


@pytest.mark.parametrize("name", NAMES)
def test_bad_mirror_arrays(name: str) -> None:
    scene = ground_scene(False)
    b = make_backend(name, scene, threads=1)
    rays = sweep_rays(scene, C=2, M=2)
    for bad in (np.zeros(3, bool), mirror_of(scene).astype(np.int8), np.zeros((1, scene.model.ngeom), bool)):
        with pytest.raises(LidarError, match="mirror must be a"):
            b.cast_sweep(rays, bad)


@pytest.mark.skipif(not embree_available(), reason="needs embreex")
@pytest.mark.parametrize("offsets", [False, True])
def test_backends_agree_on_a_wet_street(offsets: bool) -> None:
    """The street of mixed primitives (curved ones tessellated by Embree), moving cars and a moving
    ego, its road plane a mirror: both backends find the same ghosts at the same total path (within
    the tessellation sag of the geom met over its |cos|, plus float32 rounding)."""
    from tolid_sim.lidar import meshes
    from tolid_sim.lidar.testing import street_scene

    street = street_scene(n_agents=6, seed=3)
    C, M = 240, 24
    az = np.linspace(-np.pi, np.pi, C, endpoint=False)
    el = np.radians(np.linspace(-25.0, 3.0, M))
    dirs = unit_directions(az[:, None], el[None, :]).astype(np.float32)
    T_es = np.eye(4)
    T_es[2, 3] = 2.0
    t_col = 1.2 + 0.1 * np.arange(C) / C
    off = np.random.default_rng(9).uniform(-0.15, 0.15, (C, M, 3)).astype(np.float32) if offsets else None
    rays = SweepRays(
        street.T_world_from_ego(t_col) @ T_es, dirs, az, np.zeros(M), el, np.arange(C), t_col,
        poser_of(street), T_es, 150.0, ("wet street", offsets), origin_offset_sensor=off,
    )  # fmt: skip
    mirror = mirror_of(street)
    m, e = (make_backend(name, street, threads=2).cast_sweep(rays, mirror) for name in ("mujoco", "embree"))
    free = np.isinf(m.ego_dist) & (m.geom == e.geom)
    assert free.mean() > 0.85
    ghost = free & (np.isfinite(m.dist_mirror) | np.isfinite(e.dist_mirror))
    cars = np.isin(street.geom_class[np.maximum(m.geom_mirror, 0)], [core.SIM_INDEX["car"]]) & ghost
    assert ghost.sum() > 800 and cars.sum() > 20  # ghosts of buildings, poles, trees and moving cars
    same = ghost & (m.geom_mirror == e.geom_mirror)
    assert same.sum() >= 0.99 * ghost.sum()
    err = np.abs(m.dist_mirror[same].astype(np.float64) - e.dist_mirror[same])
    tol = meshes.sag_bound(street.model)[m.geom_mirror[same]] / np.maximum(m.cos_mirror[same], 1e-3) + 2e-4
    assert np.median(err) < 2e-4 and np.mean(err <= tol) > 0.99
    flat = same & (meshes.sag_bound(street.model)[np.maximum(m.geom_mirror, 0)] == 0)  # exact facets
    assert flat.sum() > 500
    np.testing.assert_allclose(m.cos_mirror[flat], e.cos_mirror[flat], atol=1e-4)
    np.testing.assert_allclose(m.normal_mirror[flat], e.normal_mirror[flat], atol=1e-4)


def test_mover_culling_keeps_every_ray_that_meets_a_sphere() -> None:
    """Embree's culling of reflected rays against moving bodies (height band, per-column plane, then
    the exact sphere test) keeps exactly the (ray, body) pairs of the brute-force ray-sphere test."""
    from tolid_sim.lidar.embree_backend import _mirror_mover_rays

    rng = np.random.default_rng(5)
    R, G, U = 3000, 12, 40
    column = np.sort(rng.integers(0, U, R))
    pose = column.copy()  # one pose per column
    start = np.zeros((R, 3))
    start[:, :2] = rng.uniform(-30, 30, (R, 2))
    dirs = rng.normal(size=(R, 3))
    dirs[:, 2] = np.abs(dirs[:, 2]) * rng.choice([1.0, -0.2], R)  # mostly rising, a few falling
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    reach = rng.uniform(1.0, 60.0, R).astype(np.float32)
    yaw = rng.uniform(-np.pi, np.pi, (U, G))
    P = np.zeros((U, G, 3, 4))
    P[..., 0, 0], P[..., 0, 1], P[..., 1, 0], P[..., 1, 1] = (
        np.cos(yaw),
        -np.sin(yaw),
        np.sin(yaw),
        np.cos(yaw),
    )
    P[..., 2, 2] = 1.0
    P[..., :2, 3] = rng.uniform(-30, 30, (U, G, 2))
    P[..., 2, 3] = rng.uniform(-1.0, 1.0, (U, G))
    centre = rng.uniform(-1.0, 1.0, (G, 3))
    radius = rng.uniform(0.5, 3.0, G)
    cell = rng.uniform(-100, 100, (G, 3))
    org, d_l, limit, ray, pair, t0 = _mirror_mover_rays(
        start, dirs, reach, column, pose, P, centre, radius, cell
    )
    c_w = np.einsum("ugij,gj->ugi", P[..., :3], centre) + P[..., 3]  # (U, G, 3) world sphere centres
    oc = start[:, None, :] - c_w[pose]  # (R, G, 3)
    b = np.einsum("rgi,ri->rg", oc, dirs)
    disc = b * b - (np.einsum("rgi,rgi->rg", oc, oc) - radius**2)
    root = np.sqrt(np.maximum(disc, 0))
    t_in = np.maximum(-b - root, 0)
    meets = (disc >= 0) & (-b + root > 0) & (t_in < reach[:, None] - 1e-6)
    want = set(zip(*np.nonzero(meets), strict=True))
    got = set(zip(ray.tolist(), (pair % G).tolist(), strict=True))
    assert len(want) > 100 and got == {(int(r), int(g)) for r, g in want}
    np.testing.assert_allclose(t0, t_in[ray, pair % G], atol=1e-9)
    # The clipped rays start at the sphere entry in the body frame, shifted into the body's cell.
    R_b = P[pose[ray], pair % G, :, :3]
    entry = start[ray] + t0[:, None] * dirs[ray] - P[pose[ray], pair % G, :, 3]
    want_org = np.einsum("nji,nj->ni", R_b, entry) - centre[pair % G] + cell[pair % G]
    np.testing.assert_allclose(org, want_org, atol=1e-4)
    np.testing.assert_allclose(d_l, np.einsum("nji,nj->ni", R_b, dirs[ray]), atol=1e-6)


@pytest.mark.parametrize("name", NAMES)
def test_chunks_cast_like_the_whole_sweep(name: str) -> None:
    """A sweep cast in column chunks by worker threads (as ``simulate_sweep`` does) has the mirror
    fields of the sweep cast at once: chunks pose the movers and the ego by their own columns."""
    scene = ground_scene(True)
    rays = sweep_rays(scene)
    b = make_backend(name, scene, threads=2)
    whole = b.cast_sweep(rays, mirror_of(scene))
    ego = b.ego_distances(rays)
    parts = []
    for i, (a, c) in enumerate(((0, 24), (24, 48))):
        chunk = dataclasses.replace(
            rays, T_world_from_sensor=rays.T_world_from_sensor[a:c], dirs_sensor=rays.dirs_sensor[a:c],
            column_azimuth=rays.column_azimuth[a:c], columns=(a, c), ego_dist=ego[a:c], worker=i,
        )  # fmt: skip
        parts.append(b.cast_sweep(chunk, mirror_of(scene)))
    assert np.isfinite(whole.dist_mirror[:24]).sum() > 20 and np.isfinite(whole.dist_mirror[24:]).sum() > 20
    for f in ("dist_mirror", "geom_mirror", "normal_mirror", "cos_mirror"):
        np.testing.assert_array_equal(np.concatenate([getattr(p, f) for p in parts]), getattr(whole, f))
