"""Synthetic frame captures (no simulator) for the format round-trip tests."""

from __future__ import annotations

import numpy as np
import pytest

from tolid_sim.formats.capture import Box, CameraCapture, FrameCapture, LidarCapture
from tolid_sim.geometry import make_transform, matrix_to_quat, rpy_to_matrix, yaw_matrix
from tolid_sim.spec import load_rig


def make_frames(
    n_scenes: int = 2, n_frames: int = 4, keyframe_every: int = 2, seed: int = 0
) -> list[FrameCapture]:
    rng = np.random.default_rng(seed)
    rig = load_rig("nuscenes")
    cam = rig.cameras[0]
    W, H = 64, 36
    K = np.array([[50.0, 0, 31.5], [0, 50.0, 17.5], [0, 0, 1]])
    frames = []
    for s in range(n_scenes):
        for f in range(n_frames):
            t = 0.05 * (f + 1)
            T_world_from_ego = make_transform(yaw_matrix(0.1 * s + 0.02 * f), [10.0 * s + 0.5 * f, 1.0, 0.0])
            n = 100 + f
            lidar = LidarCapture(
                channel="LIDAR_TOP",
                points=rng.normal(size=(n, 3)).astype(np.float32) * 10,
                intensity=rng.uniform(0, 255, n).astype(np.float32),
                ring=rng.integers(0, 32, n).astype(np.uint16),
                time=np.sort(rng.uniform(0, 0.05, n)),
                sim_class=rng.integers(1, 27, n).astype(np.int16),
                instance=rng.integers(0, 5, n).astype(np.int32),
                timestamp=t,
                T_world_from_ego=T_world_from_ego,
                T_ego_from_sensor=rig.lidar.T_ego_from_lidar(),
            )
            camera = CameraCapture(
                channel="CAM_FRONT",
                rgb=rng.integers(0, 255, (H, W, 3)).astype(np.uint8),
                depth=rng.uniform(0, 80, (H, W)).astype(np.float32),
                sim_class=rng.integers(0, 27, (H, W)).astype(np.int16),
                instance=rng.integers(0, 5, (H, W)).astype(np.int32),
                K=K,
                timestamp=t - 0.01,
                T_world_from_ego=T_world_from_ego,
                T_ego_from_sensor=cam.T_ego_from_cam(),
            )
            boxes = [
                Box(
                    instance=i,
                    sim_class=1,
                    center=np.array([5.0 * i, 2.0, 0.8]),
                    size=np.array([4.5, 1.9, 1.6]),
                    rotation=matrix_to_quat(rpy_to_matrix(0, 0, 0.3 * i)),
                    velocity=np.array([1.0 * i, 0, 0]),
                )
                for i in (1, 2, 3)
            ]
            frames.append(
                FrameCapture(s, f"scene-{s:04d}", f, f % keyframe_every == 0, [lidar], [camera], boxes)
            )
    return frames


@pytest.fixture
def frames() -> list[FrameCapture]:
    return make_frames()
