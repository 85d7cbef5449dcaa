"""The outcome of a study (:class:`StudyResult`): what :mod:`tolid.study.study` computes and
:mod:`tolid.study.report` writes. It depends only on the bootstrap, the sensor distance and the robustness
scores, so the report never imports the study that runs it."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .bootstrap import SceneBootstrap
from .robustness import Robustness
from .sensor_distance import RigDistances

__all__ = ["StudyResult"]


@dataclass
class StudyResult:
    """Matrices ``miou[backbone][train rig][val rig]`` in [0, 1] (mean over pretraining and probe seeds;
    ``runs`` holds the per-probe-seed values), the scene-level bootstrap, the rigs' sensor distances, the
    robustness scores under adverse conditions (None: the study has no ``--condition``), timings and
    paths."""

    out: Path
    rigs: list[str]
    backbones: list[str]
    miou: dict[str, dict[str, dict[str, float]]]
    runs: dict[str, dict[str, dict[str, list[float]]]] = field(default_factory=dict)
    seconds: dict[str, float] = field(default_factory=dict)
    info: dict[str, Any] = field(default_factory=dict)
    boot: SceneBootstrap | None = None
    distances: RigDistances | None = None
    robustness: Robustness | None = None

    def matrix(self, backbone: str) -> np.ndarray:
        """``(A, B)`` mean mIoU over the probe seeds."""
        return np.array([[self.miou[backbone][a][b] for b in self.rigs] for a in self.rigs])

    def seed_matrices(self, backbone: str) -> np.ndarray:
        """``(K, A, B)`` mIoU of each probe seed."""
        return np.array([[self.runs[backbone][a][b] for b in self.rigs] for a in self.rigs]).transpose(
            2, 0, 1
        )
