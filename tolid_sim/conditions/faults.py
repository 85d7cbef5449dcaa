"""Sensor-fault conditions realised outside the ray casts: which rigs can have them, the dead channels
of ``beam_missing``, the mount vibration of ``motion_blur``, the smaller sensor of ``cross_sensor`` and
the foreign pulses of ``crosstalk``.

Every function here is pure: randomness comes only from the generator (or seed) it is given, so the
clean path's draws are never touched. Figures come from Robo3D (Kong et al., ICCV 2023; github
ldkong1205/Robo3D, ``create/``), through :data:`tolid_sim.conditions.registry.CONDITIONS`.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np
from pydantic import ValidationError

from .. import geometry
from ..classes import SIM_INDEX
from ..errors import UserError
from ..spec import LidarSpec
from .registry import CONDITIONS, MIN_CROSS_SENSOR_CHANNELS, ConditionSet

DEAD_CHANNEL_STREAM = 0x6265616D  # "beam": the stream of default_rng([seed, stream]) for dead channels
"""Second key of the generator that draws a corpus's dead channels (independent of every other draw)."""

CROSSTALK_MAX_INTENSITY = 0.05
"""A crosstalk point's intensity is uniform in [0, this] x the sensor's intensity scale: a foreign pulse
arrives off its own emitter's axis and mostly outside the receiver's field of view, so it registers weakly
(ours; Robo3D's kitti_c/crosstalk/gen_crosstalk.py adds N(0, 3^2) noise to x, y, z and intensity alike)."""


# --- beam_missing ---


def dead_channel_count(n_channels: int, severity: int) -> int:
    """Channels a ``beam_missing`` LiDAR of ``n_channels`` loses at ``severity``: round(J x dead_fraction),
    halves rounded up (Robo3D nuscenes_c/beam_missing: 8 / 16 / 24 of 32; kitti_c: 16 / 32 / 48 of 64)."""
    frac = CONDITIONS["beam_missing"].params[severity - 1]["dead_fraction"]
    return int(math.floor(n_channels * frac + 0.5))


def dead_channels(lidar: LidarSpec, severity: int, seed: int) -> np.ndarray:
    """(D,) sorted unique int64 indices (spec/ring order) of the channels of ``lidar`` that return
    nothing under ``beam_missing:severity``, D = :func:`dead_channel_count`. Drawn without replacement
    from ``np.random.default_rng([seed, DEAD_CHANNEL_STREAM])``: one draw per corpus seed, so a dead laser
    stays dead in every frame (Robo3D draws per scan; a failed laser does not heal between sweeps)."""
    n = lidar.n_channels
    k = dead_channel_count(n, severity)
    rng = np.random.default_rng([int(seed), DEAD_CHANNEL_STREAM])
    return np.sort(rng.choice(n, size=k, replace=False)).astype(np.int64)


# --- motion_blur ---


JITTER_SHARE = (0.1, 0.1, 0.05)
"""Std of the vibration jitter in x, y and z as a share of ``translation_std_m`` (Robo3D
create/kitti_c/motion_blur/gen_motion_blur.py: 0.1, 0.1 and 0.05 x trans_std)."""
JITTER_CLIP = 3.0
"""The jitter is clipped at +-this x ``translation_std_m`` (gen_motion_blur.py: +-3 trans_std)."""


def vibration_jitter(n: int, sigma: float, rng: np.random.Generator) -> np.ndarray:
    """(n, 3) float64 jitter of the mount (metres): N(0, (share_a sigma)^2) per axis a of
    :data:`JITTER_SHARE`, clipped at +-:data:`JITTER_CLIP` sigma. Draw order: the n x values, then the y,
    then the z. The one law of ``motion_blur``'s jitter, for the LiDAR's columns and a camera's exposure."""
    clip = JITTER_CLIP * sigma
    return np.stack(
        [np.clip(rng.normal(0.0, share * sigma, int(n)), -clip, clip) for share in JITTER_SHARE], axis=1
    )


def vibration_offsets(n_columns: int, params: dict[str, float], rng: np.random.Generator) -> np.ndarray:
    """(C, 3) float64 translation of the sensor (its own frame, metres) when each column fires under
    ``motion_blur``: one whole-sweep offset N(0, s^2) per axis plus the per-column
    :func:`vibration_jitter`, s = ``params["translation_std_m"]`` (Robo3D
    create/kitti_c/motion_blur/gen_motion_blur.py: the same laws, per point there, per column here). Draw
    order: the offset (x, y, z), then the jitter."""
    s = float(params["translation_std_m"])
    offset = rng.normal(0.0, s, 3)
    return offset[None, :] + vibration_jitter(n_columns, s, rng)


# --- cross_sensor ---


def cross_sensor_channels(n_channels: int, severity: int) -> int:
    """Channels a ``cross_sensor`` LiDAR keeps of ``n_channels`` at ``severity``."""
    keep = CONDITIONS["cross_sensor"].params[severity - 1]["keep_channel_fraction"]
    return max(1, int(math.floor(n_channels * keep + 1e-9)))


