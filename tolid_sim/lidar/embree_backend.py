"""The fast backend: Embree (embreex) on the triangulated scene, geom ids kept per triangle.

Nothing is rebuilt while a sweep runs. The static geoms form one world-frame Embree scene, built once;
each mocap body (agent) has its own scene in its body frame, and rays that may reach it are brought into
that frame at their column's time slice (culled per column with the body's bounding sphere in the
sensor's azimuth/elevation). The ego vehicle is rigid to the sensor: its scene lives in the ego frame and
its result is cached per pattern and mount. embreex releases the GIL while tracing, so ``threads``
chunks of rays are traced in parallel.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from collections.abc import Hashable
from concurrent.futures import ThreadPoolExecutor

import mujoco
import numpy as np

from ..scene.core import CompiledScene
from .errors import BackendUnavailable
from .meshes import SceneMeshes, TriMesh, triangulate
from .rays import RayHits, SweepHits, SweepRays

try:
    from embreex import rtcore_scene as _rtcs
    from embreex.mesh_construction import TriangleMesh as _EmbreeTriangles

    HAVE_EMBREE = True
except ImportError:  # pragma: no cover - exercised only where embreex is missing
    HAVE_EMBREE = False

_EGO_CACHE = 8
_MIN_CHUNK = 4096  # rays per thread below which one thread traces alone
_FAR = np.float32(1e30)


class EmbreeMesh:
    """One Embree scene over a :class:`TriMesh`; :meth:`trace` returns (dist, geom, normal)."""

    def __init__(self, mesh: TriMesh) -> None:
        self.mesh = mesh
        self.tri_geom = np.ascontiguousarray(mesh.tri_geom, dtype=np.int32)
        self.empty = mesh.n_triangles == 0
        if not self.empty:
            self.scene = _rtcs.EmbreeScene()
            _EmbreeTriangles(
                self.scene,
                np.ascontiguousarray(mesh.vertices, dtype=np.float32),
                np.ascontiguousarray(mesh.faces, dtype=np.int32),
            )
            probe = np.zeros((1, 3), np.float32)
            self.scene.run(probe, probe + np.float32(1.0))  # commit (build the BVH) now

    def trace_raw(self, org: np.ndarray, dirs: np.ndarray, far: np.ndarray) -> dict:
        """embreex's raw output for float32 (n, 3) rays, hits limited to ``far (n,) float32``."""
        return self.scene.run(org, dirs, dists=far, output=1)

    def trace(
        self,
        org: np.ndarray,
        dirs: np.ndarray,
        tfar: float | np.ndarray,
        pool: ThreadPoolExecutor | None = None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(dist (n,) float64 with inf misses, geom (n,) int32, raw normal (n, 3) float32) of rays
        ``org``/``dirs`` (n, 3) given in this mesh's frame, hits limited to ``tfar`` (scalar or (n,))."""
        n = org.shape[0]
        if self.empty or n == 0:
            return np.full(n, np.inf), np.full(n, -1, np.int32), np.zeros((n, 3), np.float32)
        org = np.ascontiguousarray(org, dtype=np.float32)
        dirs = np.ascontiguousarray(dirs, dtype=np.float32)
        if np.ndim(tfar) == 0:
            far = np.full(n, tfar if np.isfinite(tfar) else _FAR, dtype=np.float32)
        else:
            far = np.minimum(np.asarray(tfar, dtype=np.float32), _FAR)
        if pool is None or n < 2 * _MIN_CHUNK:
            outs = [self.trace_raw(org, dirs, far)]
        else:
            k = pool._max_workers  # noqa: SLF001 - the pool's size is the thread count we chose
            bounds = np.linspace(0, n, k + 1).astype(int)
            futures = [
                pool.submit(self.trace_raw, org[a:b], dirs[a:b], far[a:b])
                for a, b in zip(bounds[:-1], bounds[1:], strict=True)
            ]
            outs = [f.result() for f in futures]
        prim = np.concatenate([o["primID"] for o in outs]) if len(outs) > 1 else outs[0]["primID"]
        tf = np.concatenate([o["tfar"] for o in outs]) if len(outs) > 1 else outs[0]["tfar"]
        ng = np.concatenate([o["Ng"] for o in outs]) if len(outs) > 1 else outs[0]["Ng"]
        hit = prim >= 0
        geom = np.where(hit, self.tri_geom[np.maximum(prim, 0)], -1).astype(np.int32)
        dist = np.where(hit, tf.astype(np.float64), np.inf)
        return dist, geom, ng


def _unit(v: np.ndarray) -> np.ndarray:
    """Rows of ``v`` (..., 3) scaled to unit length, float32 (zero rows stay zero)."""
    v = v.astype(np.float32, copy=False)
    n = np.sqrt(v[..., 0] * v[..., 0] + v[..., 1] * v[..., 1] + v[..., 2] * v[..., 2])[..., None]
    return np.divide(v, n, out=np.zeros(v.shape, np.float32), where=n > 0)


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1] + a[..., 2] * b[..., 2]


