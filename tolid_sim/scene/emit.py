"""Turn :class:`~tolid_sim.scene.parts.Part`s into labelled MjSpec geoms (static or on mocap bodies).

Static stuff goes to the world body in geom group :data:`STATIC_GROUP`; agents are mocap bodies whose
geoms are in :data:`AGENT_GROUP`. Every geom gets ``user = [class id, instance id, reflectivity]``
through :func:`tolid_sim.scene.core.label_geom` and no collisions (``contype = conaffinity = 0``): the
scene is posed kinematically, never simulated.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from .core import label_geom
from .parts import Part

STATIC_GROUP = 0
AGENT_GROUP = 1

_TYPES = {
    "box": mujoco.mjtGeom.mjGEOM_BOX,
    "cylinder": mujoco.mjtGeom.mjGEOM_CYLINDER,
    "capsule": mujoco.mjtGeom.mjGEOM_CAPSULE,
    "ellipsoid": mujoco.mjtGeom.mjGEOM_ELLIPSOID,
    "sphere": mujoco.mjtGeom.mjGEOM_SPHERE,
    "mesh": mujoco.mjtGeom.mjGEOM_MESH,
    "hfield": mujoco.mjtGeom.mjGEOM_HFIELD,
}


def _r(v: float) -> float:
    """Round to 0.1 mm / 1e-6 so the spec (and its XML) does not carry float noise."""
    return round(float(v), 6)


def add_part(body: mujoco.MjsBody, part: Part, group: int) -> mujoco.MjsGeom:
    """Add one geom for ``part`` (in ``body``'s frame) and label it."""
    g = body.add_geom()
    g.type = _TYPES[part.kind]
    g.pos = [_r(v) for v in part.pos]
    if part.quat is not None:
        q = np.asarray(part.quat, dtype=np.float64)
        g.quat = [_r(v) for v in q / np.linalg.norm(q)]
    elif part.yaw != 0.0:
        g.quat = [_r(math.cos(part.yaw / 2)), 0.0, 0.0, _r(math.sin(part.yaw / 2))]
    if part.kind == "mesh":
        g.meshname = part.mesh or ""
    elif part.kind == "hfield":
        g.hfieldname = part.mesh or ""
    else:
        g.size = [_r(max(v, 0.0)) for v in part.size]
    if part.material is not None:
        g.material = part.material
    if part.rgba is not None:
        g.rgba = [_r(v) for v in part.rgba]
    g.contype = 0
    g.conaffinity = 0
    g.group = group
    label_geom(g, part.cls, part.instance, part.reflectivity)
    return g


def add_static(spec: mujoco.MjSpec, parts: list[Part]) -> None:
    for p in parts:
        add_part(spec.worldbody, p, STATIC_GROUP)


def add_mocap(
    spec: mujoco.MjSpec, name: str, parts: list[Part], T_world_from_body: np.ndarray
) -> mujoco.MjsBody:
    """A mocap body named ``name`` at its initial pose, holding ``parts`` (body frame)."""
    from .. import geometry

    body = spec.worldbody.add_body(name=name, mocap=True)
    body.pos = [_r(v) for v in T_world_from_body[:3, 3]]
    body.quat = [_r(v) for v in geometry.matrix_to_quat(T_world_from_body[:3, :3])]
    for p in parts:
        add_part(body, p, AGENT_GROUP)
    return body


def add_mesh(spec: mujoco.MjSpec, name: str, vertices: np.ndarray, faces: np.ndarray) -> None:
    """A mesh asset from (n, 3) vertices (m) and (m, 3) triangle indices."""
    mesh = spec.add_mesh(name=name)
    mesh.uservert = [_r(v) for v in np.asarray(vertices, dtype=np.float64).ravel()]
    mesh.userface = [int(i) for i in np.asarray(faces, dtype=np.int64).ravel()]
    mesh.inertia = mujoco.mjtMeshInertia.mjMESH_INERTIA_SHELL


def cone_mesh(
    spec: mujoco.MjSpec, name: str = "cone_mesh", radius: float = 0.16, height: float = 0.7, n: int = 16
) -> None:
    """A closed cone (base at z = 0, apex at ``height``) for traffic cones."""
    a = np.arange(n) * 2 * math.pi / n
    ring = np.stack([radius * np.cos(a), radius * np.sin(a), np.zeros(n)], axis=1)
    verts = np.vstack([ring, [[0.0, 0.0, height], [0.0, 0.0, 0.0]]])
    apex, centre = n, n + 1
    faces = [[i, (i + 1) % n, apex] for i in range(n)] + [[(i + 1) % n, i, centre] for i in range(n)]
    add_mesh(spec, name, verts, np.array(faces))