def cross_sensor_kept(lidar: LidarSpec, severity: int) -> np.ndarray:
    """(K,) int64 indices (spec order, ascending) of the channels a ``cross_sensor`` LiDAR keeps: with the
    J channels sorted by elevation, the K = :func:`cross_sensor_channels` at sorted positions
    ceil(i J / K), i = 0 .. K-1. For J = 32 this drops positions 1, 5, 9, ... (every 4th, K = 24) and every
    odd one (K = 16), as Robo3D create/nuscenes_c/cross_sensor/gen_cross_sensor.py does, and keeps every
    4th (K = 8; Robo3D's heavy setting drops ``arange(1, 32, 1.33)``, nearly the same)."""
    el = lidar.beams.elevations()
    n = el.shape[0]
    k = cross_sensor_channels(n, severity)
    by_elevation = np.argsort(el, kind="stable")
    positions = (np.arange(k) * n + k - 1) // k  # ceil(i n / k), exact in integers
    return np.sort(by_elevation[positions]).astype(np.int64)


def cross_sensor_lidar(lidar: LidarSpec, severity: int) -> LidarSpec:
    """``lidar`` as the smaller sensor of ``cross_sensor:severity``: the channels of
    :func:`cross_sensor_kept` (every per-channel table, elevation, azimuth and time offsets and laser
    origins, cut to them; channel j of the result is kept[j] of ``lidar``) and ``column_fraction`` of the
    columns (``azimuth.columns`` x fraction rounded, or ``resolution_deg`` / fraction), everything else
    unchanged (Robo3D gen_cross_sensor.py: regular beam subset, then ``scan[::2]``). :class:`UserError`
    when the result is not a valid LiDAR spec."""
    params = CONDITIONS["cross_sensor"].params[severity - 1]
    kept = cross_sensor_kept(lidar, severity)
    data = lidar.model_dump(mode="json", exclude_none=True)
    beams = data["beams"]
    beams["elevation_deg"] = [float(v) for v in np.rad2deg(lidar.beams.elevations())[kept]]
    for name in ("azimuth_offset_deg", "time_offset_us", "origin_offset_m"):
        if name in beams:
            beams[name] = [beams[name][j] for j in kept]
    az = data["azimuth"]
    frac = float(params["column_fraction"])
    if az.get("columns") is not None:
        az["columns"] = max(1, int(math.floor(az["columns"] * frac + 0.5)))
    else:
        az["resolution_deg"] = float(az["resolution_deg"]) / frac
    try:
        return LidarSpec.model_validate(data)
    except ValidationError as err:
        first = err.errors()[0]
        where = ".".join(str(p) for p in first["loc"])
        raise UserError(
            f"condition cross_sensor:{severity}: LiDAR {lidar.name!r} cut to {len(kept)} channels and "
            f"{frac:g} of its columns is not a valid sensor ({where}: {first['msg']}); choose a lower "
            "severity or another rig"
        ) from None


def lidar_under_conditions(lidar: LidarSpec, conditions: ConditionSet) -> LidarSpec:
    """The spec the sweep of ``lidar`` uses under ``conditions``: :func:`cross_sensor_lidar` when
    ``cross_sensor`` is one of them, else ``lidar`` itself (the same object)."""
    severity = conditions.severity("cross_sensor")
    return lidar if severity is None else cross_sensor_lidar(lidar, severity)


def check_rig_conditions(rig: Any) -> None:
    """:class:`UserError` naming the condition when one of ``rig``'s conditions cannot apply to it:
    ``cross_sensor`` on a LiDAR that would keep fewer than :data:`~.registry.MIN_CROSS_SENSOR_CHANNELS`
    channels (already the smallest sensor) or whose cut spec is invalid, ``beam_missing`` that would
    leave a LiDAR no live channel."""
    for c in rig.conditions:
        for lidar in rig.lidars:
            n = lidar.n_channels
            if c.name == "cross_sensor":
                kept = cross_sensor_channels(n, c.severity)
                if kept < MIN_CROSS_SENSOR_CHANNELS:
                    raise UserError(
                        f"condition cross_sensor:{c.severity}: LiDAR {lidar.name!r} of rig {rig.name!r} has "
                        f"{n} channels and would keep {kept} (fewer than {MIN_CROSS_SENSOR_CHANNELS}): the "
                        "rig is already too small for it; choose a lower severity or a rig with more channels"
                    )
                cross_sensor_lidar(lidar, c.severity)
            elif c.name == "beam_missing" and dead_channel_count(n, c.severity) >= n:
                raise UserError(
                    f"condition beam_missing:{c.severity}: LiDAR {lidar.name!r} of rig {rig.name!r} has {n} "
                    "channels and would lose all of them; choose a lower severity or a rig with more channels"
                )


# --- crosstalk ---


