"""Box batching: boxes of one look and label become one mesh geom that rays and pixels cannot tell apart."""

import math

import mujoco
import numpy as np

from tolid_sim.scene import core, emit
from tolid_sim.scene.parts import Part, box

WHITE = (0.9, 0.9, 0.9, 1.0)
BOXES = [
    box("lane_marking", (5.0, 0.0, 0.01), (1.5, 0.08, 0.01), yaw=0.3, rgba=WHITE),
    box("lane_marking", (12.0, 2.0, 0.01), (1.5, 0.08, 0.01), yaw=-0.2, rgba=WHITE),
    Part(
        "box",
        "lane_marking",
        (8.0, 3.0, 0.5),
        (0.4, 0.3, 0.5),
        quat=(math.cos(0.2), 0.1, 0.2, math.sin(0.2)),
        rgba=WHITE,
    ),  # fmt: skip
]


def _compile(parts, batch: bool) -> tuple[mujoco.MjModel, core.Scene]:
    spec = core.new_spec("batch")
    if batch:
        emit.add_static(spec, parts)
    else:
        for p in parts:
            emit.add_part(spec.worldbody, p, emit.STATIC_GROUP)
    return spec.compile()


def test_boxes_of_one_look_become_one_labelled_mesh():
    other = box("pole", (3.0, 3.0, 1.0), (0.1, 0.1, 1.0), rgba=(0.2, 0.2, 0.2, 1.0))
    far = box("lane_marking", (5.0 + 3 * emit.BATCH_TILE_M, 0.0, 0.01), (1.5, 0.08, 0.01), rgba=WHITE)
    m = _compile([*BOXES, other, far], batch=True)
    types = [int(t) for t in m.geom_type]
    assert types.count(mujoco.mjtGeom.mjGEOM_MESH) == 1  # the three near markings
    assert types.count(mujoco.mjtGeom.mjGEOM_BOX) == 2  # the pole and the marking in another tile
    mesh_geom = types.index(mujoco.mjtGeom.mjGEOM_MESH)
    np.testing.assert_allclose(m.geom_user[mesh_geom, :3], [core.SIM_INDEX["lane_marking"], 0, 0.3])
    assert m.mesh_vertnum[0] == 3 * 24 and m.mesh_facenum[0] == 3 * 12


def test_batched_boxes_give_the_same_ray_hits_as_primitives():
    batched, single = _compile(BOXES, True), _compile(BOXES, False)
    rng = np.random.default_rng(0)
    origin = np.array([0.0, 0.0, 1.7])
    target = np.concatenate([[b.pos for b in BOXES]]) + rng.uniform(-0.3, 0.3, (400, len(BOXES), 3))
    dirs = target.reshape(-1, 3) - origin
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    out = {}
    for name, m in (("batched", batched), ("single", single)):
        d = mujoco.MjData(m)
        mujoco.mj_kinematics(m, d)
        geom = np.zeros(len(dirs), np.int32)
        dist = np.zeros(len(dirs))
        mujoco.mj_multiRay(m, d, origin, dirs.ravel(), None, 1, -1, geom, dist, None, len(dirs), 1e3)
        out[name] = dist
    hit = out["single"] > 0
    assert hit.sum() > 300
    np.testing.assert_array_equal(out["batched"] > 0, hit)
    # mesh vertices are stored to 1 µm
    np.testing.assert_allclose(out["batched"][hit], out["single"][hit], atol=1e-5)


def test_box_mesh_faces_point_outwards():
    verts, faces = emit.boxes_mesh(BOXES[2:])
    tri = verts[faces]  # (12, 3, 3)
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    outward = tri.mean(axis=1) - np.asarray(BOXES[2].pos)
    assert np.all(np.einsum("ij,ij->i", normal, outward) > 0)
    # every face's four corners share its normal: 24 distinct vertices, each in exactly one face
    assert len(verts) == 24 and np.array_equal(np.sort(np.unique(faces)), np.arange(24))
