"""Small synthetic camera-LiDAR corpora without the simulator, for tests, benchmarks and demos.

A ground plane and yawed boxes (cars, walls, poles, vegetation) are ray-cast analytically for both the
LiDAR (a spinning beam pattern at the rig's LiDAR mount) and the cameras (the rig's camera mounts, images
scaled down), so the images correlate with the geometry: each pixel is its surface's class colour shaded
by depth, with a checkerboard texture on the ground. The frames go through the real corpus writers
(:class:`~tolid_sim.formats.nuscenes.NuScenesWriter`, :class:`~tolid_sim.formats.semantickitti.
SemanticKittiWriter`), so the trainer reads them exactly like generated or real corpora.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from tolid_sim.classes import SIM_CLASSES
from tolid_sim.formats.capture import Box, CameraCapture, FrameCapture, LidarCapture
from tolid_sim.geometry import make_transform, matrix_to_quat, pixel_rays, yaw_matrix
from tolid_sim.spec import load_rig

__all__ = ["SyntheticScene", "write_synthetic_corpus"]

_ROAD, _CAR, _TRUCK, _BUILDING, _POLE, _VEGETATION = 11, 1, 2, 18, 22, 25
_REFLECTIVITY = {_ROAD: 0.15, _CAR: 0.6, _TRUCK: 0.5, _BUILDING: 0.35, _POLE: 0.8, _VEGETATION: 0.25}


@dataclass
class SyntheticScene:
    """Boxes in the world frame: ``centers (B, 3)``, ``half (B, 3)`` half sizes, ``yaw (B,)``, ``cls (B,)``
    sim class ids; the ground is the plane ``z = 0`` (road class)."""

    centers: np.ndarray
    half: np.ndarray
    yaw: np.ndarray
    cls: np.ndarray

    @classmethod
    def random(cls, rng: np.random.Generator, n_objects: int = 14, length: float = 60.0) -> SyntheticScene:
        rows = []
        for side in (-1.0, 1.0):  # building rows along the road
            for x in np.arange(-20.0, length + 20.0, 14.0):
                h = rng.uniform(4.0, 9.0)
                rows.append(([x + rng.uniform(-2, 2), side * rng.uniform(13, 16), h / 2], [5.5, 2.5, h / 2],
                             rng.uniform(-0.1, 0.1), _BUILDING))  # fmt: skip
        for _ in range(n_objects):
            kind = rng.choice([_CAR, _CAR, _TRUCK, _POLE, _VEGETATION])
            x, y = rng.uniform(-15, length + 15), rng.choice([-1.0, 1.0]) * rng.uniform(3.0, 10.0)
            size = {_CAR: [2.2, 0.95, 0.8], _TRUCK: [3.5, 1.2, 1.6], _POLE: [0.15, 0.15, 3.0],
                    _VEGETATION: [1.2, 1.2, 1.5]}[int(kind)]  # fmt: skip
            rows.append(([x, y, size[2]], size, rng.uniform(-np.pi, np.pi), int(kind)))
        c, h, yaw, k = zip(*rows, strict=True)
        return cls(np.array(c, float), np.array(h, float), np.array(yaw, float), np.array(k, np.int16))

    def cast(self, origins: np.ndarray, dirs: np.ndarray, max_range: float) -> tuple[np.ndarray, ...]:
        """Ray cast ``origins (R, 3)`` (or ``(3,)``) along unit ``dirs (R, 3)``, world frame.

        Returns ``t (R,)`` distance (inf on a miss), ``cls (R,)`` sim class, ``inst (R,)`` (box index + 1, 0
        for the ground) and ``checker (R,)`` 0/1 ground texture."""
        o = np.broadcast_to(origins, dirs.shape)
        t = np.full(len(dirs), np.inf)
        cls = np.zeros(len(dirs), np.int16)
        inst = np.zeros(len(dirs), np.int32)
        down = dirs[:, 2] < -1e-9
        tg = np.where(down, -o[:, 2] / np.where(down, dirs[:, 2], -1.0), np.inf)
        hit = (tg > 0) & (tg < t)
        t[hit], cls[hit] = tg[hit], _ROAD
        for b in range(len(self.cls)):
            R = yaw_matrix(-self.yaw[b])
            lo = (o - self.centers[b]) @ R.T
            ld = dirs @ R.T
            with np.errstate(divide="ignore", invalid="ignore"):
                t1 = (-self.half[b] - lo) / ld
                t2 = (self.half[b] - lo) / ld
            tn = np.nanmax(np.minimum(t1, t2), axis=1)
            tf = np.nanmin(np.maximum(t1, t2), axis=1)
            hit = (tn <= tf) & (tn > 1e-6) & (tn < t)
            t[hit], cls[hit], inst[hit] = tn[hit], self.cls[b], b + 1
        t[t > max_range] = np.inf
        p = o + dirs * np.where(np.isfinite(t), t, 0.0)[:, None]
        checker = ((np.floor(p[:, 0] / 2.0) + np.floor(p[:, 1] / 2.0)) % 2).astype(np.float64)
        return t, cls, inst, checker


def _shade(t: np.ndarray, cls: np.ndarray, checker: np.ndarray, depth: np.ndarray) -> np.ndarray:
    colours = np.array([c.color for c in SIM_CLASSES], dtype=np.float64)
    rgb = colours[cls] * (0.3 + 0.7 * np.exp(-depth / 25.0))[:, None]
    rgb *= np.where(cls == _ROAD, 0.55 + 0.45 * checker, 1.0)[:, None]
    sky = np.array([150.0, 190.0, 235.0])
    rgb[~np.isfinite(t)] = sky
    return np.clip(rgb, 0, 255).astype(np.uint8)


def write_synthetic_corpus(
    root: str | Path,
    kind: str = "nuscenes",
    scenes: int = 1,
    frames: int = 4,
    cameras: int = 6,
    image_scale: float = 0.1,
    beams: int = 32,
    columns: int = 540,
    max_range: float = 60.0,
    seed: int = 0,
) -> Path:
    """Write a corpus of ``scenes x frames`` keyframes in the ``kind`` layout and return its root.

    The nuScenes rig gives the LiDAR and camera mounts (the first ``cameras`` cameras, images and
    intrinsics scaled by ``image_scale``); the LiDAR has ``beams`` rows from -30 to +10 degrees and
    ``columns`` azimuth steps. The ego drives 2 m per frame along +x (0.1 s apart). ``cameras=0`` writes
    a nuScenes corpus without cameras (to test the trainer's checks).
    """
    from tolid_sim.formats.nuscenes import NuScenesWriter
    from tolid_sim.formats.semantickitti import SemanticKittiWriter

    root = Path(root)
    rig = load_rig("nuscenes")
    cams = rig.cameras[: max(cameras, 0)]
    if kind == "nuscenes":
        writer = NuScenesWriter(root, "synthetic", "synthetic", "synthetic-city")
    elif kind == "semantickitti":
        writer = SemanticKittiWriter(root, intensity_scale=255.0)
        cams = rig.cameras[:1]
    else:
        raise ValueError(f"unknown corpus kind {kind!r}")
    rng = np.random.default_rng(seed)
    T_ego_from_lidar = rig.lidar.T_ego_from_lidar()
    elev = np.deg2rad(np.linspace(-30.0, 10.0, beams))
    azim = np.linspace(-np.pi, np.pi, columns, endpoint=False)
    E, Az = np.meshgrid(elev, azim, indexing="ij")
    dirs_lidar = np.stack([np.cos(E) * np.cos(Az), np.cos(E) * np.sin(Az), np.sin(E)], -1).reshape(-1, 3)
    ring = np.repeat(np.arange(beams, dtype=np.uint16), columns)
    fire = np.tile(np.linspace(0.0, 0.05, columns, endpoint=False), beams)
    for s in range(scenes):
        scene = SyntheticScene.random(rng, length=2.0 * frames)
        boxes = [
            Box(b + 1, int(scene.cls[b]), scene.centers[b], 2 * scene.half[b],
                matrix_to_quat(yaw_matrix(scene.yaw[b])), np.zeros(3), parked=True)
            for b in range(len(scene.cls)) if SIM_CLASSES[int(scene.cls[b])].thing
        ]  # fmt: skip
        for f in range(frames):
            t = 0.1 * (f + 1)
            T_world_from_ego = make_transform(yaw_matrix(0.01 * f), [2.0 * f, 0.0, 0.0])
            T_world_from_lidar = T_world_from_ego @ T_ego_from_lidar
            dirs_w = dirs_lidar @ T_world_from_lidar[:3, :3].T
            dist, cls, inst, _ = scene.cast(T_world_from_lidar[:3, 3], dirs_w, max_range)
            hit = np.isfinite(dist)
            r = dist[hit] + rng.normal(0.0, 0.01, hit.sum())
            refl = (
                np.vectorize(lambda c: _REFLECTIVITY.get(int(c), 0.3))(cls[hit]) if hit.any() else np.zeros(0)
            )
            intensity = np.clip(255.0 * refl * np.exp(-0.01 * r) + rng.normal(0, 2.0, hit.sum()), 0, 255)
            lidar = LidarCapture(
                channel="LIDAR_TOP",
                points=(dirs_lidar[hit] * r[:, None]).astype(np.float32),
                intensity=intensity.astype(np.float32),
                ring=ring[hit], time=fire[hit], sim_class=cls[hit], instance=inst[hit],
                timestamp=t, T_world_from_ego=T_world_from_ego, T_ego_from_sensor=T_ego_from_lidar,
            )  # fmt: skip
            captures = []
            for cam in cams:
                W, H = (max(int(round(v * image_scale)), 8) for v in cam.size)
                sx, sy = W / cam.size[0], H / cam.size[1]
                fx, fy, cx, cy = cam.pinhole()
                K = np.array(
                    [[fx * sx, 0, (cx + 0.5) * sx - 0.5], [0, fy * sy, (cy + 0.5) * sy - 0.5], [0, 0, 1]]
                )
                T_world_from_cam = T_world_from_ego @ cam.T_ego_from_cam()
                rays = pixel_rays(K, (W, H)).reshape(-1, 3)
                unit = rays / np.linalg.norm(rays, axis=1, keepdims=True)
                dist_c, cls_c, inst_c, checker = scene.cast(
                    T_world_from_cam[:3, 3], unit @ T_world_from_cam[:3, :3].T, 200.0
                )
                depth = np.where(np.isfinite(dist_c), dist_c * unit[:, 2], 0.0)
                rgb = _shade(dist_c, cls_c, checker, depth)
                captures.append(CameraCapture(
                    channel=cam.name, rgb=rgb.reshape(H, W, 3), depth=depth.reshape(H, W).astype(np.float32),
                    sim_class=cls_c.reshape(H, W), instance=inst_c.reshape(H, W), K=K, timestamp=t,
                    T_world_from_ego=T_world_from_ego, T_ego_from_sensor=cam.T_ego_from_cam(),
                ))  # fmt: skip
            writer.write_frame(FrameCapture(s, f"synthetic-{s:04d}", f, True, [lidar], captures, boxes))
    writer.finalize()
    return root
