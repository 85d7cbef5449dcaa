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


GROUPS = ("all", "in_domain", "cross_sensor")
"""Cell groups of a comparison: the whole matrix, its diagonal, its off-diagonal cells."""


def compare(pre_seeds: np.ndarray, base_seeds: np.ndarray) -> dict[str, float]:
    """Pretrained vs random-init from ``(K, A, B)`` per-seed matrices (seed k paired across backbones).

    Per group (:data:`GROUPS`): the mean mIoU difference in points (``<group>``) and its standard error
    over the paired seeds (``se_<group>``, NaN with one seed); plus the cells that improved and the mean
    seed-to-seed std of a cell."""
    pre, base = pre_seeds.mean(0), base_seeds.mean(0)
    d = 100 * (pre - base)
    k, n = pre_seeds.shape[0], len(d)
    masks = {
        "all": np.ones((n, n), bool),
        "in_domain": np.eye(n, dtype=bool),
        "cross_sensor": ~np.eye(n, dtype=bool),
    }
    per_seed = 100 * (pre_seeds - base_seeds)
    out: dict[str, float] = {"seeds": k}
    for g, m in masks.items():
        if not m.any():
            out[g], out[f"se_{g}"] = float("nan"), float("nan")
            continue
        values = per_seed[:, m].mean(1)
        out[g] = float(values.mean())
        out[f"se_{g}"] = float(values.std(ddof=1) / np.sqrt(k)) if k > 1 else float("nan")
    out.update(
        improved_cells=int((d > 0).sum()),
        cells=int(d.size),
        cell_seed_std=float(
            100 * np.concatenate([pre_seeds.std(0).ravel(), base_seeds.std(0).ravel()]).mean()
        ),
        pretrained_mean=float(100 * np.nanmean(pre)),
        random_mean=float(100 * np.nanmean(base)),
    )
    return out


def _call(value: float, se: float, floor: float) -> str:
    noise = max(floor, 2 * se) if np.isfinite(se) else floor
    if not np.isfinite(value):
        return "n/a"
    word = "helped" if value > noise else "hurt" if value < -noise else "no clear effect"
    spread = f" ± {se:.1f} SE" if np.isfinite(se) else ""
    return f"{word} ({value:+.1f}{spread} points; threshold {noise:.1f})"


def verdict(name: str, c: dict[str, float], floor: float = 1.0) -> str:
    """An honest summary: for the whole matrix, in-domain and cross-sensor cells, whether pretraining
    helped, hurt or had no clear effect; the threshold is the larger of ``floor`` points and two standard
    errors of the paired-seed difference."""
    overall = _call(c["all"], c["se_all"], floor)
    head = {"helped": "**Pretraining helped**", "hurt": "**Pretraining hurt**"}.get(
        overall.split(" (")[0], "**No clear effect of pretraining overall**"
    )
    return (
        f"{head} ({name}): mean mIoU {c['pretrained_mean']:.1f}% vs {c['random_mean']:.1f}% for the "
        f"random-init backbone; better in {c['improved_cells']} of {c['cells']} cells.\n\n"
        f"- whole matrix: {overall}\n"
        f"- in-domain (probe trained and evaluated on the same rig): "
        f"{_call(c['in_domain'], c['se_in_domain'], floor)}\n"
        f"- cross-sensor (trained on one rig, evaluated on another): "
        f"{_call(c['cross_sensor'], c['se_cross_sensor'], floor)}\n\n"
        f"Threshold: the larger of {floor:.0f} point and 2 standard errors over {c['seeds']} paired probe "
        f"seeds (mean seed-to-seed std of a cell: {c['cell_seed_std']:.1f} points)."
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
        top = max(float(np.nanmax(np.abs(v))), 1e-9)
        for i in range(k):
            for j in range(k):
                ax.text(
                    j,
                    i,
                    f"{v[i, j]:+.1f}" if signed else f"{v[i, j]:.1f}",
                    ha="center",
                    va="center",
                    fontsize=8,
                    color=("white" if abs(v[i, j]) > 0.6 * top else "black")
                    if signed
                    else ("black" if v[i, j] > 0.6 * top else "white"),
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
    base_seeds = result.seed_matrices(RANDOM)
    comparisons = {n: compare(result.seed_matrices(n), base_seeds) for n in result.backbones if n != RANDOM}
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
    lines += [
        "",
        "The standard error covers only the probes' own randomness (head initialisation, point draws); with "
        "few val frames from few scenes the scene-to-scene variation is larger, so read small "
        "differences as noise.",
        "",
    ]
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
    if info.get("verify"):
        lines += _verify_table(info["verify"])
    for n, src in info.get("backbones", {}).items():
        lines.append(f"- {n}: {src}")
    lines.append("")
    path = out / "report.md"
    path.write_text("\n".join(lines))
    record: dict[str, Any] = {
        "rigs": rigs,
        "backbones": result.backbones,
        "miou": result.miou,
        "miou_per_seed": result.runs,
        "comparisons": comparisons,
        "seconds": secs,
        **info,
    }
    (out / "results.json").write_text(json.dumps(record, indent=2, default=str) + "\n")
    return path


def _verify_table(verified: dict[str, dict]) -> list[str]:
    """Markdown lines: each generated corpus' ``tolid-sim verify`` figures (all cameras together)."""
    lines = [
        "Generated corpora, `tolid-sim verify` (integrity passed; LiDAR points against the stored depth and"
        " class images, all cameras):",
        "",
        "| corpus | samples | points | compared | depth median abs err (cm) | p99 rel err (%)"
        " | class agreement (%) | visibility violations |",
        "|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for name, v in verified.items():
        c, s = v.get("counts", {}), v.get("consistency", {})
        if s:
            figures = (
                f"{s['n_compared']} | {100 * s['median_abs_depth_error_m']:.2f} | "
                f"{100 * s['p99_rel_depth_error']:.2f} | {100 * s['class_agreement']:.2f} | "
                f"{s['visibility_violations']}"
            )
        else:
            figures = "- | - | - | - | -"
        lines.append(f"| {name} | {c.get('samples', '-')} | {c.get('points', '-')} | {figures} |")
    return [*lines, ""]
