"""The fast backend: Embree (embreex) on the triangulated scene, geom ids kept per triangle.

Nothing is rebuilt or re-posed while a sweep runs. The static geoms, and the agents whose trajectory is
static (parked), form one world-frame Embree scene built once. Every moving agent keeps its triangles in
its own body frame, all of them in one "movers" scene where each body sits in its own cell of a grid;
a ray that may reach a body (culled with the body's bounding sphere, per block of columns, then per
column, then per ray) is brought into the body's frame at its column's time, clipped to the sphere and
shifted into the body's cell, so one trace call serves every body. The ego vehicle is rigid to the
sensor: its scene lives in the ego frame and its distances are cached per pattern and mount (and bound
the static trace: nothing beyond the ego's roof is traced). embreex releases the GIL while tracing, so
threads trace chunks of rays in parallel.
"""

from __future__ import annotations

import math
from concurrent.futures import ThreadPoolExecutor

import mujoco
import numpy as np

from ..scene.core import EGO_BODY, CompiledScene, StaticTrajectory
from . import kernels
from .errors import BackendUnavailable
from .meshes import SceneMeshes, TriMesh, sealed_in_boxes, static_boxes, triangulate
from .poses import poser_of
from .rays import BLOCK, EgoDistanceCache, RayHits, SweepHits, SweepRays

try:
    from embreex import rtcore as _rtc
    from embreex import rtcore_scene as _rtcs
    from embreex.mesh_construction import TriangleMesh as _EmbreeTriangles

    HAVE_EMBREE = True
except ImportError:  # pragma: no cover - exercised only where embreex is missing
    HAVE_EMBREE = False

_EGO_CACHE = 8
_TOL = 1e-6  # rad, slack of the angular culling tests
_MIN_CHUNK = 4096  # rays per thread below which one thread traces alone
_FAR = np.float32(1e30)


_DEVICE = None


def _shared_device():
    """One Embree device per process: embreex makes a new device per scene otherwise, and a process
    that creates about a thousand of them crashes (seen with embreex 4.4 in long generator runs)."""
    global _DEVICE
    if _DEVICE is None:
        _DEVICE = _rtc.EmbreeDevice()
    return _DEVICE


class EmbreeMesh:
    """One Embree scene over a :class:`TriMesh`; :meth:`trace` returns (dist, geom, normal)."""

    def __init__(self, mesh: TriMesh, robust: bool = False) -> None:
        """Build the BVH now. ``robust`` is Embree's watertight-but-slower traversal (embreex's default);
        off here: 20 % faster on the urban scene with identical hits on every preset's sweep."""
        self.mesh = mesh
        self.tri_geom = np.ascontiguousarray(mesh.tri_geom, dtype=np.int32)
        self._geom_of_prim = np.append(self.tri_geom, np.int32(-1))  # primID -1 (miss) -> geom -1
        self.empty = mesh.n_triangles == 0
        if not self.empty:
            self.scene = _rtcs.EmbreeScene(device=_shared_device(), robust=robust)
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
        """(dist (n,) float32 with inf misses, geom (n,) int32 with -1 misses, normal (n, 3) float32 not
        normalised and undefined on misses) of rays ``org``/``dirs`` (n, 3) given in this mesh's frame,
        hits limited to ``tfar`` (scalar or (n,))."""
        n = org.shape[0]
        if self.empty or n == 0:
            return np.full(n, np.inf, np.float32), np.full(n, -1, np.int32), np.zeros((n, 3), np.float32)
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
        tf[prim < 0] = np.inf
        return tf, np.take(self._geom_of_prim, prim), ng  # np.take: faster than fancy indexing here


def _unit(v: np.ndarray) -> np.ndarray:
    """Rows of ``v`` (..., 3) scaled to unit length, float32 (zero rows stay zero)."""
    v = v.astype(np.float32, copy=False)
    n = np.sqrt(v[..., 0] * v[..., 0] + v[..., 1] * v[..., 1] + v[..., 2] * v[..., 2])[..., None]
    return np.divide(v, n, out=np.zeros(v.shape, np.float32), where=n > 0)


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1] + a[..., 2] * b[..., 2]


