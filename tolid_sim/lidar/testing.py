"""Small analytic scenes and LiDAR specs for tests and benchmarks (built with the scene-core helpers).

Every scene has an ego body (a box of the given size; pass a tiny one to keep it out of the way) driven
by ``ego_trajectory`` (static at the origin by default), plus the listed static geoms and agents.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np

from ..scene import core
from ..scene.core import Agent, CompiledScene, ConstantVelocityTrajectory, StaticTrajectory, Trajectory
from ..spec import LidarSpec

_G = mujoco.mjtGeom


@dataclass(frozen=True)
class GeomDef:
    """A labelled static geom: MuJoCo type name (box, plane, sphere, cylinder, capsule, ellipsoid),
    size as MuJoCo reads it, pose (position, quaternion w x y z), labels."""

    type: str
    size: tuple[float, ...]
    pos: tuple[float, float, float] = (0.0, 0.0, 0.0)
    quat: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
    sim_class: str = "building"
    instance: int = 0
    reflectivity: float = 0.3
    rgba: tuple[float, float, float, float] = (0.6, 0.6, 0.6, 1.0)


@dataclass(frozen=True)
class AgentDef:
    """A moving (or parked) agent: one box geom of ``size`` (length, width, height) on a mocap body."""

    instance: int
    trajectory: Trajectory
    size: tuple[float, float, float] = (4.0, 1.8, 1.5)
    sim_class: str = "car"
    reflectivity: float = 0.5
    extra: list[GeomDef] = field(default_factory=list)  # more geoms, in the agent's frame


def _type(name: str) -> mujoco.mjtGeom:
    return getattr(_G, f"mjGEOM_{name.upper()}")


def make_scene(
    geoms: list[GeomDef],
    agents: list[AgentDef] | None = None,
    ego_trajectory: Trajectory | None = None,
    ego_size: tuple[float, float, float, float] = (4.0, 1.8, 1.5, 1.0),
    name: str = "analytic",
) -> CompiledScene:
    """Compile a scene of ``geoms`` (world), ``agents`` and the ego (length, width, height, overhang)."""
    spec = core.new_spec(name)
    for i, g in enumerate(geoms):
        mg = spec.worldbody.add_geom(
            name=f"g{i}", type=_type(g.type), size=list(g.size) + [0.0] * (3 - len(g.size)),
            pos=list(g.pos), quat=list(g.quat), rgba=list(g.rgba),
        )  # fmt: skip
        core.label_geom(mg, g.sim_class, g.instance, g.reflectivity)
    core.add_ego_body(spec, *ego_size)
    scene_agents = []
    for a in agents or []:
        body_name = f"agent{a.instance}"
        body = spec.worldbody.add_body(name=body_name, mocap=True)
        L, W, H = a.size
        bg = body.add_geom(
            name=f"{body_name}_box", type=_G.mjGEOM_BOX, size=[L / 2, W / 2, H / 2], pos=[0.0, 0.0, H / 2]
        )
        core.label_geom(bg, a.sim_class, a.instance, a.reflectivity)
        for j, g in enumerate(a.extra):
            eg = body.add_geom(
                name=f"{body_name}_x{j}", type=_type(g.type), size=list(g.size) + [0.0] * (3 - len(g.size)),
                pos=list(g.pos), quat=list(g.quat),
            )  # fmt: skip
            core.label_geom(eg, a.sim_class, a.instance, a.reflectivity)
        scene_agents.append(
            Agent(a.instance, core.SIM_INDEX[a.sim_class], body_name, a.size, a.trajectory, (0, 0, H / 2))
        )
    ego = ego_trajectory if ego_trajectory is not None else StaticTrajectory(np.eye(4))
    scene = core.Scene(mjspec=spec, ego_trajectory=ego, agents=scene_agents, name=name)
    return scene.compile()


TINY_EGO = (0.2, 0.2, 0.25, 0.1)
"""An ego box that stays below and behind a roof sensor at z >= 0.5 m."""


def plane_scene(
    reflectivity: float = 0.3, ego_size: tuple[float, float, float, float] = TINY_EGO, **kw: object
) -> CompiledScene:
    """A 400 m × 400 m ground plane (class road) at z = 0."""
    ground = GeomDef("plane", (200.0, 200.0, 1.0), sim_class="road", reflectivity=reflectivity)
    return make_scene([ground], ego_size=ego_size, **kw)  # type: ignore[arg-type]


def room_scene(
    half: tuple[float, float, float] = (10.0, 6.0, 4.0), centre: tuple[float, float, float] = (0.0, 0.0, 2.0)
) -> CompiledScene:
    """The inside of a closed box room: six walls (each its own geom and instance) of half sizes ``half``
    around ``centre``; the ego is tiny and at the origin."""
    hx, hy, hz = half
    cx, cy, cz = centre
    t = 0.1
    walls = [
        GeomDef("box", (t, hy, hz), (cx + hx + t, cy, cz), instance=1),
        GeomDef("box", (t, hy, hz), (cx - hx - t, cy, cz), instance=2),
        GeomDef("box", (hx, t, hz), (cx, cy + hy + t, cz), instance=3),
        GeomDef("box", (hx, t, hz), (cx, cy - hy - t, cz), instance=4),
        GeomDef("box", (hx, hy, t), (cx, cy, cz + hz + t), instance=5, sim_class="wall"),
        GeomDef("box", (hx, hy, t), (cx, cy, cz - hz - t), instance=6, sim_class="road"),
    ]
    return make_scene(walls, ego_size=TINY_EGO)


def street_scene(n_agents: int = 6, seed: int = 0, speed: float = 10.0) -> CompiledScene:
    """A small street of mixed primitives (boxes, cylinders, spheres, capsules) and moving cars, for
    backend agreement tests. The ego drives along +x at ``speed``."""
    rng = np.random.default_rng(seed)
    geoms = [GeomDef("plane", (150.0, 150.0, 1.0), sim_class="road", reflectivity=0.2)]
    for i in range(12):
        x = -60 + 10 * i
        side = 1 if i % 2 else -1
        geoms.append(GeomDef("box", (4.0, 2.0, 3.0 + i % 3), (x, side * 12.0, 3.0 + i % 3), instance=10 + i))
        geoms.append(GeomDef("cylinder", (0.15, 3.0), (x + 3, side * 7.0, 3.0), sim_class="pole"))
        geoms.append(GeomDef("sphere", (1.5,), (x + 6, side * 8.5, 3.5), sim_class="vegetation"))
        geoms.append(GeomDef("capsule", (0.3, 0.6), (x + 1, side * 6.0, 0.9), sim_class="pedestrian"))
    geoms.append(GeomDef("ellipsoid", (2.0, 1.0, 0.7), (15.0, -4.0, 0.7), sim_class="vegetation"))
    agents = []
    for i in range(n_agents):
        lane = 1.75 if i % 2 else -1.75
        yaw = 0.0 if i % 2 else np.pi
        start = (float(rng.uniform(-40, 40)), lane, 0.0)
        agents.append(AgentDef(100 + i, ConstantVelocityTrajectory(start, yaw, float(rng.uniform(3, 12)))))
    ego = ConstantVelocityTrajectory((0.0, -1.75, 0.0), 0.0, speed)
    return make_scene(geoms, agents, ego_trajectory=ego, ego_size=(4.6, 1.9, 1.6, 1.0), name="street")


def make_lidar(
    channels: int = 16,
    columns: int = 360,
    fov_deg: float = 360.0,
    elevation: tuple[float, float] = (-25.0, 5.0),
    height: float = 1.8,
    **extra: object,
) -> LidarSpec:
    """A LiDAR spec with uniform beams on the ego roof at ``height`` m, realism off unless given."""
    data: dict[str, object] = {
        "name": "TEST_LIDAR",
        "mount": {"translation": [0.0, 0.0, height], "rpy_deg": [0.0, 0.0, 0.0]},
        "beams": {"elevation_deg": {"min": elevation[0], "max": elevation[1], "count": channels}},
        "azimuth": {"fov_deg": fov_deg, "columns": columns},
        "rate_hz": 10.0,
        "range_m": {"min": 0.1, "max": 200.0},
    }
    data.update(extra)
    return LidarSpec.model_validate(data)
