"""The data exchanged with ray-casting backends: ray hits and one sweep's rays, column by column."""

from __future__ import annotations

import math
from collections import OrderedDict
from collections.abc import Hashable
from dataclasses import dataclass
from functools import cached_property
from typing import Protocol, runtime_checkable

import mujoco
import numpy as np

from ..scene.core import CompiledScene
from .errors import LidarError
from .jit import njit
from .kernels import world_directions
from .origins import largest_norm, world_origins
from .poses import MocapPoser


@dataclass(frozen=True)
class RayHits:
    """First hits of R rays (world frame): ``dist (R,) float64`` metres along the unit ray (``inf`` on a
    miss), ``geom (R,) int32`` geom id (-1 on a miss), ``normal (R, 3) float32`` unit surface normal
    (zeros on a miss)."""

    dist: np.ndarray
    geom: np.ndarray
    normal: np.ndarray

    @property
    def hit(self) -> np.ndarray:
        return self.geom >= 0


@dataclass(frozen=True)
class SweepRays:
    """One sweep's rays: C columns of M rays, column k cast from its own sensor pose.

    ``T_world_from_sensor (C, 4, 4)``: sensor pose at each column's firing time.
    ``dirs_sensor (C, M, 3)`` float32 unit directions; :attr:`dirs_world` the same in the world frame
    (computed on first use, by the thread that casts the rays).
    ``column_azimuth (C,)``, ``ray_azimuth_offset (M,)``, ``ray_elevation (M,)``: the same directions
    as angles in the sensor frame (ray (k, m) has azimuth column_azimuth[k] + ray_azimuth_offset[m]);
    backends use them to cull moving bodies.
    ``column_slice (C,) int``: index of the time slice whose agent poses column k sees;
    ``slice_time (S,)``: the instant (scene clock, s) of each slice's agent poses, evaluated by
    ``poser`` (:class:`~tolid_sim.lidar.poses.MocapPoser`).
    ``T_ego_from_sensor (4, 4)``: the mount; the ego body is rigid to the sensor and is tested in the
    sensor's own frame, so its result depends only on ``key`` (a hashable of pattern and mount).
    ``max_range``: hits farther than this (m) are reported as misses.
    ``origin_offset_sensor (C, M, 3)`` float32 or None: where ray (k, m) starts, in column k's sensor
    frame (m): it is cast from ``T_world_from_sensor[k] @ (origin_offset_sensor[k, m], 1)``
    (:attr:`origins_world`), also against the ego (``T_ego_from_sensor @ (offset, 1)``). None: every
    ray starts at the sensor origin (the fast path). ``key`` must then also identify the offsets
    (they are part of the pattern), since the ego distances are cached by it.

    A sweep may be cast in chunks of columns (one per thread): then the per-column arrays above hold
    the chunk's columns only, ``columns`` is the chunk's [first, last) range among all the sweep's
    columns (``column_slice`` always covers all of them), ``ego_dist (C_chunk, M)`` the precomputed
    ego distances, ``origin_offset_sensor`` the chunk's columns too, and ``worker`` the index of the
    calling thread (backends then use no threads of their own, and worker-private state such as an
    ``MjData``).
    """

    T_world_from_sensor: np.ndarray
    dirs_sensor: np.ndarray
    column_azimuth: np.ndarray
    ray_azimuth_offset: np.ndarray
    ray_elevation: np.ndarray
    column_slice: np.ndarray
    slice_time: np.ndarray
    poser: MocapPoser
    T_ego_from_sensor: np.ndarray
    max_range: float
    key: Hashable
    columns: tuple[int, int] | None = None
    ego_dist: np.ndarray | None = None
    worker: int | None = None
    origin_offset_sensor: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.columns is None:
            object.__setattr__(self, "columns", (0, int(self.dirs_sensor.shape[0])))
        off = self.origin_offset_sensor
        if off is not None and np.shape(off) != np.shape(self.dirs_sensor):
            want = np.shape(self.dirs_sensor)
            raise ValueError(
                f"origin_offset_sensor has shape {np.shape(off)}; it must be {want} (dirs_sensor's)"
            )

    @cached_property
    def origins_world(self) -> np.ndarray | None:
        """(C, M, 3) float64 world-frame start of every ray (``T_world_from_sensor[k] @ (offset, 1)``),
        or None without origin offsets."""
        if self.origin_offset_sensor is None:
            return None
        return world_origins(
            np.ascontiguousarray(self.origin_offset_sensor, dtype=np.float32),
            np.ascontiguousarray(self.T_world_from_sensor, dtype=np.float64),
        )

    @cached_property
    def origin_reach(self) -> float:
        """Largest distance (m) of a ray's origin from its column's sensor origin (0 without offsets)."""
        off = self.origin_offset_sensor
        return 0.0 if off is None else float(largest_norm(np.ascontiguousarray(off, dtype=np.float32)))

    @cached_property
    def dirs_world(self) -> np.ndarray:
        """(C, M, 3) float32 unit directions in the world frame, each column rotated by its pose."""
        return world_directions(
            np.ascontiguousarray(self.dirs_sensor, dtype=np.float32),
            np.ascontiguousarray(self.T_world_from_sensor),
        )

    @property
    def n_columns(self) -> int:
        return int(self.dirs_sensor.shape[0])

    @property
    def rays_per_column(self) -> int:
        return int(self.dirs_sensor.shape[1])


