"""Tiny labelled corpora for the downstream tests, written with the real format writers."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tolid_sim.formats.capture import FrameCapture, LidarCapture
from tolid_sim.geometry import make_transform, yaw_matrix
from tolid_sim.spec import load_rig

ROAD, BUILDING, NOISE = 11, 18, 0  # sim class ids: driveable_surface, manmade, noise (ignored)


def separable_frames(n_frames: int = 4, n: int = 400, seed: int = 0, sim_class: int | None = None) -> list:
    """LiDAR-only frames: a ground ring (z = -1.8 m, dark, road) and a wall ring (z in [0, 3] m, bright,
    building) around the sensor, so intensity and height separate the two classes trivially."""
    rng = np.random.default_rng(seed)
    rig = load_rig("nuscenes")
    frames = []
    for f in range(n_frames):
        az = rng.uniform(-np.pi, np.pi, n)
        r = np.where(np.arange(n) % 2 == 0, rng.uniform(3, 7, n), rng.uniform(6, 7.5, n))
        ground = np.arange(n) % 2 == 0
        z = np.where(ground, -1.8 + rng.normal(0, 0.02, n), rng.uniform(0.0, 3.0, n))
        pts = np.stack([r * np.cos(az), r * np.sin(az), z], 1).astype(np.float32)
        cls = np.where(ground, ROAD, BUILDING).astype(np.int16)
        if sim_class is not None:
            cls[:] = sim_class
        lidar = LidarCapture(
            channel="LIDAR_TOP", points=pts,
            intensity=(np.where(ground, 10.0, 200.0) + rng.normal(0, 2, n)).astype(np.float32),
            ring=rng.integers(0, 32, n).astype(np.uint16), time=np.sort(rng.uniform(0, 0.05, n)),
            sim_class=cls, instance=np.zeros(n, np.int32), timestamp=0.1 * (f + 1),
            T_world_from_ego=make_transform(yaw_matrix(0.0), [2.0 * f, 0.0, 0.0]),
            T_ego_from_sensor=rig.lidar.T_ego_from_lidar(),
        )  # fmt: skip
        frames.append(FrameCapture(0, "sep-0000", f, True, [lidar], [], []))
    return frames


def write_corpus(root: Path, frames: list, kind: str = "nuscenes") -> Path:
    if kind == "nuscenes":
        from tolid_sim.formats.nuscenes import NuScenesWriter

        writer = NuScenesWriter(root, "test", "test", "test-city")
    else:
        from tolid_sim.formats.semantickitti import SemanticKittiWriter

        writer = SemanticKittiWriter(root)
    for frame in frames:
        writer.write_frame(frame)
    writer.finalize()
    return root


@pytest.fixture(scope="session")
def separable_corpus(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_corpus(tmp_path_factory.mktemp("sep") / "train", separable_frames())


@pytest.fixture
def noise_corpus(tmp_path: Path) -> Path:
    """Every point labelled noise (ignored in every class set)."""
    return write_corpus(tmp_path / "noise", separable_frames(2, sim_class=NOISE))


@pytest.fixture(scope="session")
def separable_val(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_corpus(tmp_path_factory.mktemp("sepval") / "val", separable_frames(2, seed=1))
