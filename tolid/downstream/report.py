"""The study report: ``report.md`` (cross-sensor mIoU matrices, differences, verdict), ``heatmap.png`` and
``results.json``.

The verdict compares every pretrained backbone with the random-init one over the whole matrix, its
diagonal (probe trained and evaluated on the same rig: in-domain) and its off-diagonal cells
(cross-sensor), in mIoU points; it is computed from the numbers, never written by hand.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from .study import StudyResult

__all__ = ["write_report", "compare", "verdict", "matrix_table"]

RANDOM = "random-init"


def matrix_table(m: np.ndarray, rigs: list[str], signed: bool = False) -> str:
    """Markdown table of a ``(A, B)`` matrix in [0, 1] as percent; rows = probe trained on, columns =
    evaluated on."""
    fmt = "{:+.1f}" if signed else "{:.1f}"
    lines = [
        "| trained on \\ evaluated on | " + " | ".join(rigs) + " | mean |",
        "|---|" + "---:|" * (len(rigs) + 1),
    ]
    for a, row in zip(rigs, m, strict=True):
        lines.append(
            f"| **{a}** | "
            + " | ".join(fmt.format(100 * v) for v in row)
            + f" | {fmt.format(100 * np.nanmean(row))} |"
        )
    return "\n".join(lines)


def compare(pre: np.ndarray, base: np.ndarray) -> dict[str, float]:
    """Mean mIoU differences (points) pretrained - random over all, diagonal, off-diagonal cells, and the
    number of cells that improved."""
    d = 100 * (pre - base)
    off = ~np.eye(len(d), dtype=bool)
    return {
        "all": float(np.nanmean(d)),
        "in_domain": float(np.nanmean(np.diag(d))),
        "cross_sensor": float(np.nanmean(d[off])) if off.any() else float("nan"),
        "improved_cells": int((d > 0).sum()),
        "cells": int(d.size),
        "pretrained_mean": float(100 * np.nanmean(pre)),
        "random_mean": float(100 * np.nanmean(base)),
    }


def verdict(name: str, c: dict[str, float], noise: float = 1.0) -> str:
    """One honest sentence: helped / hurt / no clear effect (within ``noise`` points)."""
    if c["all"] > noise:
        head = f"**Pretraining helped** ({name})"
    elif c["all"] < -noise:
        head = f"**Pretraining hurt** ({name})"
    else:
        head = f"**No clear effect of pretraining** ({name})"
    cross = "n/a" if np.isnan(c["cross_sensor"]) else f"{c['cross_sensor']:+.1f}"
    return (
        f"{head}: mean mIoU {c['pretrained_mean']:.1f}% vs {c['random_mean']:.1f}% for the random-init "
        f"backbone, {c['all']:+.1f} points over the matrix (in-domain {c['in_domain']:+.1f}, cross-sensor "
        f"{cross}); better in {c['improved_cells']} of {c['cells']} cells."
    )


def _heatmap(result: StudyResult, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rigs = result.rigs
    panels = [(n, result.matrix(n), False) for n in result.backbones]
    panels += [
        (f"{n} - {RANDOM}", result.matrix(n) - result.matrix(RANDOM), True)
        for n in result.backbones
        if n != RANDOM
    ]
    k = len(rigs)
    fig, axes = plt.subplots(
        1, len(panels), figsize=(1.2 + 1.1 * k * len(panels), 1.4 + 0.9 * k), squeeze=False
    )
    for ax, (title, m, signed) in zip(axes[0], panels, strict=True):
        v = 100 * m
        if signed:
            lim = max(float(np.nanmax(np.abs(v))), 1.0)
            im = ax.imshow(v, cmap="RdBu", vmin=-lim, vmax=lim)
        else:
            im = ax.imshow(v, cmap="viridis", vmin=0, vmax=max(float(np.nanmax(v)), 1.0))
        for i in range(k):
            for j in range(k):
                ax.text(
                    j,
                    i,
                    f"{v[i, j]:+.1f}" if signed else f"{v[i, j]:.1f}",
                    ha="center",
                    va="center",
                    fontsize=8,
                    color="black" if signed else "white",
                )
        ax.set_xticks(range(k), rigs, rotation=45, ha="right", fontsize=7)
        ax.set_yticks(range(k), rigs, fontsize=7)
        ax.set_xlabel("evaluated on", fontsize=8)
        ax.set_ylabel("probe trained on", fontsize=8)
        ax.set_title(title + (" (points)" if signed else " mIoU %"), fontsize=8)
        fig.colorbar(im, ax=ax, fraction=0.046)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def write_report(result: StudyResult) -> Path:
    """Write ``report.md``, ``heatmap.png`` and ``results.json`` into ``result.out``; returns the report."""
    out = result.out
    rigs = result.rigs
    base = result.matrix(RANDOM)
    comparisons = {n: compare(result.matrix(n), base) for n in result.backbones if n != RANDOM}
    _heatmap(result, out / "heatmap.png")
    info = result.info
    s = info.get("settings", {})
    lines = [
        "# TOLiD controlled cross-sensor study",
        "",
        f"Rigs: {', '.join(rigs)}; scene recipe `{s.get('scene')}`; {s.get('train_scenes')} train and "
        f"{s.get('val_scenes')} held-out val scenes x {s.get('frames')} frames (every frame a keyframe), "
        f"the same scenes and trajectories for every rig. Pretraining preset `{s.get('pretrain')}`, linear "
        f"probes (`{s.get('probe')}` preset: frozen backbone, BatchNorm + linear head, CE + Lovász) over "
        f"`{s.get('classes')}`, every corpus paired with the fixed `{s.get('probe_rig')}` camera rig. "
        "mIoU (%) from one confusion matrix over the whole val split at full resolution (each point "
        "takes its voxel's prediction).",
        "",
        "## Verdict",
        "",
    ]
    lines += [verdict(n, c) for n, c in comparisons.items()] or ["(no pretrained backbone)"]
    lines += ["", "Differences within about one point are at the noise level of a study this small.", ""]
    for name in result.backbones:
        lines += [f"## {name}", "", matrix_table(result.matrix(name), rigs), ""]
    for name in comparisons:
        lines += [
            f"## {name} minus {RANDOM} (mIoU points)",
            "",
            matrix_table(result.matrix(name) - base, rigs, signed=True),
            "",
        ]
    lines += ["![cross-sensor matrices](heatmap.png)", "", "## Run", ""]
    if info.get("command"):
        lines += [f"Command: `{info['command']}`", ""]
    secs = result.seconds
    total = sum(secs.values())
    lines.append(
        f"Wall time: {total / 60:.1f} min (" + ", ".join(f"{k} {v:.0f} s" for k, v in secs.items()) + ")."
    )
    lines.append("")
    lines.append(f"Samples per rig: train {info.get('train_samples')}, val {info.get('val_samples')}.")
    lines.append("")
    for n, src in info.get("backbones", {}).items():
        lines.append(f"- {n}: {src}")
    lines.append("")
    path = out / "report.md"
    path.write_text("\n".join(lines))
    record: dict[str, Any] = {
        "rigs": rigs,
        "backbones": result.backbones,
        "miou": result.miou,
        "comparisons": comparisons,
        "seconds": secs,
        **info,
    }
    (out / "results.json").write_text(json.dumps(record, indent=2, default=str) + "\n")
    return path
