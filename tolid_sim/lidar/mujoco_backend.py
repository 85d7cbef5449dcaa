"""The reference backend: ``mujoco.mj_multiRay`` on the compiled model (exact on primitives).

``mj_multiRay`` casts rays from one origin, so a sweep is cast one column per call; each thread owns an
``MjData`` and poses the mocap bodies of a column's time slice before casting (MuJoCo releases the GIL,
so threads use several cores). The ego vehicle is tested separately in its own frame (it is rigid to the
sensor) in an ``MjData`` whose ego sits at the origin; results are cached per pattern and mount.

Transmissive geoms (``CompiledScene.geom_transmission`` > 0): the backend casts on its own copy of the
model whose geom groups it rewrites (opaque geoms in :data:`OPAQUE_GROUP`, transmissive ones in
:data:`TRANSMISSIVE_GROUP`, the ego group kept), and casts each column twice, once per group mask:
the first opaque hit and the first transmissive hit, exactly; the nearer is the first hit. Scenes
without transmissive geoms cast once on the compiled model, as before. Rays with origin offsets
(``SweepRays.origin_offset_sensor``) are cast one ``mj_multiRay`` per distinct origin of a column.

Mirrored rays (``cast_sweep(rays, mirror)``): the rays whose first hit is on a mirror geom are
reflected there (:func:`.rays.mirror_rays`); each starts at its own point, and MuJoCo casts rays from
one origin per call, so they are cast one ``mj_ray`` each (grouped by time slice, one ``mj_kinematics``
per slice, split over the threads), against the opaque geoms and then against the ego body in its own
frame (an ``MjData`` per thread whose ego sits at the origin).
"""

from __future__ import annotations

import copy
import dataclasses
import threading
from concurrent.futures import ThreadPoolExecutor

import mujoco
import numpy as np

from ..scene.core import EGO_BODY, EGO_GEOM_GROUP, CompiledScene
from . import meshes
from .origins import ego_frame_origins
from .poses import mocap_pos_quat
from .rays import (
    EgoDistanceCache,
    MirrorRays,
    RayHits,
    SweepHits,
    SweepRays,
    check_mirror,
    mirror_ego_candidates,
    mirror_ego_frame,
    mirror_fields,
    mirror_rays,
)

_EGO_CACHE = 8
OPAQUE_GROUP, TRANSMISSIVE_GROUP = 0, 1
"""Geom groups of the backend's model copy in a scene with transmissive geoms (the ego keeps its own)."""
assert EGO_GEOM_GROUP not in (OPAQUE_GROUP, TRANSMISSIVE_GROUP)


def _group_mask(*groups: int) -> np.ndarray:
    """The ``geomgroup`` argument of ``mj_multiRay`` selecting ``groups``."""
    mask = np.zeros(mujoco.mjNGROUP, dtype=np.uint8)
    mask[list(groups)] = 1
    return mask


def _regrouped(model: mujoco.MjModel, transmissive: np.ndarray) -> mujoco.MjModel:
    """A copy of ``model`` whose geoms outside the ego group sit in OPAQUE_GROUP or, where
    ``transmissive (ngeom,) bool``, in TRANSMISSIVE_GROUP (MuJoCo clamps groups to [0, mjNGROUP))."""
    m = copy.copy(model)
    group = np.clip(m.geom_group, 0, mujoco.mjNGROUP - 1)
    free = group != EGO_GEOM_GROUP
    m.geom_group[free] = OPAQUE_GROUP
    m.geom_group[free & transmissive] = TRANSMISSIVE_GROUP
    return m