def add_crosstalk(
    sweep: Any,
    lidar: LidarSpec,
    params: dict[str, float],
    rng: np.random.Generator,
    exclude_channels: np.ndarray | None = None,
) -> Any:
    """``sweep`` (a :class:`tolid_sim.lidar.sweep.LidarSweep` of ``lidar``, the spec it was cast with)
    where a share ``params["beam_fraction"]`` of its channels x columns beams report another LiDAR's
    pulse instead of their echo (Robo3D create/kitti_c/crosstalk/gen_crosstalk.py: 0.006 / 0.008 / 0.010).

    K = round(beam_fraction x beams) beams are drawn without replacement (from the beams of channels not
    in ``exclude_channels``, e.g. dead ones); every point of a drawn beam is removed and one point put
    along its beam centre (from its laser's origin) at a range uniform in [range_m.min, range_m.max],
    in the frame the sweep stores (the LiDAR at t_end when motion-compensated, via the sweep's
    ``T_world_from_lidar_columns`` and ``T_world_from_lidar_end``; else its column's frame): class
    ``noise``, instance 0, geom -1, intensity uniform in [0, :data:`CROSSTALK_MAX_INTENSITY`] x scale,
    its beam's firing time, surface 0, strongest, return_index 0, cos_incidence 0. Draw order: beams,
    ranges, intensities. Points stay in beam order (column, ring, return index); every other point is
    unchanged. ``n_second`` and ``n_no_return`` drop by the removed second and no-return points; the
    cast's counters (``n_hits``, ``n_ego``, ``n_out_of_range``, ``n_dropped``) and the dropped-beam arrays
    describe the beams' own echoes and stay."""
    from ..lidar.pattern import pattern_of

    pattern = pattern_of(lidar)
    J, C = pattern.n_channels, pattern.n_columns
    if sweep.n_rays != J * C:
        raise ValueError(
            f"add_crosstalk: the sweep fired {sweep.n_rays} beams but LiDAR {lidar.name!r} has {J} x {C}; "
            "give the spec the sweep was cast with (lidar_under_conditions)"
        )
    beams = np.arange(J * C, dtype=np.int64)
    if exclude_channels is not None and len(exclude_channels):
        beams = beams[~np.isin(beams % J, np.asarray(exclude_channels, dtype=np.int64))]
    k = int(math.floor(float(params["beam_fraction"]) * J * C + 0.5))
    k = min(k, beams.shape[0])
    chosen = np.sort(rng.choice(beams, size=k, replace=False))
    ranges = rng.uniform(float(lidar.range_m.min), float(lidar.range_m.max), k)
    intensity = rng.uniform(0.0, CROSSTALK_MAX_INTENSITY, k) * float(lidar.intensity.scale)

    col, ring = chosen // J, chosen % J
    dirs = pattern.directions(subrays=False)[col, ring]  # (k, 3) beam centres, sensor frame
    local = ranges[:, None] * dirs
    if pattern.has_origin_offset:
        local = local + pattern.origins(subrays=False)[col, ring]
    if sweep.motion_compensated:
        T_end_inv = geometry.invert_transform(np.asarray(sweep.T_world_from_lidar_end, dtype=np.float64))
        A = T_end_inv[None] @ np.asarray(sweep.T_world_from_lidar_columns, dtype=np.float64)[col]
        local = np.einsum("nij,nj->ni", A[:, :3, :3], local) + A[:, :3, 3]
    times = (
        pattern.column_time[col] + pattern.time_offset[ring] if lidar.rolling else np.full(k, pattern.period)
    )

    key = sweep.column.astype(np.int64) * J + sweep.ring.astype(np.int64)
    keep = ~np.isin(key, chosen)
    removed_second = int(np.count_nonzero(~keep & (sweep.return_index == 1)))
    removed_origin = int(np.count_nonzero(~keep & (sweep.range_m == 0)))
    new = {
        "points": local.astype(np.float32),
        "intensity": intensity.astype(np.float32),
        "ring": ring.astype(np.uint16),
        "column": col.astype(np.uint32),
        "time": np.asarray(times, dtype=np.float64),
        "sim_class": np.full(k, SIM_INDEX["noise"], np.int16),
        "instance": np.zeros(k, np.int32),
        "geom": np.full(k, -1, np.int32),
        "range_m": ranges.astype(np.float32),
        "return_index": np.zeros(k, np.uint8),
        "strongest": np.ones(k, bool),
        "surface": np.zeros(k, np.uint8),
        "cos_incidence": np.zeros(k, np.float32),
    }
    order = np.argsort(np.concatenate([key[keep], chosen]), kind="stable")
    fields = {
        f: np.concatenate([getattr(sweep, f)[keep], v.astype(getattr(sweep, f).dtype, copy=False)])[order]
        for f, v in new.items()
    }
    return dataclasses.replace(
        sweep,
        **fields,
        n_second=int(sweep.n_second) - removed_second,
        n_no_return=int(sweep.n_no_return) - removed_origin,
    )
