"""Generators of the small assets shipped in ``scenes/assets/`` (and of test assets).

Run ``python -m tolid_sim.scene.asset_gen [DIR]`` to rewrite them. All meshes are in metres, z up, with
their origin at the centre of their footprint on the ground.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np


def bollard():
    """A street bollard (0.9 m post with a domed cap), as a trimesh.Trimesh."""
    import trimesh

    post = trimesh.creation.cylinder(radius=0.1, height=0.8, sections=16)
    post.apply_translation([0, 0, 0.4])
    cap = trimesh.creation.icosphere(subdivisions=1, radius=0.1)
    cap.apply_translation([0, 0, 0.8])
    ring = trimesh.creation.cylinder(radius=0.115, height=0.05, sections=16)
    ring.apply_translation([0, 0, 0.65])
    return trimesh.util.concatenate([post, cap, ring])


def traffic_cone():
    """A 0.7 m traffic cone on a square base."""
    import trimesh

    cone = trimesh.creation.cone(radius=0.17, height=0.68, sections=20)
    cone.apply_translation([0, 0, 0.03])
    base = trimesh.creation.box(extents=[0.4, 0.4, 0.03])
    base.apply_translation([0, 0, 0.015])
    return trimesh.util.concatenate([cone, base])


def jersey_barrier(length: float = 2.0):
    """A concrete Jersey barrier along x: the classic profile extruded over ``length``."""
    import trimesh

    # half profile (y, z) from the base up, mirrored
    half = [(0.30, 0.0), (0.30, 0.08), (0.20, 0.33), (0.08, 0.81), (0.0, 0.81)]
    prof = [(y, z) for y, z in half] + [(-y, z) for y, z in reversed(half[:-1])]
    prof = np.array(prof[:-1] if prof[0] == prof[-1] else prof)
    n = len(prof)
    verts = []
    for x in (-length / 2, length / 2):
        verts += [(x, y, z) for y, z in prof]
    faces = []
    for i in range(n):
        j = (i + 1) % n
        faces += [[i, j, n + j], [i, n + j, n + i]]
    for k in range(1, n - 1):  # end caps (fans)
        faces += [[0, k + 1, k], [n, n + k, n + k + 1]]
    mesh = trimesh.Trimesh(np.array(verts), np.array(faces), process=True)
    mesh.fix_normals()
    return mesh


def conifer():
    """A small conifer: trunk and two canopy cones (one vegetation mesh), as a trimesh.Scene for GLB."""
    import trimesh

    trunk = trimesh.creation.cylinder(radius=0.15, height=1.6, sections=10)
    trunk.apply_translation([0, 0, 0.8])
    low = trimesh.creation.cone(radius=1.4, height=2.6, sections=14)
    low.apply_translation([0, 0, 1.2])
    high = trimesh.creation.cone(radius=1.0, height=2.2, sections=14)
    high.apply_translation([0, 0, 2.6])
    scene = trimesh.Scene()
    scene.add_geometry(trunk, node_name="trunk")
    scene.add_geometry(trimesh.util.concatenate([low, high]), node_name="canopy")
    return scene


def _usd_mesh(stage, path: str, mesh, translate=(0.0, 0.0, 0.0), cls: str | None = None):  # noqa: ANN001
    from pxr import Gf, Sdf, UsdGeom, Vt

    m = UsdGeom.Mesh.Define(stage, path)
    m.CreatePointsAttr(Vt.Vec3fArray([Gf.Vec3f(*map(float, v)) for v in mesh.vertices]))
    m.CreateFaceVertexCountsAttr(Vt.IntArray([3] * len(mesh.faces)))
    m.CreateFaceVertexIndicesAttr(Vt.IntArray([int(i) for i in np.asarray(mesh.faces).ravel()]))
    if any(translate):
        UsdGeom.Xformable(m).AddTranslateOp().Set(Gf.Vec3d(*translate))
    if cls is not None:
        m.GetPrim().CreateAttribute("semantic:class", Sdf.ValueTypeNames.String).Set(cls)
    return m


def bus_shelter_usd(path: str | Path) -> None:
    """A bus shelter stage: posts (class by name pattern ``Post*``), a roof with ``semantic:class``,
    a back panel (the asset's default class) and a sign (``Sign*``), under a translated Xform."""
    import trimesh
    from pxr import Gf, Usd, UsdGeom

    stage = Usd.Stage.CreateNew(str(path))
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z)
    root = UsdGeom.Xform.Define(stage, "/Shelter")
    stage.SetDefaultPrim(root.GetPrim())
    frame = UsdGeom.Xform.Define(stage, "/Shelter/Frame")
    frame.AddTranslateOp().Set(Gf.Vec3d(0.0, 0.0, 0.0))
    post = trimesh.creation.cylinder(radius=0.05, height=2.5, sections=8)
    for k, (x, y) in enumerate([(-1.6, -0.6), (1.6, -0.6), (-1.6, 0.6), (1.6, 0.6)]):
        _usd_mesh(stage, f"/Shelter/Frame/Post{k}", post, (x, y, 1.25))
    _usd_mesh(
        stage, "/Shelter/Frame/Roof", trimesh.creation.box(extents=[3.6, 1.6, 0.08]), (0, 0, 2.54), "building"
    )
    _usd_mesh(stage, "/Shelter/Frame/Panel", trimesh.creation.box(extents=[3.2, 0.04, 1.8]), (0, 0.6, 1.2))
    _usd_mesh(
        stage, "/Shelter/Frame/SignPlate", trimesh.creation.box(extents=[0.04, 0.5, 0.4]), (-1.65, -0.6, 2.2)
    )
    stage.GetRootLayer().Save()


def write_default_assets(folder: str | Path) -> list[Path]:
    """Write the shipped assets into ``folder``; returns their paths."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    out = []
    for name, mesh in (
        ("bollard.obj", bollard()),
        ("traffic_cone.stl", traffic_cone()),
        ("jersey_barrier.ply", jersey_barrier()),
    ):
        p = folder / name
        mesh.export(str(p))
        out.append(p)
    p = folder / "conifer.glb"
    conifer().export(str(p))
    out.append(p)
    p = folder / "bus_shelter.usda"
    if p.exists():
        p.unlink()
    bus_shelter_usd(p)
    out.append(p)
    return out


if __name__ == "__main__":
    target = (
        sys.argv[1] if len(sys.argv) > 1 else str(Path(__file__).resolve().parents[2] / "scenes" / "assets")
    )
    for path in write_default_assets(target):
        print(path, path.stat().st_size)
