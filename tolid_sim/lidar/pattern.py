"""Beam patterns as arrays: channel elevations, column azimuths, firing times, divergence sub-rays.

Sensor frame: x forward, y left, z up (as mounted). A ray of channel j in column k has azimuth
``column_azimuth[k] + azimuth_offset[j]`` (counter-clockwise from +x) and elevation ``elevation[j]``.
Columns are in firing order; column k fires at ``column_time[k] = k · period / n_columns`` seconds
after the sweep start and channel j a further ``time_offset[j]`` later. Channel j's laser sits at
``origin_offset[j]`` in its beam frame (the sensor frame turned about z by the beam's heading), so its
rays start at :meth:`BeamPattern.origins` in the sensor frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from pydantic import ValidationError

from ..spec import LidarSpec
from .errors import LidarError

GOLDEN_ANGLE = math.pi * (3.0 - math.sqrt(5.0))


@dataclass(frozen=True, eq=False)
class BeamPattern:
    """The fixed geometry and timing of one LiDAR's sweep (all angles in radians, times in seconds).

    ``subray_offset (n_subrays, 2)`` holds (horizontal, vertical) angular offsets of the divergence
    sub-rays from the beam centre; a single sub-ray is the beam centre itself.
    """

    elevation: np.ndarray  # (J,) ring order
    azimuth_offset: np.ndarray  # (J,)
    time_offset: np.ndarray  # (J,)
    column_azimuth: np.ndarray  # (C,) firing order
    column_time: np.ndarray  # (C,) from the sweep start
    period: float
    subray_offset: np.ndarray  # (n_subrays, 2)
    origin_offset: np.ndarray  # (J, 3) metres, beam frame (spec.Beams.origin_offset_m)

    @property
    def n_channels(self) -> int:
        return int(self.elevation.shape[0])

    @property
    def n_columns(self) -> int:
        return int(self.column_azimuth.shape[0])

    @property
    def n_subrays(self) -> int:
        return int(self.subray_offset.shape[0])

    @property
    def rays_per_column(self) -> int:
        """Rays cast per column: channels × divergence sub-rays (M)."""
        return self.n_channels * self.n_subrays

    def ray_angles(self) -> tuple[np.ndarray, np.ndarray]:
        """(azimuth offset (M,), elevation (M,)) of every cast ray of a column, channel-major
        (ray m = channel m // n_subrays, sub-ray m % n_subrays)."""
        cos_el = np.maximum(np.cos(self.elevation), 1e-3)
        d_h, d_v = self.subray_offset[:, 0], self.subray_offset[:, 1]
        az = self.azimuth_offset[:, None] + d_h[None, :] / cos_el[:, None]
        el = np.clip(self.elevation[:, None] + d_v[None, :], -math.pi / 2, math.pi / 2)
        return az.ravel(), el.ravel()

    @property
    def has_origin_offset(self) -> bool:
        """True when some laser sits off the sensor origin (else :meth:`origins` is all zeros)."""
        return bool(np.any(self.origin_offset))

    def origins(self, subrays: bool = True) -> np.ndarray:
        """(C, M, 3) start point of every ray in the sensor frame, metres, laid out as
        :meth:`directions` (M = channels × sub-rays channel-major, or channels when ``subrays`` is False).

        The ray of channel j in column k starts at ``Rz(psi) @ origin_offset[j]``, psi = column_azimuth[k]
        + azimuth_offset[j] (the beam centre's heading; a channel's sub-rays share its origin), i.e.
        ``x·(cos psi, sin psi, 0) + y·(-sin psi, cos psi, 0) + z·(0, 0, 1)`` for origin_offset[j] =
        (x, y, z). The ray runs from there along its direction and its range is measured from there: a hit
        at range r lies at ``origins()[k, m] + r · directions()[k, m]``. All zeros when the spec gives no
        ``origin_offset_m``; then every ray starts at the sensor origin.
        """
        psi = self.column_azimuth[:, None] + self.azimuth_offset[None, :]  # (C, J)
        c, s = np.cos(psi), np.sin(psi)
        x, y, z = self.origin_offset[:, 0], self.origin_offset[:, 1], self.origin_offset[:, 2]
        out = np.stack([x * c - y * s, x * s + y * c, np.broadcast_to(z, psi.shape)], axis=-1)
        return np.repeat(out, self.n_subrays, axis=1) if subrays else out

    def directions(self, subrays: bool = True) -> np.ndarray:
        """(C, M, 3) unit ray directions in the sensor frame (M = channels × sub-rays, or channels
        when ``subrays`` is False: the nominal beam centres)."""
        if subrays:
            az_off, el = self.ray_angles()
        else:
            az_off, el = self.azimuth_offset, self.elevation
        return unit_directions(self.column_azimuth[:, None] + az_off[None, :], el[None, :])


def unit_directions(azimuth: np.ndarray, elevation: np.ndarray) -> np.ndarray:
    """``(..., 3)`` unit vectors (x forward, y left, z up) at ``azimuth`` and ``elevation`` (radians,
    broadcast against each other): (cos el·cos az, cos el·sin az, sin el)."""
    az, el = np.broadcast_arrays(np.asarray(azimuth), np.asarray(elevation))
    cos_el = np.cos(el)
    return np.stack([cos_el * np.cos(az), cos_el * np.sin(az), np.sin(el)], axis=-1)


def _subrays(lidar: LidarSpec) -> np.ndarray:
    div = lidar.divergence
    if div is None or div.subrays == 1:
        return np.zeros((1, 2))
    n = div.subrays
    i = np.arange(n)
    rho = np.sqrt((i + 0.5) / n)  # Vogel spiral: even cover of the elliptic footprint
    phi = i * GOLDEN_ANGLE
    half_h, half_v = div.horizontal_mrad * 5e-4, div.vertical_mrad * 5e-4  # full angle (mrad) -> half (rad)
    return np.stack([half_h * rho * np.cos(phi), half_v * rho * np.sin(phi)], axis=1)


def beam_pattern(lidar: LidarSpec) -> BeamPattern:
    """The :class:`BeamPattern` of ``lidar`` (cached per spec)."""
    return _cached_pattern(lidar.model_dump_json())


@lru_cache(maxsize=32)
def _cached_pattern(spec_json: str) -> BeamPattern:
    lidar = LidarSpec.model_validate_json(spec_json)
    return _build(lidar)


def _build(lidar: LidarSpec) -> BeamPattern:
    n_cols = lidar.azimuth.n_columns
    n_ch = lidar.beams.count
    if n_cols < 1 or n_ch < 1:
        raise LidarError(
            f"LiDAR {lidar.name!r}: the pattern has {n_ch} channels x {n_cols} columns; "
            "give azimuth.columns >= 1 (or a resolution_deg below fov_deg) and at least one beam"
        )
    period = 1.0 / lidar.rate_hz
    pattern = BeamPattern(
        elevation=lidar.beams.elevations(),
        azimuth_offset=lidar.beams.azimuth_offsets(),
        time_offset=lidar.beams.time_offsets(),
        column_azimuth=lidar.azimuth.angles(),
        column_time=np.arange(n_cols) * (period / n_cols),
        period=period,
        subray_offset=_subrays(lidar),
        origin_offset=lidar.beams.origin_offsets(),
    )
    for arr in (
        pattern.elevation,
        pattern.azimuth_offset,
        pattern.column_azimuth,
        pattern.subray_offset,
        pattern.origin_offset,
    ):
        arr.setflags(write=False)
    return pattern


def pattern_of(lidar: LidarSpec) -> BeamPattern:
    """Like :func:`beam_pattern` but also for specs built without validation (``model_construct``)."""
    try:
        return beam_pattern(lidar)
    except ValidationError:  # an unvalidated spec that does not pass validation again
        return _build(lidar)
