"""Compiled (numba) loops of a sweep: each is one pass over rays that would otherwise be dozens of
small numpy passes, and each releases the GIL, so the per-thread chunks of a sweep run in parallel.

Compiled on first use and cached on disk next to this module (``__pycache__``; numba falls back to
its user cache directory where that is read-only). Every function is deterministic: the same inputs
give the same bytes, whatever the thread count.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from .realism import intensity_and_keep_one

_JIT = {"cache": True, "nogil": True, "error_model": "numpy"}
_TOL = 1e-6  # rad, slack of the angular culling tests (as in the embree backend)


@numba.njit(**_JIT)
def world_directions(dirs_sensor: np.ndarray, T_world_from_sensor: np.ndarray) -> np.ndarray:
    """(C, M, 3) float32 ``R_k @ d`` of ``dirs_sensor (C, M, 3) float32`` by each column's rotation
    ``T_world_from_sensor (C, 4, 4)``."""
    C, M = dirs_sensor.shape[0], dirs_sensor.shape[1]
    out = np.empty((C, M, 3), np.float32)
    for k in range(C):
        R = T_world_from_sensor[k]
        for m in range(M):
            x, y, z = float(dirs_sensor[k, m, 0]), float(dirs_sensor[k, m, 1]), float(dirs_sensor[k, m, 2])
            for c in range(3):
                out[k, m, c] = R[c, 0] * x + R[c, 1] * y + R[c, 2] * z
    return out


@numba.njit(**_JIT)
def sweep_returns(
    dist: np.ndarray,
    ego_dist: np.ndarray,
    geom: np.ndarray,
    normal: np.ndarray,
    dirs_world: np.ndarray,
    n_channels: int,
    n_sub: int,
    first_beam: int,
    noise: np.ndarray,
    drop_uniforms: np.ndarray,
    range_min: float,
    range_max: float,
    geom_reflectivity: np.ndarray,
    geom_class: np.ndarray,
    geom_instance: np.ndarray,
    i_code: int,
    d_code: int,
    realism_params: np.ndarray,
    A_out_from_sensor: np.ndarray,
    centre_dirs: np.ndarray,
    column_time: np.ndarray,
    time_offset: np.ndarray,
    rolling: bool,
    period: float,
):  # type: ignore[no-untyped-def]
    """The returns of a chunk of C columns × J beams × S sub-rays (see ``sweep._returns``).

    Per-ray inputs, flat over (C, J, S): ``dist``/``ego_dist`` float (inf: no hit), ``geom`` int
    (-1: miss), ``normal (·, 3)`` not unit, ``dirs_world (·, 3)``. Per beam, the sub-ray nearest to a
    surface wins (the ego counts as one); a beam whose winner is the ego returns nothing. Random draws
    are indexed by the global beam ``first_beam + b``: ``noise`` (m; empty: no noise) and
    ``drop_uniforms`` (empty: no drop). A point is ``A[k] @ (r · centre_dirs[k, j]) + t`` with
    ``A_out_from_sensor (C or 1, 3, 4)``; its time is ``column_time[k] + time_offset[j]`` when
    ``rolling`` (``column_time`` of the chunk's columns), else ``period``.

    Returns (points (N, 3) f32, intensity (N,) f32 scaled, ring u16, column u32 (chunk-local), time f64,
    sim_class i16, instance i32, geom i32, range_m f32, n_hits, n_ego, n_out_of_range, n_dropped).
    """
    J, S = n_channels, n_sub
    n_beams = dist.shape[0] // S
    scale = realism_params[1]
    keep_beam = np.zeros(n_beams, np.bool_)
    winner = np.empty(n_beams, np.int64)
    measured = np.empty(n_beams, np.float32)
    inten = np.empty(n_beams, np.float32)
    n_hits = n_ego = n_valid = n_final = 0
    use_noise, use_drop = noise.shape[0] > 0, drop_uniforms.shape[0] > 0
    for b in range(n_beams):
        w = b * S
        if S > 1:
            best = min(dist[w], ego_dist[w])
            for s in range(1, S):
                v = min(dist[b * S + s], ego_dist[b * S + s])
                if v < best:
                    best, w = v, b * S + s
        d, e = dist[w], ego_dist[w]
        if e < np.inf and e <= d:
            n_ego += 1
            continue
        g = geom[w]
        if g < 0:
            continue
        n_hits += 1
        r = np.float32(d)
        if use_noise:
            r = np.float32(r + noise[first_beam + b])
        if not (r >= range_min and r <= range_max and r > 0):
            continue
        n_valid += 1
        nx, ny, nz = float(normal[w, 0]), float(normal[w, 1]), float(normal[w, 2])
        nn = math.sqrt(nx * nx + ny * ny + nz * nz)
        cos_inc = abs(nx * dirs_world[w, 0] + ny * dirs_world[w, 1] + nz * dirs_world[w, 2]) / max(nn, 1e-30)
        i_unit, p_keep = intensity_and_keep_one(
            i_code, d_code, realism_params, float(r), cos_inc, geom_reflectivity[g]
        )
        if use_drop and not drop_uniforms[first_beam + b] < p_keep:
            continue
        keep_beam[b] = True
        winner[b], measured[b], inten[b] = w, r, np.float32(i_unit * scale)
        n_final += 1

    points = np.empty((n_final, 3), np.float32)
    intensity = np.empty(n_final, np.float32)
    ring = np.empty(n_final, np.uint16)
    column = np.empty(n_final, np.uint32)
    times = np.empty(n_final, np.float64)
    sim_class = np.empty(n_final, np.int16)
    instance = np.empty(n_final, np.int32)
    geom_out = np.empty(n_final, np.int32)
    range_m = np.empty(n_final, np.float32)
    one_transform = A_out_from_sensor.shape[0] == 1
    i = 0
    for k in range(n_beams // J):
        A = A_out_from_sensor[0 if one_transform else k]
        for j in range(J):
            b = k * J + j
            if not keep_beam[b]:
                continue
            r = float(measured[b])
            cx, cy, cz = r * centre_dirs[k, j, 0], r * centre_dirs[k, j, 1], r * centre_dirs[k, j, 2]
            for c in range(3):
                points[i, c] = A[c, 0] * cx + A[c, 1] * cy + A[c, 2] * cz + A[c, 3]
            g = geom[winner[b]]
            intensity[i], ring[i], column[i] = inten[b], j, k
            times[i] = column_time[k] + time_offset[j] if rolling else period
            sim_class[i], instance[i], geom_out[i] = geom_class[g], geom_instance[g], g
            range_m[i] = measured[b]
            i += 1
    counts = (n_hits, n_ego, n_hits - n_valid, n_valid - n_final)
    return points, intensity, ring, column, times, sim_class, instance, geom_out, range_m, counts


@numba.njit(**_JIT)
def mover_rays(
    lo: np.ndarray,
    hi: np.ndarray,
    order: np.ndarray,
    k_idx: np.ndarray,
    g_idx: np.ndarray,
    P_world_from_body: np.ndarray,
    near: np.ndarray,
    inside: np.ndarray,
    alpha: np.ndarray,
    half_w: np.ndarray,
    column_azimuth: np.ndarray,
    ray_azimuth_offset: np.ndarray,
    per_ray_azimuth: bool,
    dist: np.ndarray,
    dirs_world: np.ndarray,
    origin_world: np.ndarray,
    body_centre: np.ndarray,
    body_radius: np.ndarray,
    body_cell: np.ndarray,
):  # type: ignore[no-untyped-def]
    """Rays of (column, body) candidate pairs brought into the body's frame and clipped to its sphere.

    Pair q: column ``k_idx[q]`` (M rays each, ray id k·M + m), body ``g_idx[q]`` posed by
    ``P_world_from_body[q] (3, 4)``; its rays are ``order[lo[q]:hi[q]]`` (the elevation window), kept
    when the static hit ``dist[ray]`` is not nearer than ``near[q]``, when (``per_ray_azimuth`` and
    not ``inside[q]``) the ray's azimuth lies within ``half_w[q]`` of ``alpha[q]``, and when the ray
    meets the body's sphere (``body_centre`` in the body frame, ``body_radius``) before ``dist[ray]``.

    Returns (org (R, 3) f32 from the sphere entry, shifted into the body's ``body_cell``; dir (R, 3) f32
    in the body frame; limit (R,) f32 the clipped length; ray (R,) i64; pair (R,) i64; t0 (R,) f64 the
    distance of the sphere entry along the world ray).
    """
    total = 0
    for q in range(lo.shape[0]):
        total += max(hi[q] - lo[q], 0)
    org = np.empty((total, 3), np.float32)
    dl = np.empty((total, 3), np.float32)
    limit = np.empty(total, np.float32)
    ray_out = np.empty(total, np.int64)
    pair_out = np.empty(total, np.int64)
    t0_out = np.empty(total, np.float64)
    M = dirs_world.shape[0] // origin_world.shape[0]
    n = 0
    for q in range(lo.shape[0]):
        k, g = k_idx[q], g_idx[q]
        P = P_world_from_body[q]
        rel = origin_world[k] - P[:, 3]
        o = np.empty(3)
        for c in range(3):  # R^T (o - t) - centre
            o[c] = P[0, c] * rel[0] + P[1, c] * rel[1] + P[2, c] * rel[2] - body_centre[g, c]
        c_sq = o[0] * o[0] + o[1] * o[1] + o[2] * o[2] - body_radius[g] * body_radius[g]
        check_az = per_ray_azimuth and not inside[q]
        for s in range(lo[q], hi[q]):
            m = order[s]
            ray = k * M + m
            d_static = dist[ray]
            if d_static < near[q]:
                continue
            if check_az:
                a = column_azimuth[k] + ray_azimuth_offset[m] - alpha[q]
                a = (a + math.pi) % (2 * math.pi) - math.pi
                if abs(a) > half_w[q] + _TOL:
                    continue
            wx, wy, wz = float(dirs_world[ray, 0]), float(dirs_world[ray, 1]), float(dirs_world[ray, 2])
            lx = np.float32(P[0, 0] * wx + P[1, 0] * wy + P[2, 0] * wz)
            ly = np.float32(P[0, 1] * wx + P[1, 1] * wy + P[2, 1] * wz)
            lz = np.float32(P[0, 2] * wx + P[1, 2] * wy + P[2, 2] * wz)
            b = o[0] * lx + o[1] * ly + o[2] * lz
            disc = b * b - c_sq
            if disc < 0:
                continue
            root = math.sqrt(disc)
            t0 = max(-b - root, 0.0)
            lim = min(d_static - t0, -b + root - t0 + 1e-3)
            if lim <= 0:
                continue
            org[n, 0] = o[0] + t0 * lx + body_cell[g, 0]
            org[n, 1] = o[1] + t0 * ly + body_cell[g, 1]
            org[n, 2] = o[2] + t0 * lz + body_cell[g, 2]
            dl[n, 0], dl[n, 1], dl[n, 2] = lx, ly, lz
            limit[n], ray_out[n], pair_out[n], t0_out[n] = lim, ray, q, t0
            n += 1
    return org[:n], dl[:n], limit[:n], ray_out[:n], pair_out[:n], t0_out[:n]


@numba.njit(**_JIT)
def merge_mover_hits(
    dist: np.ndarray,
    geom: np.ndarray,
    normal: np.ndarray,
    ray: np.ndarray,
    pair: np.ndarray,
    t0: np.ndarray,
    d_hit: np.ndarray,
    g_hit: np.ndarray,
    n_hit: np.ndarray,
    P_world_from_body: np.ndarray,
) -> None:
    """Keep each body hit (``g_hit >= 0``) at ``t0 + d_hit`` that is not farther than ``dist[ray]``:
    ``dist``, ``geom`` and the world-frame ``normal`` (``n_hit`` rotated by its pair's body) are
    updated in place; of several bodies on one ray the nearest wins."""
    for i in range(ray.shape[0]):
        if g_hit[i] < 0:
            continue
        r = ray[i]
        d = np.float32(t0[i] + d_hit[i])
        if d > dist[r]:
            continue
        dist[r], geom[r] = d, g_hit[i]
        P = P_world_from_body[pair[i]]
        x, y, z = float(n_hit[i, 0]), float(n_hit[i, 1]), float(n_hit[i, 2])
        for c in range(3):
            normal[r, c] = P[c, 0] * x + P[c, 1] * y + P[c, 2] * z