@dataclass(frozen=True)
class SweepHits:
    """Per-ray results of a sweep, shaped (C, M): the first hit on anything but the ego
    (``dist`` float32 or float64 with ``inf`` misses, ``geom`` int32 with -1 misses, and ``normal``
    (C, M, 3) float32 world-frame surface normal, *not necessarily unit length*, zero on misses) and
    ``ego_dist``, the distance at which the ray meets the ego vehicle's own body (``inf`` if never).

    Behind transmissive surfaces (``CompiledScene.geom_transmission`` > 0: glass, foliage): ``dist_behind``,
    ``geom_behind`` and ``normal_behind`` (same shapes) hold each ray's first hit on an *opaque* geom
    (transmission 0); where the first hit is opaque (or a miss) they equal ``dist``/``geom``/``normal``.
    All three are None when the scene has no transmissive geom. Only one transmissive layer is seen:
    ``dist`` is the first hit overall, ``dist_behind`` the first opaque one, and any further
    transmissive surface between them is skipped. The ego body is opaque whatever its transmission:
    where ``ego_dist`` <= ``dist`` (or <= ``dist_behind``) the ray (or what it meets behind the
    transmissive hit) ends on the ego, and the hit fields there are not meaningful (Embree reports
    nothing beyond the ego, MuJoCo may).

    Mirrored rays (``cast_sweep(rays, mirror)``, :func:`mirror_rays`): where the first hit (``geom``, in
    front of the ego) is on a mirror geom (``mirror[geom]``: a wet road), the ray reflected there about
    the surface normal is cast against the opaque geoms; ``dist_mirror`` (float32) is the total path
    d1 + d2 from the ray's origin to what the reflected ray meets (``inf`` where the first hit is no
    mirror, or the reflected ray meets nothing within ``max_range`` of total path, or meets the ego),
    ``geom_mirror`` (int32, -1 there), ``normal_mirror`` (C, M, 3) float32 its *unit* world normal
    facing the reflected ray (zero there) and ``cos_mirror`` (float32) |cos| of the reflected ray's
    incidence on it (0 there). All four are None when no ``mirror`` was given."""

    dist: np.ndarray
    geom: np.ndarray
    normal: np.ndarray
    ego_dist: np.ndarray
    dist_behind: np.ndarray | None = None
    geom_behind: np.ndarray | None = None
    normal_behind: np.ndarray | None = None
    dist_mirror: np.ndarray | None = None
    geom_mirror: np.ndarray | None = None
    normal_mirror: np.ndarray | None = None
    cos_mirror: np.ndarray | None = None


MIRROR_LIFT_M = 1e-3
"""Height (m) above a mirror surface at which its reflected ray starts, so that it cannot meet that
surface again: 100x the float32 rounding of an Embree hit point 100 m from the world origin
(2^-24 · 100 m = 6e-6 m, plus Embree's own intersection error of a few ulp)."""
MIRROR_START_MAX_M = 0.5
"""Longest stretch (m) of the reflected ray skipped to reach :data:`MIRROR_LIFT_M` (grazing beams:
at 0.5 m the beam meets the road at under 0.12 deg, farther than any preset's range from a 1.7 m mount)."""