class MujocoBackend:
    """``mj_multiRay`` ray caster; ``threads`` MjData copies cast column ranges in parallel."""

    name = "mujoco"

    def __init__(self, threads: int = 1) -> None:
        self.threads = max(1, int(threads))
        self._pool: ThreadPoolExecutor | None = None
        self._ego_cache = EgoDistanceCache(_EGO_CACHE)
        self._ego_datas: list[mujoco.MjData] = []
        self._ego_lock = threading.Lock()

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
            self._ego_datas = []

    def prepare(self, compiled: CompiledScene) -> None:
        m = compiled.model
        self.compiled = compiled
        trans = meshes.transmissive_geoms(m, compiled.geom_transmission)
        self.has_transmission = bool(trans.any())
        if self.has_transmission:
            m = _regrouped(m, trans)
        self.model = m
        self._datas = [mujoco.MjData(m) for _ in range(self.threads)]
        for d in self._datas:
            mujoco.mj_kinematics(m, d)
        self._is_ego = meshes.ego_geoms(m)
        self._ego_body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, EGO_BODY)
        self._no_ego_groups = np.ones(6, dtype=np.uint8)
        self._no_ego_groups[EGO_GEOM_GROUP] = 0
        self._ego_groups = _group_mask(EGO_GEOM_GROUP)
        if self.has_transmission:
            self._no_ego_groups = _group_mask(OPAQUE_GROUP)  # the opaque geoms only
            self._trans_groups = _group_mask(TRANSMISSIVE_GROUP)
        self._ego_cache.clear()
        self._ego_datas = []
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
        cutoff = float(max_range) if np.isfinite(max_range) else mujoco.mjMAXVAL
        _rays_from_points(self.model, self._datas[0], origins, dirs, None, cutoff, geom, dist, normal)
        return _finish(dist, geom, normal, max_range)

    # -- sweeps -------------------------------------------------------------------------------------
    def cast_sweep(self, rays: SweepRays, mirror: np.ndarray | None = None) -> SweepHits:
        mirror = check_mirror(mirror, self.compiled)
        C, M = rays.n_columns, rays.rays_per_column
        pos, quat = mocap_pos_quat(rays.poser.all(rays.slice_time))  # (S, n_mocap, 3), (S, n_mocap, 4)
        origins = np.ascontiguousarray(rays.T_world_from_sensor[:, :3, 3])
        per_ray = rays.origins_world
        vec = np.ascontiguousarray(rays.dirs_world, dtype=np.float64).reshape(C, 3 * M)
        masks = [self._no_ego_groups] + ([self._trans_groups] if self.has_transmission else [])
        out = [(np.empty((C, M)), np.empty((C, M), dtype=np.int32), np.empty((C, 3 * M))) for _ in masks]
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
                for mask, (dist, geom, normal) in zip(masks, out, strict=True):
                    if per_ray is None:
                        mujoco.mj_multiRay(
                            self.model, d, origins[k], vec[k], mask, 1, -1,
                            geom[k], dist[k], normal[k], M, cutoff,
                        )  # fmt: skip
                    else:
                        _rays_from_points(
                            self.model, d, per_ray[k], vec[k].reshape(M, 3), mask, cutoff,
                            geom[k], dist[k], normal[k].reshape(M, 3),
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
        ego_dist = (self.ego_distances(rays) if rays.ego_dist is None else rays.ego_dist).copy()
        hits = [_finish(r.ravel(), g.ravel(), n.reshape(-1, 3), rays.max_range) for r, g, n in out]
        # Ego-subtree geoms outside the ego group block like the ego body itself.
        opaque = hits[0]
        on_ego = opaque.hit & self._is_ego[np.maximum(opaque.geom, 0)]
        if on_ego.any():
            flat = ego_dist.reshape(-1)
            flat[on_ego] = np.minimum(flat[on_ego], opaque.dist[on_ego])
            opaque.dist[on_ego], opaque.geom[on_ego], opaque.normal[on_ego] = np.inf, -1, 0.0
        shaped = [(h.dist.reshape(C, M), h.geom.reshape(C, M), h.normal.reshape(C, M, 3)) for h in hits]
        if len(hits) == 1:
            result = SweepHits(*shaped[0], ego_dist)
        else:
            (d_b, g_b, n_b), (d_t, g_t, n_t) = shaped
            t = d_t < d_b
            first = (np.where(t, d_t, d_b), np.where(t, g_t, g_b), np.where(t[..., None], n_t, n_b))
            result = SweepHits(*first, ego_dist, d_b, g_b, n_b)
        if mirror is None:
            return result
        mirrored = mirror_rays(rays, result.dist, result.geom, result.normal, result.ego_dist, mirror)
        cast = self._cast_mirror(rays, mirrored, pos, quat, slices)
        return dataclasses.replace(result, **mirror_fields((C, M), mirrored, *cast))

    def _cast_mirror(
        self, rays: SweepRays, mirrored: MirrorRays, pos: np.ndarray, quat: np.ndarray, slices: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(dist (R,) from each reflected ray's start, inf: none; geom (R,) int32, -1: none; normal
        (R, 3) world frame) of ``mirrored``'s rays against the opaque geoms, each column's agents posed
        by its slice (``pos``/``quat`` (S, n_mocap, ·), ``slices (C,)``), limited to ``mirrored.limit``;
        rays that meet the ego first meet nothing."""
        n = mirrored.n
        dist, geom, normal = np.full(n, np.inf), np.full(n, -1, np.int32), np.zeros((n, 3))
        if n == 0:
            return dist, geom, normal
        sl = slices[mirrored.column]
        order = np.argsort(sl, kind="stable")
        start, dirs, limit = mirrored.start, mirrored.dirs, mirrored.limit
        has_ego = self._ego_body >= 0 and self.model.body_mocapid[self._ego_body] >= 0
        near = np.zeros(n, bool)
        o_e, d_e = np.zeros((n, 3)), np.zeros((n, 3))
        if has_ego:
            egos = self._ego_data_list()
            near = mirror_ego_candidates(rays, mirrored, limit, *self._ego_sphere)
            which = np.flatnonzero(near)
            o_e[which], d_e[which] = mirror_ego_frame(rays, mirrored, which)
        groups = self._no_ego_groups

        def work(a: int, b: int, d: mujoco.MjData, ego: mujoco.MjData | None) -> None:
            last = -1
            gid = np.empty(1, np.int32)
            nrm = np.empty(3)
            for i in order[a:b]:
                s = int(sl[i])
                if s != last:
                    d.mocap_pos[:] = pos[s]
                    d.mocap_quat[:] = quat[s]
                    mujoco.mj_kinematics(self.model, d)
                    last = s
                r = mujoco.mj_ray(self.model, d, start[i], dirs[i], groups, 1, -1, gid, nrm)
                far = limit[i]
                if 0 <= r <= far:
                    far = r
                    if self._is_ego[gid[0]]:  # ego-subtree geoms outside the ego group block it
                        continue
                    dist[i], geom[i], normal[i] = r, gid[0], nrm
                if ego is not None and near[i]:
                    r_e = mujoco.mj_ray(self.model, ego, o_e[i], d_e[i], self._ego_groups, 1, -1, gid, None)
                    if 0 <= r_e <= far:
                        dist[i], geom[i], normal[i] = np.inf, -1, 0.0

        datas = self._datas if rays.worker is None else [self._datas[rays.worker % len(self._datas)]]
        egos = egos if has_ego else [None] * len(self._datas)
        egos = egos if rays.worker is None else [egos[rays.worker % len(egos)]]
        parts = len(datas) if self._pool is not None and rays.worker is None and n > 1 else 1
        bounds = np.linspace(0, n, parts + 1).astype(int)
        if parts == 1:
            work(0, n, datas[0], egos[0])
        else:
            futures = [
                self._pool.submit(work, int(a), int(b), d, e)
                for a, b, d, e in zip(bounds[:-1], bounds[1:], datas, egos, strict=True)
            ]
            for f in futures:
                f.result()
        return dist, geom, normal

    def _ego_data_list(self) -> list[mujoco.MjData]:
        """One ``MjData`` per thread whose ego body sits at the origin (made on first use)."""
        with self._ego_lock:
            if len(self._ego_datas) != len(self._datas):
                mid = int(self.model.body_mocapid[self._ego_body])
                datas = []
                for _ in self._datas:
                    d = mujoco.MjData(self.model)
                    d.mocap_pos[mid] = 0.0
                    d.mocap_quat[mid] = (1.0, 0.0, 0.0, 0.0)
                    mujoco.mj_kinematics(self.model, d)
                    datas.append(d)
                ego = np.flatnonzero(self._is_ego)
                centre = datas[0].geom_xpos[ego].mean(axis=0) if ego.size else np.zeros(3)
                reach = np.linalg.norm(datas[0].geom_xpos[ego] - centre, axis=1) + self.model.geom_rbound[ego]
                self._ego_sphere = (centre, float(reach.max(initial=0.0)))  # around every ego geom, ego frame
                self._ego_datas = datas
            return self._ego_datas

    def ego_distances(self, rays: SweepRays) -> np.ndarray:
        """(C, M) distance from each ray's origin to the ego body along the ray (inf if never), cached."""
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
            o_e = ego_frame_origins(T, rays.origin_offset_sensor, C * M)
            _rays_from_points(self.model, d, o_e, vec, self._ego_groups, mujoco.mjMAXVAL, g, r, None)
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


def _rays_from_points(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    origins: np.ndarray,
    dirs: np.ndarray,
    groups: np.ndarray | None,
    cutoff: float,
    geom: np.ndarray,
    dist: np.ndarray,
    normal: np.ndarray | None,
) -> None:
    """``mj_multiRay`` of rays ``origins (n, 3)`` + t · ``dirs (n, 3)`` (float64, world frame), one call
    per distinct origin (a row repeated n times costs one call), into ``geom (n,) int32``, ``dist (n,)``
    and ``normal (n, 3)`` (or None) as MuJoCo writes them (-1 for misses)."""
    origins = np.asarray(origins, dtype=np.float64)
    dirs = np.ascontiguousarray(dirs, dtype=np.float64)
    if origins.shape[0] and (origins == origins[0]).all():  # one origin: one call, no sorting
        order, bounds, uniq = np.arange(origins.shape[0]), np.array([0, origins.shape[0]]), origins[:1]
    else:
        uniq, inverse = np.unique(origins, axis=0, return_inverse=True)
        order = np.argsort(inverse.reshape(-1), kind="stable")
        bounds = np.searchsorted(inverse.reshape(-1)[order], np.arange(len(uniq) + 1))
    for u in range(len(uniq)):
        idx = order[bounds[u] : bounds[u + 1]]
        g = np.empty(len(idx), np.int32)
        r = np.empty(len(idx))
        nrm = None if normal is None else np.empty(3 * len(idx))
        mujoco.mj_multiRay(
            model, data, uniq[u].copy(), dirs[idx].ravel(), groups, 1, -1, g, r, nrm, len(idx), cutoff
        )
        geom[idx], dist[idx] = g, r
        if normal is not None:
            normal[idx] = nrm.reshape(-1, 3)
