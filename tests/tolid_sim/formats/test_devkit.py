"""The official nuScenes devkit loads a written corpus and its point-cloud APIs work on it unchanged.

The devkit needs numpy < 2, so it lives in its own virtual environment (``make devkit-venv``, which
``make test`` runs first); the check runs there as a subprocess.
"""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import numpy as np
import pytest

from tolid_sim.formats.nuscenes import NuScenesWriter

REPO = Path(__file__).resolve().parents[3]
DEVKIT_PYTHON = REPO / ".venv-devkit" / "bin" / "python"


def write_corpus(root: Path, frames) -> None:
    w = NuScenesWriter(root, "nuscenes", corpus_key="k0", location="sim-urban")
    for s in sorted({f.scene_index for f in frames}):
        mask = np.zeros((600, 800), dtype=np.uint8)
        mask[200:400] = 255
        w.write_map(s, mask)
    for f in frames:
        w.write_frame(f)
    w.finalize()


def run_devkit_check(root: Path) -> dict:
    if not DEVKIT_PYTHON.exists():
        pytest.skip(
            "the nuScenes devkit environment is missing: run `make devkit-venv` (make test builds it)"
        )
    proc = subprocess.run(
        [str(DEVKIT_PYTHON), str(REPO / "tests" / "devkit" / "devkit_check.py"), str(root)],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_devkit_reads_written_corpus(tmp_path, frames):
    write_corpus(tmp_path, frames)
    figures = run_devkit_check(tmp_path)
    assert figures["samples"] == 4 and figures["scenes"] == 2
    assert figures["rendered"] == ["lidarseg.png", "pointcloud_in_image.png"]
