"""Poses of the scene's mocap bodies at many instants at once (vectorised over time).

:meth:`CompiledScene.set_time` poses one instant; a rolling sweep needs every column's instant, so
:class:`MocapPoser` evaluates the same trajectories (the ego's and each agent's) for arrays of times and
returns exactly what ``set_time`` writes to ``data.mocap_pos`` / ``data.mocap_quat`` (as transforms).
"""

from __future__ import annotations

import weakref

import mujoco
import numpy as np

from .. import geometry
from ..scene.core import EGO_BODY, CompiledScene, Trajectory


class MocapPoser:
    """``T_world_from_body`` of the mocap bodies of ``compiled`` at any times; bodies without a
    trajectory keep the pose they have in the model."""

    def __init__(self, compiled: CompiledScene) -> None:
        model = compiled.model
        self.n_mocap = int(model.nmocap)
        self.defaults = np.tile(np.eye(4), (self.n_mocap, 1, 1))
        for b in np.flatnonzero(model.body_mocapid >= 0):
            m = int(model.body_mocapid[b])
            self.defaults[m] = geometry.make_transform(
                geometry.quat_to_matrix(model.body_quat[b]), model.body_pos[b]
            )
        self.trajectory: list[Trajectory | None] = [None] * self.n_mocap
        scene = compiled.scene
        pairs = [(EGO_BODY, scene.ego_trajectory)] + [(a.body_name, a.trajectory) for a in scene.agents]
        for name, traj in pairs:
            bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)
            if bid >= 0 and model.body_mocapid[bid] >= 0:
                self.trajectory[int(model.body_mocapid[bid])] = traj

    def pose(self, mocap_id: int, times: np.ndarray) -> np.ndarray:
        """(T, 4, 4) pose of mocap body ``mocap_id`` at ``times (T,)``."""
        times = np.asarray(times, dtype=np.float64).reshape(-1)
        traj = self.trajectory[mocap_id]
        if traj is None:
            return np.broadcast_to(self.defaults[mocap_id], (times.shape[0], 4, 4))
        return np.asarray(traj.pose(times), dtype=np.float64).reshape(-1, 4, 4)

    def all(self, times: np.ndarray) -> np.ndarray:
        """(T, n_mocap, 4, 4) poses of every mocap body at ``times (T,)``."""
        times = np.asarray(times, dtype=np.float64).reshape(-1)
        out = np.empty((times.shape[0], self.n_mocap, 4, 4))
        for m in range(self.n_mocap):
            out[:, m] = self.pose(m, times)
        return out


_POSERS: weakref.WeakKeyDictionary[CompiledScene, MocapPoser] = weakref.WeakKeyDictionary()


def poser_of(compiled: CompiledScene) -> MocapPoser:
    """The (cached) :class:`MocapPoser` of ``compiled``."""
    p = _POSERS.get(compiled)
    if p is None:
        p = _POSERS[compiled] = MocapPoser(compiled)
    return p


def mocap_transforms(compiled: CompiledScene, times: np.ndarray) -> np.ndarray:
    """(T, n_mocap, 4, 4) ``T_world_from_body`` of every mocap body at ``times (T,)`` (seconds)."""
    return poser_of(compiled).all(times)


def mocap_pos_quat(T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(..., 3) positions and (..., 4) quaternions (w, x, y, z) of (..., 4, 4) transforms, as
    :meth:`CompiledScene.set_time` stores them."""
    return np.ascontiguousarray(T[..., :3, 3]), geometry.matrix_to_quat(T[..., :3, :3])