def _rows_times(R: np.ndarray, v: np.ndarray, transpose: bool = False) -> np.ndarray:
    """(n, 3) rows ``R[i][:, :3] @ v[i]`` (or ``R[i][:, :3].T @ v[i]``) for ``R (n, 3, >=3)``, ``v (n, 3)``.

    Summed as (x·a + y·b) + z·c per output component, one contiguous-output 1-D pass per component:
    the same arithmetic as broadcasting over (n, 3) slices, several times faster for small inner sizes.
    """
    out = np.empty((v.shape[0], 3), np.result_type(R.dtype, v.dtype))
    x, y, z = v[:, 0], v[:, 1], v[:, 2]
    for c in range(3):
        if transpose:
            np.add(R[:, 0, c] * x + R[:, 1, c] * y, R[:, 2, c] * z, out=out[:, c])
        else:
            np.add(R[:, c, 0] * x + R[:, c, 1] * y, R[:, c, 2] * z, out=out[:, c])
    return out


def _wrap(a: np.ndarray) -> np.ndarray:
    return (a + math.pi) % (2 * math.pi) - math.pi


def _norm(v: np.ndarray) -> np.ndarray:
    return np.sqrt(_dot(v, v))


def _rotation_angle(Ra: np.ndarray, Rb: np.ndarray) -> np.ndarray:
    """(...) angle (rad) of the rotation between (..., 3, 3) rotations ``Ra`` and ``Rb``."""
    tr = np.einsum("...ij,...ij->...", Ra, Rb)
    return np.arccos(np.clip((tr - 1.0) / 2.0, -1.0, 1.0))


