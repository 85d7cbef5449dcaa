"""Semantic-segmentation metrics: a confusion matrix over a whole split and the mIoU derived from it.

Rows are ground truth, columns predictions; IoU_c = C_cc / (Σ_j C_cj + Σ_i C_ic − C_cc); mIoU is the
mean over classes that occur in the truth or the predictions (NaN classes are skipped, as ScaLR and
the nuScenes lidarseg benchmark do). Points labelled ``ignore_index`` are never counted.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch
import torch.distributed as dist

from tolid_sim.classes import IGNORE_INDEX


def iou_of(matrices: np.ndarray) -> np.ndarray:
    """``(..., C)`` IoU per class of ``(..., C, C)`` confusion matrices (rows truth, columns predictions);
    NaN for a class absent from both truth and predictions."""
    m = np.asarray(matrices, dtype=np.float64)
    tp = np.diagonal(m, axis1=-2, axis2=-1)
    union = m.sum(axis=-2) + m.sum(axis=-1) - tp
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(union > 0, tp / np.maximum(union, 1), np.nan)


def miou_of(matrices: np.ndarray) -> np.ndarray:
    """``(...)`` mIoU of ``(..., C, C)`` confusion matrices: the mean over the classes with an IoU (NaN when
    none has one)."""
    iou = iou_of(matrices)
    present = np.isfinite(iou)
    count = present.sum(axis=-1)
    total = np.where(present, iou, 0.0).sum(axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(count > 0, total / np.maximum(count, 1), np.nan)


class ConfusionMatrix:
    """Accumulates (num_classes, num_classes) int64 counts of (truth, prediction) pairs."""

    def __init__(self, num_classes: int, ignore_index: int = IGNORE_INDEX):
        self.num_classes = num_classes
        self.ignore_index = ignore_index
        self.matrix = np.zeros((num_classes, num_classes), dtype=np.int64)

    def update(self, pred: np.ndarray | torch.Tensor, target: np.ndarray | torch.Tensor) -> None:
        """Add (N,) predicted and (N,) true class indices; targets equal to ``ignore_index`` are skipped."""
        p = _numpy(pred).astype(np.int64).ravel()
        t = _numpy(target).astype(np.int64).ravel()
        if p.shape != t.shape:
            raise ValueError(f"pred has {p.size} entries, target {t.size}")
        keep = t != self.ignore_index
        p, t = p[keep], t[keep]
        if t.size and (t.max() >= self.num_classes or t.min() < 0):
            raise ValueError(f"target class outside 0..{self.num_classes - 1}")
        if p.size and (p.max() >= self.num_classes or p.min() < 0):
            raise ValueError(f"predicted class outside 0..{self.num_classes - 1}")
        self.matrix += np.bincount(t * self.num_classes + p, minlength=self.num_classes**2).reshape(
            self.num_classes, self.num_classes
        )

    def all_reduce(self) -> None:
        """Sum the counts of every process (no-op outside torch.distributed)."""
        if dist.is_available() and dist.is_initialized():
            m = torch.from_numpy(self.matrix)
            dist.all_reduce(m)
            self.matrix = m.numpy()

    def iou(self) -> np.ndarray:
        """(num_classes,) IoU per class; NaN for classes absent from both truth and predictions."""
        return iou_of(self.matrix)

    def miou(self) -> float:
        return float(miou_of(self.matrix))

    def accuracy(self) -> float:
        total = self.matrix.sum()
        return float(np.trace(self.matrix) / total) if total else float("nan")

    def table(self, class_names: Sequence[str]) -> str:
        """Markdown table of per-class IoU (percent) and the mIoU."""
        iou = self.iou()
        lines = ["| class | IoU (%) | points |", "|---|---:|---:|"]
        support = self.matrix.sum(axis=1)
        for name, v, n in zip(class_names, iou, support, strict=True):
            lines.append(f"| {name} | {'—' if np.isnan(v) else f'{100 * v:.1f}'} | {n} |")
        lines.append(f"| **mIoU** | **{100 * self.miou():.1f}** | {int(support.sum())} |")
        return "\n".join(lines)

    def save_png(self, path: str | Path, class_names: Sequence[str], title: str = "") -> None:
        """Row-normalised confusion matrix as a heatmap PNG."""
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        rows = self.matrix.sum(axis=1, keepdims=True)
        norm = np.divide(self.matrix, np.maximum(rows, 1), dtype=np.float64)
        n = self.num_classes
        fig, ax = plt.subplots(figsize=(1.0 + 0.45 * n, 0.8 + 0.45 * n))
        im = ax.imshow(norm, vmin=0, vmax=1, cmap="viridis")
        ax.set_xticks(range(n), class_names, rotation=90, fontsize=7)
        ax.set_yticks(range(n), class_names, fontsize=7)
        ax.set_xlabel("prediction")
        ax.set_ylabel("truth")
        ax.set_title(title or f"mIoU {100 * self.miou():.1f}%", fontsize=9)
        fig.colorbar(im, ax=ax, fraction=0.046)
        fig.tight_layout()
        fig.savefig(path, dpi=100)
        plt.close(fig)


def _numpy(x: np.ndarray | torch.Tensor) -> np.ndarray:
    return x.detach().cpu().numpy() if isinstance(x, torch.Tensor) else np.asarray(x)