@dataclass(frozen=True)
class MirrorRays:
    """The reflected rays of a sweep's (or chunk's) first hits on mirror geoms, R of them.

    ``index (R,) int64``: the ray in the flat (C·M) grid; ``column (R,) int64``: its column (local to
    the chunk); ``start (R, 3) float64``: where the reflected ray starts (world frame): the hit point
    p = o + d1·d moved s along the reflected direction (s = :data:`MIRROR_LIFT_M` / (d'·n̂), at most
    :data:`MIRROR_START_MAX_M`); ``dirs (R, 3) float64`` the unit reflected direction
    d' = d − 2 (d·n̂) n̂ (n̂ the unit normal facing the incoming ray); ``lead (R,) float64`` the path
    d1 + s already travelled at ``start``; ``limit (R,) float64`` the farthest the reflected ray may
    travel from ``start`` (``max_range`` − ``lead``, > 0)."""

    index: np.ndarray
    column: np.ndarray
    start: np.ndarray
    dirs: np.ndarray
    lead: np.ndarray
    limit: np.ndarray

    @property
    def n(self) -> int:
        return int(self.index.shape[0])


def check_mirror(mirror: np.ndarray | None, compiled: CompiledScene) -> np.ndarray | None:
    """``mirror`` as a (ngeom,) bool array (None stays None); raises :class:`LidarError` if it is not
    one boolean per geom of ``compiled``."""
    if mirror is None:
        return None
    a = np.asarray(mirror)
    G = int(compiled.model.ngeom)
    if a.dtype != np.bool_ or a.shape != (G,):
        raise LidarError(
            f"mirror must be a ({G},) bool array (one flag per geom of the compiled scene); "
            f"got {a.dtype} of shape {a.shape}"
        )
    return a


