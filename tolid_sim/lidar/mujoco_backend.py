"""The reference backend: ``mujoco.mj_multiRay`` on the compiled model (exact on primitives).

``mj_multiRay`` casts rays from one origin, so a sweep is cast one column per call; each thread owns an
``MjData`` and poses the mocap bodies of a column's time slice before casting (MuJoCo releases the GIL,
so threads use several cores). The ego vehicle is tested separately in its own frame (it is rigid to the
sensor) in an ``MjData`` whose ego sits at the origin; results are cached per pattern and mount.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import mujoco
import numpy as np

from ..scene.core import EGO_BODY, EGO_GEOM_GROUP, CompiledScene
from . import meshes
from .poses import mocap_pos_quat
from .rays import EgoDistanceCache, RayHits, SweepHits, SweepRays

_EGO_CACHE = 8


class MujocoBackend:
    """``mj_multiRay`` ray caster; ``threads`` MjData copies cast column ranges in parallel."""

    name = "mujoco"

    def __init__(self, threads: int = 1) -> None:
        self.threads = max(1, int(threads))
        self._pool: ThreadPoolExecutor | None = None
        self._ego_cache = EgoDistanceCache(_EGO_CACHE)

    def set_threads(self, threads: int) -> None:
        """Cast with ``threads`` threads (one MjData each) from now on."""
        self.threads = max(1, int(threads))
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None
        if self.threads > 1:
            self._pool = ThreadPoolExecutor(self.threads, thread_name_prefix="mjray")
        if hasattr(self, "model"):
            self._datas = [mujoco.MjData(self.model) for _ in range(self.threads)]
            for d in self._datas:
                mujoco.mj_kinematics(self.model, d)

    def prepare(self, compiled: CompiledScene) -> None:
        m = compiled.model
        self.compiled = compiled
        self.model = m
        self._datas = [mujoco.MjData(m) for _ in range(self.threads)]
        for d in self._datas:
            mujoco.mj_kinematics(m, d)
        self._is_ego = meshes.ego_geoms(m)
        self._ego_body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, EGO_BODY)
        self._no_ego_groups = np.ones(6, dtype=np.uint8)
        self._no_ego_groups[EGO_GEOM_GROUP] = 0
        self._ego_groups = np.zeros(6, dtype=np.uint8)
        self._ego_groups[EGO_GEOM_GROUP] = 1
        self._ego_cache.clear()
        if self.threads > 1 and self._pool is None:
            self._pool = ThreadPoolExecutor(self.threads, thread_name_prefix="mjray")

    def update(self, data: mujoco.MjData) -> None:
        for d in self._datas:
            d.qpos[:] = data.qpos
            d.mocap_pos[:] = data.mocap_pos
            d.mocap_quat[:] = data.mocap_quat
            mujoco.mj_kinematics(self.model, d)

    # -- generic rays -------------------------------------------------------------------------------
    def cast(self, origins: np.ndarray, dirs: np.ndarray, max_range: float = np.inf) -> RayHits:
        origins = np.asarray(origins, dtype=np.float64).reshape(-1, 3)
        dirs = np.ascontiguousarray(np.asarray(dirs, dtype=np.float64).reshape(-1, 3))
        n = origins.shape[0]
        dist = np.full(n, -1.0)
        geom = np.full(n, -1, dtype=np.int32)
        normal = np.zeros((n, 3))
        uniq, inverse = np.unique(origins, axis=0, return_inverse=True)
        order = np.argsort(inverse, kind="stable")
        bounds = np.searchsorted(inverse[order], np.arange(len(uniq) + 1))
        cutoff = float(max_range) if np.isfinite(max_range) else mujoco.mjMAXVAL
        d = self._datas[0]
        for u in range(len(uniq)):
            idx = order[bounds[u] : bounds[u + 1]]
            g = np.empty(len(idx), np.int32)
            r = np.empty(len(idx))
            nrm = np.empty(3 * len(idx))
            mujoco.mj_multiRay(
                self.model, d, uniq[u].copy(), dirs[idx].ravel(), None, 1, -1, g, r, nrm, len(idx), cutoff
            )
            dist[idx], geom[idx], normal[idx] = r, g, nrm.reshape(-1, 3)
        return _finish(dist, geom, normal, max_range)

    # -- sweeps -------------------------------------------------------------------------------------
    def cast_sweep(self, rays: SweepRays) -> SweepHits:
        C, M = rays.n_columns, rays.rays_per_column
        pos, quat = mocap_pos_quat(rays.poser.all(rays.slice_time))  # (S, n_mocap, 3), (S, n_mocap, 4)
        origins = np.ascontiguousarray(rays.T_world_from_sensor[:, :3, 3])
        vec = np.ascontiguousarray(rays.dirs_world, dtype=np.float64).reshape(C, 3 * M)
        dist = np.empty((C, M))
        geom = np.empty((C, M), dtype=np.int32)
        normal = np.empty((C, 3 * M))
        cutoff = float(rays.max_range) if np.isfinite(rays.max_range) else mujoco.mjMAXVAL
        slices = np.asarray(rays.column_slice)[rays.columns[0] : rays.columns[1]]

        def work(k0: int, k1: int, d: mujoco.MjData) -> None:
            last = -1
            for k in range(k0, k1):
                s = int(slices[k])
                if s != last:
                    d.mocap_pos[:] = pos[s]
                    d.mocap_quat[:] = quat[s]
                    mujoco.mj_kinematics(self.model, d)
                    last = s
                mujoco.mj_multiRay(
                    self.model, d, origins[k], vec[k], self._no_ego_groups, 1, -1,
                    geom[k], dist[k], normal[k], M, cutoff,
                )  # fmt: skip

        bounds = np.linspace(0, C, self.threads + 1).astype(int)
        if rays.worker is not None:
            work(0, C, self._datas[rays.worker % len(self._datas)])
        elif self._pool is not None and C > 1:
            futures = [
                self._pool.submit(work, int(a), int(b), d)
                for a, b, d in zip(bounds[:-1], bounds[1:], self._datas, strict=True)
            ]
            for f in futures:
                f.result()
        else:
            work(0, C, self._datas[0])
        hits = _finish(dist.ravel(), geom.ravel(), normal.reshape(-1, 3), rays.max_range)
        ego_dist = (self.ego_distances(rays) if rays.ego_dist is None else rays.ego_dist).copy()
        # Ego-subtree geoms outside the ego group block like the ego body itself.
        on_ego = hits.hit & self._is_ego[np.maximum(hits.geom, 0)]
        dist_out, geom_out, normal_out = hits.dist, hits.geom, hits.normal
        if on_ego.any():
            flat = ego_dist.reshape(-1)
            flat[on_ego] = np.minimum(flat[on_ego], dist_out[on_ego])
            dist_out[on_ego], geom_out[on_ego], normal_out[on_ego] = np.inf, -1, 0.0
        return SweepHits(
            dist_out.reshape(C, M), geom_out.reshape(C, M), normal_out.reshape(C, M, 3), ego_dist
        )

    def ego_distances(self, rays: SweepRays) -> np.ndarray:
        """(C, M) distance from the sensor to the ego body along each ray (inf if never), cached."""
        cached = self._ego_cache.get(rays)
        if cached is not None:
            return cached
        C, M = rays.dirs_sensor.shape[:2]
        out = np.full(C * M, np.inf)
        if self._ego_body >= 0 and self.model.body_mocapid[self._ego_body] >= 0:
            d = mujoco.MjData(self.model)
            mid = int(self.model.body_mocapid[self._ego_body])
            d.mocap_pos[mid] = 0.0
            d.mocap_quat[mid] = (1.0, 0.0, 0.0, 0.0)
            mujoco.mj_kinematics(self.model, d)
            T = rays.T_ego_from_sensor
            vec = np.ascontiguousarray(rays.dirs_sensor.reshape(-1, 3) @ T[:3, :3].T)
            g = np.empty(C * M, np.int32)
            r = np.empty(C * M)
            mujoco.mj_multiRay(
                self.model, d, T[:3, 3].copy(), vec.ravel(), self._ego_groups, 1, -1, g, r, None, C * M,
                mujoco.mjMAXVAL,
            )  # fmt: skip
            hit = g >= 0
            out[hit] = r[hit]
        return self._ego_cache.put(rays, out)

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=False)
            self._pool = None


def _finish(dist: np.ndarray, geom: np.ndarray, normal: np.ndarray, max_range: float) -> RayHits:
    """MuJoCo's misses (-1) and hits beyond ``max_range`` as inf / -1 / zero normals."""
    miss = (geom < 0) | (dist < 0) | (dist > max_range)
    dist = np.where(miss, np.inf, dist)
    geom = np.where(miss, -1, geom).astype(np.int32)
    normal = np.where(miss[:, None], 0.0, normal).astype(np.float32)
    return RayHits(dist, geom, normal)
