"""Poses of the scene's mocap bodies at many instants at once (vectorised over time).

:meth:`CompiledScene.set_time` poses one instant; a rolling sweep needs every column's instant, so
this module evaluates the same trajectories (the ego's and each agent's) for an array of times and
returns exactly what ``set_time`` would write to ``data.mocap_pos`` / ``data.mocap_quat``.
"""

from __future__ import annotations

import mujoco
import numpy as np

from .. import geometry
from ..scene.core import EGO_BODY, CompiledScene


def mocap_transforms(compiled: CompiledScene, times: np.ndarray) -> np.ndarray:
    """(T, n_mocap, 4, 4) ``T_world_from_body`` of every mocap body at ``times (T,)`` (seconds).

    Mocap bodies without a trajectory keep the pose they have in the model.
    """
    model = compiled.model
    times = np.asarray(times, dtype=np.float64).reshape(-1)
    out = np.empty((times.shape[0], model.nmocap, 4, 4))
    bodies = np.flatnonzero(model.body_mocapid >= 0)
    for b in bodies:  # defaults: the model's pose
        m = int(model.body_mocapid[b])
        out[:, m] = geometry.make_transform(geometry.quat_to_matrix(model.body_quat[b]), model.body_pos[b])
    scene = compiled.scene
    pairs = [(EGO_BODY, scene.ego_trajectory)] + [(a.body_name, a.trajectory) for a in scene.agents]
    for name, traj in pairs:
        bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)
        if bid < 0 or model.body_mocapid[bid] < 0:
            continue
        out[:, int(model.body_mocapid[bid])] = np.asarray(traj.pose(times)).reshape(-1, 4, 4)
    return out


def mocap_pos_quat(T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(..., 3) positions and (..., 4) quaternions (w, x, y, z) of (..., 4, 4) transforms, as
    :meth:`CompiledScene.set_time` stores them."""
    return np.ascontiguousarray(T[..., :3, 3]), geometry.matrix_to_quat(T[..., :3, :3])
