"""Result files of a downstream run: ``metrics.json``, ``iou.md`` (per-class IoU, Markdown) and
``confusion.png`` (row-normalised confusion matrix)."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from tolid.metrics import ConfusionMatrix

__all__ = ["TaskResult", "write_results"]


@dataclass
class TaskResult:
    """What a downstream task returns: ``miou`` in [0, 1], per-class ``iou`` (NaN: class absent), the
    confusion matrix, the output folder and the training records."""

    task: str
    miou: float
    iou: list[float]
    class_names: list[str]
    confusion: ConfusionMatrix
    out: Path | None
    records: list[dict[str, Any]] = field(default_factory=list)
    info: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def from_confusion(
        cls, task: str, cm: ConfusionMatrix, class_names: list[str], out: str | Path | None,
        records: list[dict[str, Any]], info: dict[str, Any],
    ) -> TaskResult:  # fmt: skip
        """The result of ``task`` whose scores are those of the whole-split confusion matrix ``cm``."""
        return cls(
            task, cm.miou(), cm.iou().tolist(), class_names, cm, Path(out) if out else None, records, info
        )

    def summary(self) -> str:
        return f"{self.task}: mIoU {100 * self.miou:.1f}% over {len(self.class_names)} classes" + (
            f", results in {self.out}" if self.out else ""
        )


def write_results(
    out: str | Path, cm: ConfusionMatrix, class_names: list[str], title: str, info: dict[str, Any]
) -> None:
    """Write ``metrics.json``, ``iou.md`` and ``confusion.png`` into ``out``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    iou = cm.iou()
    metrics = {
        "title": title,
        "miou": cm.miou(),
        "accuracy": cm.accuracy(),
        "iou": {n: (None if np.isnan(v) else float(v)) for n, v in zip(class_names, iou, strict=True)},
        "points": int(cm.matrix.sum()),
        "confusion": cm.matrix.tolist(),
        **info,
    }
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2, default=str) + "\n")
    (out / "iou.md").write_text(f"# {title}\n\n{cm.table(class_names)}\n")
    cm.save_png(out / "confusion.png", class_names, f"{title}: mIoU {100 * cm.miou():.1f}%")
