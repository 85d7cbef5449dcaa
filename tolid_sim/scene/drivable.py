"""Bird's-eye drivable-area mask of a compiled scene: the nuScenes ``map`` image of a generated log.

The mask is (H, W) uint8 (255 = drivable) at ``resolution`` m per pixel; pixel (row, col) covers world
x = origin_x + col·res, y = origin_y + (H − 1 − row)·res, i.e. the bottom-left pixel sits at the origin,
as the nuScenes devkit's ``MapMask`` expects of global coordinates.
"""

from __future__ import annotations

import mujoco
import numpy as np
from PIL import Image, ImageDraw

from ..classes import SIM_INDEX
from .core import CompiledScene

DRIVABLE = tuple(SIM_INDEX[n] for n in ("road", "lane_marking", "parking"))
MARGIN_M = 10.0


def scene_bounds(compiled: CompiledScene, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
    """(lo (2,), hi (2,)) world XY bounds of every static, finite geom plus a margin."""
    m = compiled.model
    keep = (~compiled.geom_moving) & (m.geom_rbound > 0) & (m.geom_rbound < 1e4)
    xy = data.geom_xpos[keep, :2]
    r = m.geom_rbound[keep, None]
    return (xy - r).min(axis=0) - MARGIN_M, (xy + r).max(axis=0) + MARGIN_M


def drivable_mask(
    compiled: CompiledScene, data: mujoco.MjData, resolution: float = 0.1
) -> tuple[np.ndarray, np.ndarray]:
    """(mask (H, W) uint8, origin (2,) world XY of the bottom-left pixel) of the drivable geoms."""
    lo, hi = scene_bounds(compiled, data)
    W, H = (np.ceil((hi - lo) / resolution).astype(int) + 1).tolist()
    image = Image.new("L", (W, H), 0)
    draw = ImageDraw.Draw(image)
    m = compiled.model
    for g in np.flatnonzero(np.isin(compiled.geom_class, DRIVABLE)):
        if m.geom_type[g] not in (mujoco.mjtGeom.mjGEOM_BOX, mujoco.mjtGeom.mjGEOM_PLANE):
            continue
        R = data.geom_xmat[g].reshape(3, 3)
        hx, hy = m.geom_size[g, :2]
        corners = np.array([[-hx, -hy, 0], [hx, -hy, 0], [hx, hy, 0], [-hx, hy, 0]]) @ R.T + data.geom_xpos[g]
        cols = (corners[:, 0] - lo[0]) / resolution
        rows = (H - 1) - (corners[:, 1] - lo[1]) / resolution
        draw.polygon([(float(c), float(r)) for c, r in zip(cols, rows, strict=True)], fill=255)
    return np.asarray(image), lo
