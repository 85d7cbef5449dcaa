"""Load a corpus with the official nuScenes devkit and exercise the APIs users rely on.

Run with the devkit's own interpreter (it needs numpy < 2): ``.venv-devkit/bin/python
tests/devkit/devkit_check.py DIR``. Prints one JSON line of figures; exits non-zero on any failure.
"""

from __future__ import annotations

import json
import sys
import tempfile
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402
from nuscenes.nuscenes import NuScenes  # noqa: E402
from nuscenes.utils.data_classes import LidarPointCloud  # noqa: E402


def _channels(nusc: NuScenes, sample: dict, modality: str) -> list[str]:
    """Sample-data tokens of ``sample`` from sensors of ``modality``."""
    return [t for t in sample["data"].values() if nusc.get("sample_data", t)["sensor_modality"] == modality]


def main(root: str, version: str = "v1.0-sim") -> int:
    nusc = NuScenes(version=version, dataroot=root, verbose=False)
    figures = {"samples": len(nusc.sample), "scenes": len(nusc.scene), "projected": 0, "lidarseg_classes": 0}
    out = Path(tempfile.mkdtemp())
    for sample in nusc.sample:
        lidar_token = sample["data"].get("LIDAR_TOP") or _channels(nusc, sample, "lidar")[0]
        sd = nusc.get("sample_data", lidar_token)
        pc = LidarPointCloud.from_file(str(Path(root) / sd["filename"]))
        assert pc.points.shape[0] == 4 and pc.points.shape[1] > 0
        for cam in _channels(nusc, sample, "camera"):
            points, coloring, im = nusc.explorer.map_pointcloud_to_image(lidar_token, cam)
            assert points.shape[0] == 3 and np.isfinite(points).all()
            figures["projected"] += points.shape[1]
        labels = np.fromfile(Path(root) / nusc.get("lidarseg", lidar_token)["filename"], dtype=np.uint8)
        assert len(labels) == pc.points.shape[1]
        figures["lidarseg_classes"] = max(figures["lidarseg_classes"], len(np.unique(labels)))
    first = nusc.sample[0]
    lidar_token = first["data"]["LIDAR_TOP"]
    nusc.render_sample_data(
        lidar_token, show_lidarseg=True, out_path=str(out / "lidarseg.png"), verbose=False
    )
    cams = _channels(nusc, first, "camera")
    if cams:
        nusc.render_pointcloud_in_image(
            first["token"],
            camera_channel=nusc.get("sample_data", cams[0])["channel"],
            show_lidarseg=True,
            out_path=str(out / "pointcloud_in_image.png"),
            verbose=False,
        )
    nusc.list_lidarseg_categories(sort_by="count")
    figures["rendered"] = sorted(p.name for p in out.iterdir())
    print(json.dumps(figures))
    return 0


if __name__ == "__main__":
    sys.exit(main(*sys.argv[1:]))