def _wrap(a: np.ndarray) -> np.ndarray:
    return (a + math.pi) % (2 * math.pi) - math.pi


class EmbreeBackend:
    """Embree ray caster over :func:`~tolid_sim.lidar.meshes.triangulate` of the scene."""

    name = "embree"

    def __init__(self, threads: int = 1) -> None:
        if not HAVE_EMBREE:
            raise BackendUnavailable(
                "LiDAR backend 'embree' needs the embreex package (pip install embreex); use backend 'mujoco'"
            )
        self.threads = max(1, int(threads))
        self._pool = (
            ThreadPoolExecutor(self.threads, thread_name_prefix="embree") if self.threads > 1 else None
        )
        self._ego_cache: OrderedDict[Hashable, np.ndarray] = OrderedDict()

    def prepare(self, compiled: CompiledScene) -> None:
        self.compiled = compiled
        self.meshes: SceneMeshes = triangulate(compiled.model)
        self._static = EmbreeMesh(self.meshes.static)
        groups = self.meshes.groups
        self._groups = [EmbreeMesh(g.mesh) for g in groups]
        self._group_mocap = np.array([g.mocap_id for g in groups], dtype=np.int64)
        self._group_body = np.array([g.body_id for g in groups], dtype=np.int64)
        self._group_centre = np.array([g.centre for g in groups]).reshape(-1, 3)
        self._group_radius = np.array([g.radius for g in groups]) * (1 + 1e-6) + 1e-6
        self._ego = EmbreeMesh(self.meshes.ego)
        ego = mujoco.mj_name2id(compiled.model, mujoco.mjtObj.mjOBJ_BODY, "ego")
        self._ego_body = ego
        self._ego_cache.clear()
        self._body_T = np.tile(np.eye(4), (compiled.model.nbody, 1, 1))
        data = mujoco.MjData(compiled.model)
        mujoco.mj_kinematics(compiled.model, data)
        self.update(data)

    @property
    def n_triangles(self) -> int:
        return self.meshes.n_triangles

    def update(self, data: mujoco.MjData) -> None:
        T = np.zeros((self.compiled.model.nbody, 4, 4))
        T[:, :3, :3] = data.xmat.reshape(-1, 3, 3)
        T[:, :3, 3] = data.xpos
        T[:, 3, 3] = 1.0
        self._body_T = T

    # -- generic rays -------------------------------------------------------------------------------
    def cast(self, origins: np.ndarray, dirs: np.ndarray, max_range: float = np.inf) -> RayHits:
        origins = np.asarray(origins, dtype=np.float64).reshape(-1, 3)
        dirs = np.asarray(dirs, dtype=np.float64).reshape(-1, 3)
        dist, geom, ng = self._static.trace(origins, dirs, max_range, self._pool)
        normal = _unit(ng)
        parts = [(self._groups[i], self._body_T[b]) for i, b in enumerate(self._group_body)]
        if self._ego_body >= 0:
            parts.append((self._ego, self._body_T[self._ego_body]))
        for mesh, T in parts:
            if mesh.empty:
                continue
            centre, radius = mesh.mesh.bounding_sphere()
            c = T[:3, :3] @ centre + T[:3, 3]
            oc = c - origins
            t = np.einsum("ij,ij->i", oc, dirs)
            miss2 = np.einsum("ij,ij->i", oc, oc) - t**2
            idx = np.flatnonzero((miss2 <= radius**2 * (1 + 1e-6) + 1e-9) & (t >= -radius))
            if idx.size == 0:
                continue
            R = T[:3, :3]
            d_l, g_l, n_l = mesh.trace((origins[idx] - T[:3, 3]) @ R, dirs[idx] @ R, max_range)
            better = d_l < dist[idx]
            sel = idx[better]
            dist[sel], geom[sel] = d_l[better], g_l[better]
            normal[sel] = _unit(n_l[better].astype(np.float64) @ R.T)
        return RayHits(dist, geom, self._face(normal, dirs))

    @staticmethod
    def _face(normal: np.ndarray, dirs: np.ndarray) -> np.ndarray:
        """Normals turned to face the incoming ray (Embree's follow the triangle winding)."""
        normal[_dot(normal, dirs) > 0] *= -1
        return normal

    # -- sweeps -------------------------------------------------------------------------------------
    def cast_sweep(self, rays: SweepRays) -> SweepHits:
        C, M = rays.n_columns, rays.rays_per_column
        T = rays.T_world_from_sensor
        dirs_w = rays.dirs_world.reshape(-1, 3)
        origins = np.repeat(T[:, :3, 3].astype(np.float32), M, axis=0)
        ego = self._ego_dist(rays)
        # A ray that meets the ego first returns nothing: nothing beyond the ego needs tracing.
        tfar = np.minimum(ego.reshape(-1), rays.max_range)
        dist, geom, ng = self._static.trace(origins, dirs_w, tfar, self._pool)
        if len(self._groups):
            self._cast_groups(rays, dist, geom, ng)
        normal = _unit(ng)
        normal[_dot(normal, dirs_w) > 0] *= -1
        return SweepHits(dist.reshape(C, M), geom.reshape(C, M), normal.reshape(C, M, 3), ego)

    def _cast_groups(self, rays: SweepRays, dist: np.ndarray, geom: np.ndarray, ng: np.ndarray) -> None:
        """Trace rays that may meet a moving body in its own frame; keep hits nearer than ``dist``.

        ``ng`` gets world-frame normals of the winning group hits (in place, like ``dist``/``geom``).
        """
        M = rays.rays_per_column
        Tm = rays.mocap_T[:, self._group_mocap]  # (S, G, 4, 4)
        R_s, o = rays.T_world_from_sensor[:, :3, :3], rays.T_world_from_sensor[:, :3, 3]
        c_slice = np.matmul(Tm[..., :3, :3], self._group_centre[:, :, None])[..., 0] + Tm[..., :3, 3]
        rel = c_slice[rays.column_slice] - o[:, None, :]  # (C, G, 3) world
        p = np.matmul(rel, R_s)  # (C, G, 3) sensor frame (rows: R^T rel)
        rng = np.sqrt(_dot(p, p))
        r = self._group_radius[None, :]
        reach = rng - r < rays.max_range
        inside = rng <= r
        safe = np.maximum(rng, 1e-9)
        beta = np.arcsin(np.clip(r / safe, 0.0, 1.0))
        elev = np.arcsin(np.clip(p[..., 2] / safe, -1.0, 1.0))
        alpha = np.arctan2(p[..., 1], p[..., 0])
        pole = np.abs(elev) + beta >= math.pi / 2 - 1e-9
        half_w = np.where(
            pole, math.pi, np.arcsin(np.clip(np.sin(beta) / np.maximum(np.cos(elev), 1e-9), 0.0, 1.0))
        )
        off, el = rays.ray_azimuth_offset, rays.ray_elevation
        off_mid, off_half = 0.5 * (off.max() + off.min()), 0.5 * (off.max() - off.min())
        d_az = _wrap(rays.column_azimuth[:, None] + off_mid - alpha)
        tol = 1e-6
        cand = reach & (
            inside
            | (
                (np.abs(d_az) <= half_w + off_half + tol)
                & (el.max() >= elev - beta - tol)
                & (el.min() <= elev + beta + tol)
            )
        )
        g_idx, k_idx = np.nonzero(cand.T)  # pairs, grouped by body
        if g_idx.size == 0:
            return
        # Ray-level test in the sensor frame, all pairs at once: (P, M).
        a = _wrap(rays.column_azimuth[k_idx, None] + off[None, :] - alpha[k_idx, g_idx, None])
        ok = (np.abs(a) <= half_w[k_idx, g_idx, None] + tol) & (
            np.abs(el[None, :] - elev[k_idx, g_idx, None]) <= beta[k_idx, g_idx, None] + tol
        )
        ok |= inside[k_idx, g_idx, None]
        pair, m = np.nonzero(ok)
        if pair.size == 0:
            return
        k = k_idx[pair]
        ray = k * M + m
        # Into each body's frame at the column's slice: x_local = R^T (x_world - t).
        Tp = Tm[rays.column_slice[k_idx], g_idx]  # (P, 4, 4)
        R_p, t_p = Tp[:, :3, :3], Tp[:, :3, 3]
        o_pair = np.matmul((o[k_idx] - t_p)[:, None, :], R_p)[:, 0, :]  # (P, 3)
        o_local = o_pair[pair]
        d_local = np.matmul(rays.dirs_world[k_idx], R_p.astype(np.float32))[ok]  # (n, 3)
        g_of = g_idx[pair]
        bounds = np.searchsorted(g_of, np.arange(len(self._groups) + 1))
        for gi in np.flatnonzero(np.diff(bounds)):
            lo, hi = bounds[gi], bounds[gi + 1]
            rid = ray[lo:hi]
            d_l, geo_l, n_l = self._groups[gi].trace(o_local[lo:hi], d_local[lo:hi], dist[rid])
            better = d_l < dist[rid]
            if not better.any():
                continue
            # A ray can meet several bodies; process bodies in turn so the nearest one wins.
            sel = rid[better]
            dist[sel], geom[sel] = d_l[better], geo_l[better]
            Rw = R_p[pair[lo:hi][better]].astype(np.float32)
            nl = n_l[better]
            ng[sel] = Rw[:, :, 0] * nl[:, 0:1] + Rw[:, :, 1] * nl[:, 1:2] + Rw[:, :, 2] * nl[:, 2:3]

    def _ego_dist(self, rays: SweepRays) -> np.ndarray:
        """(C, M) distance from the sensor to the ego body along each ray (inf if never), cached."""
        cached = self._ego_cache.get(rays.key)
        if cached is not None and cached.shape == rays.dirs_sensor.shape[:2]:
            self._ego_cache.move_to_end(rays.key)
            return cached
        C, M = rays.dirs_sensor.shape[:2]
        T = rays.T_ego_from_sensor
        d_e = rays.dirs_sensor.reshape(-1, 3) @ T[:3, :3].T
        o_e = np.broadcast_to(T[:3, 3], d_e.shape)
        dist, _, _ = self._ego.trace(o_e, d_e, np.inf, self._pool)
        out = dist.reshape(C, M)
        out.setflags(write=False)
        self._ego_cache[rays.key] = out
        while len(self._ego_cache) > _EGO_CACHE:
            self._ego_cache.popitem(last=False)
        return out

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=False)
            self._pool = None
