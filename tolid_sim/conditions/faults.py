"""Sensor-fault conditions realised outside the ray casts: which rigs can have them."""

from __future__ import annotations

import math
from typing import Any

from ..errors import UserError
from .registry import CONDITIONS, MIN_CROSS_SENSOR_CHANNELS


def cross_sensor_channels(n_channels: int, severity: int) -> int:
    """Channels a ``cross_sensor`` LiDAR keeps of ``n_channels`` at ``severity``."""
    keep = CONDITIONS["cross_sensor"].params[severity - 1]["keep_channel_fraction"]
    return max(1, int(math.floor(n_channels * keep + 1e-9)))


def check_rig_conditions(rig: Any) -> None:
    """:class:`UserError` naming the condition when one of ``rig``'s conditions cannot apply to it
    (``cross_sensor`` on a LiDAR that would keep fewer than
    :data:`~.registry.MIN_CROSS_SENSOR_CHANNELS` channels: already the smallest sensor)."""
    for c in rig.conditions:
        if c.name != "cross_sensor":
            continue
        for lidar in rig.lidars:
            n = lidar_channels(lidar)
            kept = cross_sensor_channels(n, c.severity)
            if kept < MIN_CROSS_SENSOR_CHANNELS:
                raise UserError(
                    f"condition cross_sensor:{c.severity}: LiDAR {lidar.name!r} of rig {rig.name!r} has "
                    f"{n} channels and would keep {kept} (fewer than {MIN_CROSS_SENSOR_CHANNELS}): the rig "
                    "is already too small for it; choose a lower severity or a rig with more channels"
                )


def lidar_channels(lidar: Any) -> int:
    """Channel count of a LiDAR spec (its beam table's length or its uniform beams' count)."""
    el = lidar.beams.elevation_deg
    return len(el) if isinstance(el, list) else int(el.count)