def _knots(rays: SweepRays):  # type: ignore[no-untyped-def]
    """Where moving bodies are posed, for the columns of ``rays``: returns (first, last) column of each
    culling block (local to the chunk), the knot indices (ka, kb) bounding each block, each column's
    block and interpolation weight w, and the knot times.

    With few time slices (at most one per :data:`BLOCK` columns) blocks are the slices and the knots
    their exact times (w = 0). Otherwise knots sit every BLOCK columns of the whole sweep and a
    column's body pose is the linear interpolation of the knot poses at its time: for a body at speed v
    turning on radius ρ the position error is at most (v·Δt)²/(8ρ) with Δt ≤ BLOCK columns (0.006 mm
    at 15 m/s, ρ = 10 m, Δt = 1.6 ms), rotations likewise ((ω·Δt)²/8). Knots do not depend on how
    the sweep is chunked across threads."""
    cs = rays.column_slice
    C_all = cs.shape[0]
    k0, k1 = rays.columns
    S = rays.slice_time.shape[0]
    if S <= -(-C_all // BLOCK) + 1:
        first_all = np.searchsorted(cs, np.arange(S))
        last_all = np.append(first_all[1:], C_all) - 1
        keep = (last_all >= k0) & (first_all < k1)
        first = np.maximum(first_all[keep], k0) - k0
        last = np.minimum(last_all[keep], k1 - 1) - k0
        ka = np.flatnonzero(keep)
        col_block = np.searchsorted(first, np.arange(k1 - k0), "right") - 1
        return (
            first,
            last,
            np.arange(ka.size),
            np.arange(ka.size),
            col_block,
            np.zeros(k1 - k0),
            rays.slice_time[ka],
        )
    t_col = rays.slice_time[cs]
    b0, b1 = k0 // BLOCK, -(-k1 // BLOCK)
    starts = np.arange(b0, b1) * BLOCK
    first = np.maximum(starts, k0) - k0
    last = np.minimum(starts + BLOCK, k1) - 1 - k0
    knot_cols = np.minimum(np.arange(b0, b1 + 1) * BLOCK, C_all - 1)
    times = t_col[knot_cols]
    cols = np.arange(k0, k1)
    col_block = cols // BLOCK - b0
    ta, tb = times[col_block], times[col_block + 1]
    span = tb - ta
    w = np.divide(t_col[cols] - ta, span, out=np.zeros(cols.shape[0]), where=span > 0)
    nb = b1 - b0
    return first, last, np.arange(nb), np.arange(1, nb + 1), col_block, w, times


def _cone_test(
    p: np.ndarray,
    radius: np.ndarray,
    az_mid: np.ndarray | float,
    az_half: np.ndarray | float,
    turn: np.ndarray | float,
    rays: SweepRays,
    details: bool = False,
):  # type: ignore[no-untyped-def]
    """Whether a sphere (centre ``p (..., 3)`` in the sensor frame, ``radius (...)``) may meet rays of
    azimuth ``az_mid ± az_half`` (plus the rays' offsets) and any of the rays' elevations, the sphere's
    angular radius grown by ``turn`` (sensor rotation not accounted for). With ``details``, also
    returns (elevation, azimuth, angular radius, azimuth half-width, inside) of each sphere."""
    rng = _norm(p)
    inside = rng <= radius
    safe = np.maximum(rng, 1e-9)
    beta = np.arcsin(np.clip(radius / safe, 0.0, 1.0)) + turn
    elev = np.arcsin(np.clip(p[..., 2] / safe, -1.0, 1.0))
    alpha = np.arctan2(p[..., 1], p[..., 0])
    pole = np.abs(elev) + beta >= math.pi / 2 - 1e-9
    half_w = np.where(
        pole,
        math.pi,
        np.arcsin(np.clip(np.sin(np.minimum(beta, math.pi / 2)) / np.maximum(np.cos(elev), 1e-9), 0, 1)),
    )
    off, el = rays.ray_azimuth_offset, rays.ray_elevation
    off_mid, off_half = 0.5 * (off.max() + off.min()), 0.5 * (off.max() - off.min())
    d_az = _wrap(az_mid + off_mid - alpha)
    cand = (rng - radius < rays.max_range) & (
        inside
        | (
            (np.abs(d_az) <= half_w + az_half + off_half + _TOL)
            & (el.max() >= elev - beta - _TOL)
            & (el.min() <= elev + beta + _TOL)
        )
    )
    if details:
        return cand, (elev, alpha, beta, half_w, inside)
    return cand


class EmbreeBackend:
    """Embree ray caster over :func:`~tolid_sim.lidar.meshes.triangulate` of the scene."""

    name = "embree"

    def __init__(self, threads: int = 1) -> None:
        if not HAVE_EMBREE:
            raise BackendUnavailable(
                "LiDAR backend 'embree' needs the embreex package (pip install embreex); use backend 'mujoco'"
            )
        self._pool: ThreadPoolExecutor | None = None
        self.set_threads(threads)
        self._ego_cache = EgoDistanceCache(_EGO_CACHE)

    def set_threads(self, threads: int) -> None:
        """Trace with ``threads`` threads from now on (embreex releases the GIL while tracing)."""
        if self._pool is not None:
            self._pool.shutdown(wait=True)
        self.threads = max(1, int(threads))
        self._pool = (
            ThreadPoolExecutor(self.threads, thread_name_prefix="embree") if self.threads > 1 else None
        )

    def prepare(self, compiled: CompiledScene) -> None:
        self.compiled = compiled
        self.meshes: SceneMeshes = triangulate(compiled.model)
        poser = poser_of(compiled)
        # Mocap bodies that never move (parked agents: static trajectories) join the static scene.
        static_parts = [self.meshes.static]
        movers = []
        for g in self.meshes.groups:
            traj = poser.trajectory[g.mocap_id]
            if traj is None or isinstance(traj, StaticTrajectory):
                static_parts.append(g.mesh.transformed(poser.pose(g.mocap_id, np.zeros(1))[0]))
            else:
                movers.append(g)
        static = TriMesh.concat(static_parts)
        # Triangles sealed inside static boxes (the terrain under the road slabs) can never be hit
        # first: left out of the BVH, which makes every ray cheaper (rays over the road no longer
        # also test the terrain 5 cm below it).
        data = mujoco.MjData(compiled.model)
        mujoco.mj_kinematics(compiled.model, data)
        open_ = ~sealed_in_boxes(static, static_boxes(compiled.model, data))
        self.n_sealed = int(static.n_triangles - np.count_nonzero(open_))
        self._static = EmbreeMesh(TriMesh(static.vertices, static.faces[open_], static.tri_geom[open_]))
        self._movers = movers
        self._group_mocap = np.array([g.mocap_id for g in movers], dtype=np.int64)
        self._group_body = np.array([g.body_id for g in movers], dtype=np.int64)
        self._group_centre = np.array([g.centre for g in movers], dtype=np.float64).reshape(-1, 3)
        self._group_radius = np.array([g.radius for g in movers], dtype=np.float64) * (1 + 1e-6) + 1e-6
        # All movers in one scene, each centred in its own cell of a grid spaced wider than two
        # diameters: a ray clipped to its body's bounding sphere can never reach another cell.
        G = len(movers)
        side = max(1, math.ceil(G ** (1 / 3) - 1e-9))
        spacing = 4.0 * float(self._group_radius.max(initial=1.0)) + 1.0
        ijk = np.stack(np.unravel_index(np.arange(G), (side, side, side)), axis=1).astype(np.float64)
        self._cell = (ijk - (side - 1) / 2) * spacing  # (G, 3) cell centres
        parts = [
            TriMesh(g.mesh.vertices - g.centre + self._cell[i], g.mesh.faces, g.mesh.tri_geom)
            for i, g in enumerate(movers)
        ]
        self._mover_scene = EmbreeMesh(TriMesh.concat(parts))
        self._ego = EmbreeMesh(self.meshes.ego)
        self._ego_body = mujoco.mj_name2id(compiled.model, mujoco.mjtObj.mjOBJ_BODY, EGO_BODY)
        self._ego_cache.clear()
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
        dist = dist.astype(np.float64)
        normal = _unit(ng)
        for g in range(len(self._movers)):  # each mover at its pose in ``data``, clipped to its sphere
            T = self._body_T[self._group_body[g]]
            R, t = T[:3, :3], T[:3, 3]
            oc = (origins - t) @ R - self._group_centre[g]  # body frame, relative to the sphere centre
            d_l = dirs @ R
            b = _dot(oc, d_l)
            disc = b * b - (_dot(oc, oc) - self._group_radius[g] ** 2)
            root = np.sqrt(np.maximum(disc, 0.0))
            t0 = np.maximum(-b - root, 0.0)
            limit = np.minimum(np.minimum(dist, max_range) - t0, 2 * root + 1e-3)
            idx = np.flatnonzero((disc >= 0) & (limit > 0))
            if idx.size == 0:
                continue
            org = oc[idx] + t0[idx, None] * d_l[idx] + self._cell[g]
            d_h, g_h, n_h = self._mover_scene.trace(org, d_l[idx], limit[idx], self._pool)
            hit = np.flatnonzero(g_h >= 0)
            sel = idx[hit]
            dist[sel], geom[sel] = t0[sel] + d_h[hit], g_h[hit]
            normal[sel] = _unit(n_h[hit].astype(np.float64) @ R.T)
        if self._ego_body >= 0 and not self._ego.empty:
            T = self._body_T[self._ego_body]
            R = T[:3, :3]
            d_l, g_l, n_l = self._ego.trace((origins - T[:3, 3]) @ R, dirs @ R, np.minimum(dist, max_range))
            sel = np.flatnonzero(g_l >= 0)
            dist[sel], geom[sel] = d_l[sel], g_l[sel]
            normal[sel] = _unit(n_l[sel].astype(np.float64) @ R.T)
        normal[geom < 0] = 0.0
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
        pool = self._pool if rays.worker is None else None
        ego = self.ego_distances(rays) if rays.ego_dist is None else rays.ego_dist
        # A ray that meets the ego first returns nothing: nothing beyond the ego needs tracing.
        tfar = np.minimum(ego.reshape(-1), np.float32(rays.max_range))
        dist, geom, ng = self._static.trace(origins, dirs_w, tfar, pool)
        if self._movers:
            self._cast_groups(rays, dist, geom, ng, pool)
        return SweepHits(dist.reshape(C, M), geom.reshape(C, M), ng.reshape(C, M, 3), ego)

    def _cast_groups(
        self,
        rays: SweepRays,
        dist: np.ndarray,
        geom: np.ndarray,
        ng: np.ndarray,
        pool: ThreadPoolExecutor | None,
    ) -> None:
        """Trace the rays that may meet a moving body in the body's frame; keep hits nearer than
        ``dist`` (``dist``, ``geom`` and the world-frame normals ``ng`` are updated in place).

        Body poses are evaluated at knots and interpolated linearly in between (see :func:`_knots`).
        Culling, all conservative: (1) per block of columns, each body's bounding sphere grown by its
        own and the sensor's motion within the block against the block's azimuth/elevation window;
        (2) per column of a surviving block, the sphere at the column's time; (3) per ray, the
        elevation window, then the exact ray-sphere test. Surviving rays are clipped to the sphere
        and traced together in the movers' scene.
        """
        M = rays.rays_per_column
        T_s = rays.T_world_from_sensor
        o_s, R_s = T_s[:, :3, 3], T_s[:, :3, :3]
        first, last, ka, kb, col_block, w, times = _knots(rays)
        P = rays.poser.pose_interp(self._group_mocap, times)  # (K, G, 3, 4)
        centres = np.matmul(P[..., :3], self._group_centre[None, :, :, None])[..., 0] + P[..., 3]  # (K, G, 3)
        # (1) blocks.
        cA, cB = centres[ka], centres[kb]
        cm = 0.5 * (cA + cB)
        grow = 0.5 * _norm(cB - cA) + 1e-4
        mc = (first + last) // 2
        s_grow = np.maximum.reduceat(_norm(o_s - o_s[mc][col_block]), first)
        turn = np.maximum.reduceat(_rotation_angle(R_s[mc][col_block], R_s), first)
        p = np.matmul(cm - o_s[mc][:, None, :], R_s[mc])  # (nb, G, 3) in the middle column's frame
        az0, az1 = rays.column_azimuth[first], rays.column_azimuth[last]
        radius = self._group_radius[None, :] + grow + s_grow[:, None]
        cand = _cone_test(
            p, radius, 0.5 * (az0 + az1)[:, None], 0.5 * np.abs(az0 - az1)[:, None], turn[:, None], rays
        )
        gb, bb = np.nonzero(cand.T)
        if gb.size == 0:
            return
        # (2) columns of the surviving blocks.
        width = int((last - first).max()) + 1  # BLOCK, or the longest time slice
        k_idx = (first[bb][:, None] + np.arange(width)[None, :]).ravel()
        g_idx = np.repeat(gb, width)
        inb = k_idx <= np.repeat(last[bb], width)
        if not inb.all():
            k_idx, g_idx = k_idx[inb], g_idx[inb]
        wk = w[k_idx][:, None, None]
        G = P.shape[1]
        flat = P.reshape(-1, 3, 4)
        Pa = np.take(flat, ka[col_block[k_idx]] * G + g_idx, axis=0)
        Pb = np.take(flat, kb[col_block[k_idx]] * G + g_idx, axis=0)
        Pk = Pa + wk * (Pb - Pa)  # (n, 3, 4) body pose at the column's time
        cl = np.take(self._group_centre, g_idx, axis=0)
        c_w = _rows_times(Pk, cl) + Pk[:, :, 3]  # Pk[:, :, :3] @ cl + t
        rel = c_w - np.take(o_s, k_idx, axis=0)
        Rk = np.take(R_s, k_idx, axis=0)
        p = _rows_times(Rk, rel, transpose=True)  # R^T rel
        r = self._group_radius[g_idx]
        keep, (elev, alpha, beta, half_w, inside) = _cone_test(
            p, r, rays.column_azimuth[k_idx], 0.0, 0.0, rays, details=True
        )
        sel = np.flatnonzero(keep)
        if sel.size == 0:
            return
        g_idx, k_idx, Pk = g_idx[sel], k_idx[sel], Pk[sel]
        elev, alpha, beta, half_w, inside = elev[sel], alpha[sel], beta[sel], half_w[sel], inside[sel]
        # A ray whose static hit is nearer than the sphere's nearest point cannot keep a body hit (its
        # clipped length below would be <= 0): per (column, body), the static distance under which
        # rays are dropped before any body-frame maths, with a wide margin over rounding errors.
        near = _norm(np.take(p, sel, axis=0)) - r[sel]
        near = near - (1e-3 + 1e-4 * np.abs(near))
        # (3) rays of those columns inside the elevation window (contiguous in sorted elevation),
        # brought into the body frame and clipped to the sphere in one compiled pass.
        el = rays.ray_elevation
        order = np.argsort(el, kind="stable")
        el_sorted = el[order]
        lo = np.where(inside, 0, np.searchsorted(el_sorted, elev - beta - _TOL, "left"))
        hi = np.where(inside, M, np.searchsorted(el_sorted, elev + beta + _TOL, "right"))
        off = rays.ray_azimuth_offset
        P_sel = np.ascontiguousarray(Pk)
        org, d_l, limit, ray, pair, t0 = kernels.mover_rays(
            lo,
            hi,
            order,
            k_idx,
            np.ascontiguousarray(g_idx),
            P_sel,
            near,
            inside,
            alpha,
            half_w,
            rays.column_azimuth,
            off,
            bool(off.max() - off.min() > 0),  # rays of a column differ in azimuth: per-ray window
            dist,
            rays.dirs_world.reshape(-1, 3),
            np.ascontiguousarray(o_s),
            self._group_centre,
            self._group_radius,
            self._cell,
        )
        if ray.size == 0:
            return
        d_h, g_h, n_h = self._mover_scene.trace(org, d_l, limit, pool)
        kernels.merge_mover_hits(dist, geom, ng, ray, pair, t0, d_h, g_h, n_h, P_sel)

    def ego_distances(self, rays: SweepRays) -> np.ndarray:
        """(C, M) distance from the sensor to the ego body along each ray (inf if never), cached."""
        cached = self._ego_cache.get(rays)
        if cached is not None:
            return cached
        T = rays.T_ego_from_sensor
        d_e = rays.dirs_sensor.reshape(-1, 3) @ T[:3, :3].T
        o_e = np.broadcast_to(T[:3, 3], d_e.shape)
        dist, _, _ = self._ego.trace(o_e, d_e, np.inf, self._pool)
        return self._ego_cache.put(rays, dist)

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=False)
            self._pool = None