def mirror_rays(
    rays: SweepRays,
    dist: np.ndarray,
    geom: np.ndarray,
    normal: np.ndarray,
    ego_dist: np.ndarray,
    mirror: np.ndarray,
) -> MirrorRays:
    """The reflected rays of the first hits (``dist``, ``geom``, ``normal``: (C, M) or flat, as
    :class:`SweepHits` holds them) that lie on a ``mirror`` geom in front of the ego (``dist`` <
    ``ego_dist``) and leave room within ``rays.max_range``; see :class:`MirrorRays`."""
    per_ray = rays.origins_world is not None
    origins = (
        rays.origins_world.reshape(-1, 3)
        if per_ray
        else np.ascontiguousarray(rays.T_world_from_sensor[:, :3, 3])
    )
    idx, start, refl, lead, limit = _reflect(
        np.ascontiguousarray(dist).reshape(-1),
        np.ascontiguousarray(geom, dtype=np.int32).reshape(-1),
        np.ascontiguousarray(normal, dtype=np.float32).reshape(-1, 3),
        np.ascontiguousarray(ego_dist).reshape(-1),
        mirror,
        rays.dirs_world.reshape(-1, 3),
        np.ascontiguousarray(origins, dtype=np.float64),
        per_ray,
        rays.rays_per_column,
        float(rays.max_range),
    )
    return MirrorRays(idx, idx // rays.rays_per_column, start, refl, lead, limit)


@njit
def _reflect(
    dist: np.ndarray,
    geom: np.ndarray,
    normal: np.ndarray,
    ego_dist: np.ndarray,
    mirror: np.ndarray,
    dirs: np.ndarray,
    origins: np.ndarray,
    per_ray: bool,
    M: int,
    max_range: float,
):  # type: ignore[no-untyped-def]
    """(index, start, dirs, lead, limit) of :class:`MirrorRays` from flat first hits, ray directions
    ``dirs (N, 3)`` and ``origins`` ((N, 3) per ray, or (C, 3) per column of ``M`` rays)."""
    N = dist.shape[0]
    n = 0
    for r in range(N):
        g = geom[r]
        if g >= 0 and mirror[g] and dist[r] < ego_dist[r]:
            n += 1
    idx = np.empty(n, np.int64)
    start = np.empty((n, 3))
    refl = np.empty((n, 3))
    lead = np.empty(n)
    limit = np.empty(n)
    j = 0
    for r in range(N):
        g = geom[r]
        if not (g >= 0 and mirror[g] and dist[r] < ego_dist[r]):
            continue
        nx, ny, nz = float(normal[r, 0]), float(normal[r, 1]), float(normal[r, 2])
        nn = math.sqrt(nx * nx + ny * ny + nz * nz)
        if nn == 0:
            continue
        nx, ny, nz = nx / nn, ny / nn, nz / nn
        dx, dy, dz = float(dirs[r, 0]), float(dirs[r, 1]), float(dirs[r, 2])
        rise = -(dx * nx + dy * ny + dz * nz)  # d'·n̂ = −d·n̂ with n̂ facing the incoming ray
        if rise < 0:
            nx, ny, nz, rise = -nx, -ny, -nz, -rise
        if rise <= 0:
            continue
        ex, ey, ez = dx + 2 * rise * nx, dy + 2 * rise * ny, dz + 2 * rise * nz
        ne = math.sqrt(ex * ex + ey * ey + ez * ez)
        ex, ey, ez = ex / ne, ey / ne, ez / ne
        d1 = float(dist[r])
        s = min(MIRROR_LIFT_M / rise, MIRROR_START_MAX_M)
        if max_range - (d1 + s) <= 0:
            continue
        o = r if per_ray else r // M
        idx[j] = r
        start[j, 0] = origins[o, 0] + d1 * dx + s * ex
        start[j, 1] = origins[o, 1] + d1 * dy + s * ey
        start[j, 2] = origins[o, 2] + d1 * dz + s * ez
        refl[j, 0], refl[j, 1], refl[j, 2] = ex, ey, ez
        lead[j] = d1 + s
        limit[j] = max_range - (d1 + s)
        j += 1
    return idx[:j], start[:j], refl[:j], lead[:j], limit[:j]


def mirror_ego_candidates(
    rays: SweepRays, mirrored: MirrorRays, reach: np.ndarray, centre_ego: np.ndarray, radius: float
) -> np.ndarray:
    """(R,) bool: the reflected rays that come within ``radius`` of ``centre_ego`` (3,) (a sphere
    around the ego body, in its frame) within ``reach (R,)`` of their start; only they can meet the
    ego."""
    E = np.asarray(rays.T_ego_from_sensor, dtype=np.float64)
    c_s = E[:3, :3].T @ (np.asarray(centre_ego, dtype=np.float64) - E[:3, 3])  # sensor frame
    T = np.ascontiguousarray(rays.T_world_from_sensor, dtype=np.float64)
    return _near_sphere(
        mirrored.start, mirrored.dirs, np.ascontiguousarray(reach, dtype=np.float64), mirrored.column, T, c_s,
        float(radius),
    )  # fmt: skip


@njit
def _near_sphere(
    start: np.ndarray,
    dirs: np.ndarray,
    reach: np.ndarray,
    column: np.ndarray,
    T_world_from_sensor: np.ndarray,
    centre_sensor: np.ndarray,
    radius: float,
) -> np.ndarray:
    """(R,) bool: ray i (``start``/``dirs`` world frame, up to ``reach[i]``) meets the sphere of
    ``radius`` around ``centre_sensor`` (3,) in the frame of its column's sensor pose."""
    out = np.zeros(start.shape[0], np.bool_)
    r_sq = radius * radius
    for i in range(start.shape[0]):
        T = T_world_from_sensor[column[i]]
        b = 0.0
        c = 0.0
        for k in range(3):
            ck = (
                T[k, 0] * centre_sensor[0] + T[k, 1] * centre_sensor[1] + T[k, 2] * centre_sensor[2] + T[k, 3]
            )
            o = start[i, k] - ck
            b += o * dirs[i, k]
            c += o * o
        c -= r_sq
        disc = b * b - c
        if disc < 0:
            continue
        root = math.sqrt(disc)
        out[i] = -b + root >= 0 and -b - root <= reach[i]
    return out


def mirror_ego_frame(
    rays: SweepRays, mirrored: MirrorRays, which: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(start (n, 3), dirs (n, 3)) float64 of the reflected rays ``which`` (n,) in the ego body's frame
    at their column's time (``T_ego_from_sensor @ T_world_from_sensor[k]^-1``: the ego is rigid to the
    sensor)."""
    T = np.asarray(rays.T_world_from_sensor, dtype=np.float64)[mirrored.column[which]]
    R_t = np.swapaxes(T[:, :3, :3], 1, 2)  # sensor from world
    o_s = np.einsum("rij,rj->ri", R_t, mirrored.start[which] - T[:, :3, 3])
    d_s = np.einsum("rij,rj->ri", R_t, mirrored.dirs[which])
    E = np.asarray(rays.T_ego_from_sensor, dtype=np.float64)
    return o_s @ E[:3, :3].T + E[:3, 3], d_s @ E[:3, :3].T


def mirror_fields(
    shape: tuple[int, int],
    rays: MirrorRays,
    dist: np.ndarray,
    geom: np.ndarray,
    normal: np.ndarray,
) -> dict[str, np.ndarray]:
    """The ``*_mirror`` fields of :class:`SweepHits` (grid ``shape`` (C, M)) from the reflected rays'
    hits: ``dist (R,)`` from their start (inf: none), ``geom (R,)`` (-1: none), ``normal (R, 3)`` any
    length (world frame)."""
    C, M = shape
    out_d = np.full(C * M, np.inf, np.float32)
    out_g = np.full(C * M, -1, np.int32)
    out_n = np.zeros((C * M, 3), np.float32)
    out_c = np.zeros(C * M, np.float32)
    hit = np.flatnonzero((np.asarray(geom) >= 0) & np.isfinite(dist))
    if hit.size:
        n = normalise_rows(np.asarray(normal, dtype=np.float64)[hit])
        cos = np.einsum("ij,ij->i", n, rays.dirs[hit])
        n[cos > 0] *= -1.0  # facing the reflected ray
        at = rays.index[hit]
        out_d[at] = rays.lead[hit] + np.asarray(dist, dtype=np.float64)[hit]
        out_g[at] = np.asarray(geom)[hit]
        out_n[at] = n
        out_c[at] = np.abs(cos)
    return {
        "dist_mirror": out_d.reshape(C, M),
        "geom_mirror": out_g.reshape(C, M),
        "normal_mirror": out_n.reshape(C, M, 3),
        "cos_mirror": out_c.reshape(C, M),
    }


class EgoDistanceCache:
    """Small LRU of (C, M) read-only ego distances per ray pattern and mount (``SweepRays.key``).

    The ego body is rigid to the sensor, so its distances along a pattern's rays never change.
    """

    def __init__(self, size: int = 8) -> None:
        self.size = size
        self._items: OrderedDict[Hashable, np.ndarray] = OrderedDict()

    def get(self, rays: SweepRays) -> np.ndarray | None:
        cached = self._items.get(rays.key)
        if cached is None or cached.shape != rays.dirs_sensor.shape[:2]:
            return None
        self._items.move_to_end(rays.key)
        return cached

    def put(self, rays: SweepRays, dist: np.ndarray) -> np.ndarray:
        """Store ``dist`` (C·M,) or (C, M) for ``rays``; returns it as a read-only (C, M) array."""
        out = dist.reshape(rays.dirs_sensor.shape[:2])
        out.setflags(write=False)
        self._items[rays.key] = out
        while len(self._items) > self.size:
            self._items.popitem(last=False)
        return out

    def clear(self) -> None:
        self._items.clear()


@runtime_checkable
class RayCaster(Protocol):
    """A ray-casting backend over one compiled scene."""

    name: str
    threads: int

    def prepare(self, compiled: CompiledScene) -> None:
        """Build everything static (acceleration structures) for ``compiled``."""

    def set_threads(self, threads: int) -> None:
        """Use ``threads`` threads from now on."""

    def update(self, data: mujoco.MjData) -> None:
        """Take the poses of the moving geoms from ``data`` (after ``compiled.set_time``) for :meth:`cast`."""

    def cast(self, origins: np.ndarray, dirs: np.ndarray, max_range: float = np.inf) -> RayHits:
        """First hits of rays ``origins (R, 3)`` + t · ``dirs (R, 3)`` (unit, world frame) against the
        scene as posed by the last :meth:`update`, the ego body included."""

    def cast_sweep(self, rays: SweepRays, mirror: np.ndarray | None = None) -> SweepHits:
        """All rays of a (rolling) sweep, each column against the agents at its slice's poses, each ray
        from its origin (``rays.origin_offset_sensor``); the ``*_behind`` fields filled exactly when the
        scene has transmissive geoms; the ``*_mirror`` fields exactly when ``mirror`` ((ngeom,) bool:
        the mirror geoms) is given (the reflected rays of first hits on them, cast against the opaque
        geoms and the ego as posed at their column's time)."""

    def ego_distances(self, rays: SweepRays) -> np.ndarray:
        """(C, M) distance along each ray of a whole sweep, from its origin, to the ego body (inf if
        never), cached by ``rays.key``."""


BLOCK = 32
"""Columns per block: moving-body culling blocks and the alignment of per-thread column chunks."""


def normalise_rows(v: np.ndarray) -> np.ndarray:
    """Rows of ``v`` scaled to unit length (zero rows stay zero)."""
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return np.divide(v, n, out=np.zeros_like(v), where=n > 0)
