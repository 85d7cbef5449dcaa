"""The study report: ``report.md`` (cross-sensor mIoU matrices with 95 % intervals, differences, verdict,
transfer against sensor distance), ``heatmap.png``, ``transfer_vs_distance.png`` and ``results.json``.

The verdict compares every pretrained backbone with the random-init one, and the oracle-teacher row with
the random-teacher row, over the whole matrix, its diagonal (probe trained and evaluated on the same rig:
in-domain) and its off-diagonal cells (cross-sensor), in mIoU points. It is computed from the scene-level
bootstrap (:mod:`tolid.study.bootstrap`), never written by hand: "helped" when the whole 95 % interval
of the difference lies above 0, "hurt" when it lies below, "no clear effect" otherwise.

With ``--condition``, a robustness section: per rig a table of every backbone's Robo3D scores (CE and RR
per condition, mCE, mRR against random-init, :mod:`tolid.study.robustness`) and of its mIoU under each
condition and severity; ``results.json`` gets their ``robustness`` entry
(:meth:`tolid.study.robustness.Robustness.to_dict`).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from .bootstrap import GROUPS, SceneBootstrap
from .results import StudyResult
from .robustness import Robustness
from .sensor_distance import plot_transfer_vs_distance, rank_correlation, transfer_drop

__all__ = ["write_report", "matrix_table", "call", "RESOLVE_POINTS"]

RANDOM = "random-init"
RESOLVE_POINTS = 2.0
"""The effect size (mIoU points) a study should resolve: its 95 % intervals narrower than +-2 points."""
MIN_JUDGED_SCENES = 5
"""Below this many val scenes the bootstrap has too few distinct draws for its intervals to be judged."""
GROUP_TEXT = {
    "all": "whole matrix",
    "in_domain": "in-domain (probe trained and evaluated on the same rig)",
    "cross_sensor": "cross-sensor (trained on one rig, evaluated on another)",
}


def _pct(v: float, signed: bool) -> str:
    if not np.isfinite(v):
        return "n/a"
    return f"{v:+.1f}" if signed else f"{v:.1f}"


def matrix_table(
    m: np.ndarray, rigs: list[str], signed: bool = False, intervals: np.ndarray | None = None
) -> str:
    """Markdown table of a ``(A, B)`` matrix in percent (or points); rows = probe trained on, columns =
    evaluated on; ``intervals (A, B, 2)`` in the same unit are printed as ``[lo, hi]`` under each value."""
    lines = [
        "| trained on \\ evaluated on | " + " | ".join(rigs) + " | mean |",
        "|---|" + "---:|" * (len(rigs) + 1),
    ]
    for i, (a, row) in enumerate(zip(rigs, m, strict=True)):
        cells = []
        for j, v in enumerate(row):
            text = _pct(v, signed)
            if intervals is not None:
                lo, hi = intervals[i, j]
                text += f" [{_pct(lo, signed)}, {_pct(hi, signed)}]"
            cells.append(text)
        mean = float(np.nanmean(row)) if np.isfinite(row).any() else float("nan")
        lines.append(f"| **{a}** | " + " | ".join(cells) + f" | {_pct(mean, signed)} |")
    return "\n".join(lines)


def call(value: float, lo: float, hi: float) -> str:
    """``helped`` / ``hurt`` / ``no clear effect`` of a difference from its 95 % interval."""
    if not (np.isfinite(lo) and np.isfinite(hi)):
        return "n/a"
    return "helped" if lo > 0 else "hurt" if hi < 0 else "no clear effect"


def _comparisons(result: StudyResult) -> dict[str, dict[str, Any]]:
    """``"<name> vs <base>"`` -> the bootstrap difference (points), for every pretrained row against
    random-init, and the oracle-teacher row against the random-teacher row of the same mix."""
    boot = result.boot
    assert boot is not None
    pairs = [(n, RANDOM) for n in result.backbones if n != RANDOM]
    for n in result.backbones:
        if "oracle teacher" in n:
            other = n.replace("oracle teacher", "random teacher")
            if other in result.backbones:
                pairs.append((n, other))
    return {f"{n} vs {b}": {"name": n, "base": b, **boot.difference(n, b)} for n, b in pairs}


def _verdict_lines(d: dict[str, Any], boot: SceneBootstrap) -> list[str]:
    name, base = d["name"], d["base"]
    pn, pb = boot.group_intervals(name), boot.group_intervals(base)
    overall = call(d["all"], *d["all_interval"])
    head = {"helped": "**Helped**", "hurt": "**Hurt**"}.get(overall, "**No clear effect overall**")
    lines = [
        f"### {name} vs {base}",
        "",
        f"{head}: mean mIoU {pn['all'][0]:.1f}% [{pn['all'][1]:.1f}, {pn['all'][2]:.1f}] vs "
        f"{pb['all'][0]:.1f}% [{pb['all'][1]:.1f}, {pb['all'][2]:.1f}]; better in "
        f"{int((np.asarray(d['cells']) > 0).sum())} of {np.asarray(d['cells']).size} cells.",
        "",
    ]
    for g in GROUPS:
        lo, hi = d[f"{g}_interval"]
        half = (hi - lo) / 2 if np.isfinite(hi - lo) else float("nan")
        if len(boot.scenes) < MIN_JUDGED_SCENES:
            resolved = f"too few val scenes ({len(boot.scenes)}) to judge what it resolves"
        elif np.isfinite(half) and half <= RESOLVE_POINTS:
            resolved = f"resolves a {RESOLVE_POINTS:.0f}-point effect"
        else:
            resolved = f"does not resolve a {RESOLVE_POINTS:.0f}-point effect"
        lines.append(
            f"- {GROUP_TEXT[g]}: {call(d[g], lo, hi)} ({_pct(d[g], True)} points, 95 % interval "
            f"[{_pct(lo, True)}, {_pct(hi, True)}]; half-width {half:.1f}: {resolved})"
        )
    return [*lines, ""]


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
        1, len(panels), figsize=(1.2 + 1.4 * k * len(panels), 1.6 + 0.9 * k), squeeze=False
    )
    for ax, (title, m, signed) in zip(axes[0], panels, strict=True):
        v = 100 * m
        top = max(float(np.nanmax(np.abs(v))), 1.0)
        if signed:
            im = ax.imshow(v, cmap="RdBu", vmin=-top, vmax=top)
        else:
            im = ax.imshow(v, cmap="viridis", vmin=0, vmax=top)
        for i in range(k):
            for j in range(k):
                dark = abs(v[i, j]) > 0.6 * top
                colour = ("white" if dark else "black") if signed else ("black" if dark else "white")
                ax.text(j, i, _pct(v[i, j], signed), ha="center", va="center", fontsize=8, color=colour)
        ax.set_xticks(range(k), rigs, rotation=45, ha="right", fontsize=7)
        ax.set_yticks(range(k), rigs, fontsize=7)
        ax.set_xlabel("evaluated on", fontsize=8)
        ax.set_ylabel("probe trained on", fontsize=8)
        ax.set_title(title.replace("pretrained ", "") + (" (points)" if signed else " mIoU %"), fontsize=7)
        fig.colorbar(im, ax=ax, fraction=0.046)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _distance_section(result: StudyResult) -> tuple[list[str], dict[str, Any]]:
    """Markdown lines on the rigs' sensor distance and each backbone's transfer drop against it."""
    dist = result.distances
    if dist is None or len(result.rigs) < 2:
        return [], {}
    rigs = result.rigs
    order = [dist.rigs.index(r) for r in rigs]
    chamfer = dist.chamfer_m[np.ix_(order, order)]
    js = dist.density_js[np.ix_(order, order)]
    drops = {n: transfer_drop(result.matrix(n)) for n in result.backbones}
    plot_transfer_vs_distance(chamfer, drops, rigs, result.out / "transfer_vs_distance.png",
                              "symmetric Chamfer distance between the rigs' sweeps (m)")  # fmt: skip
    lines = [
        "## Transfer against sensor distance",
        "",
        f"Distance between the rigs' LiDARs on the same {dist.frames}+ paired val keyframes (ego frame, "
        f"points within {dist.settings.get('max_range_m')} m): symmetric Chamfer distance in metres "
        "(upper triangle) and Jensen-Shannon divergence of the (range, elevation) densities (lower "
        "triangle); see `tolid/study/sensor_distance.py` for the definitions.",
        "",
        "| | " + " | ".join(rigs) + " |",
        "|---|" + "---:|" * len(rigs),
    ]
    for i, a in enumerate(rigs):
        cells = ["-" if i == j else (f"{chamfer[i, j]:.3f} m" if j > i else f"JS {js[i, j]:.3f}")
                 for j in range(len(rigs))]  # fmt: skip
        lines.append(f"| **{a}** | " + " | ".join(cells) + " |")
    lines += [
        "",
        "Transfer drop of a cell a -> b: mIoU(b -> b) - mIoU(a -> b), the loss against the evaluation rig's "
        "own probe. Spearman rank correlation of the drop with the Chamfer distance, over the "
        f"{len(rigs) * (len(rigs) - 1)} off-diagonal cells:",
        "",
    ]
    record: dict[str, Any] = {"distances": dist.to_dict(), "correlation": {}}
    for n, d in drops.items():  # the drop is NaN on the diagonal: only off-diagonal cells pair up
        rho, p = rank_correlation(chamfer, d)
        rho_js, p_js = rank_correlation(js, d)
        record["correlation"][n] = {"chamfer_rho": rho, "chamfer_p": p, "js_rho": rho_js, "js_p": p_js}
        lines.append(f"- {n}: rho {_pct(rho, True)} (p = {p:.2f}) against Chamfer, "
                     f"{_pct(rho_js, True)} (p = {p_js:.2f}) against JS")  # fmt: skip
    lines += [
        "",
        f"With {len(rigs)} rigs the {len(rigs) * (len(rigs) - 1)} cells share rigs, so they are not "
        "independent and the p-values are optimistic; read the sign, not the significance.",
        "",
        "![transfer against sensor distance](transfer_vs_distance.png)",
        "",
    ]
    return lines, record


def write_report(result: StudyResult) -> Path:
    """Write ``report.md``, ``heatmap.png``, ``transfer_vs_distance.png`` and ``results.json`` into
    ``result.out``; returns the report."""
    out, rigs, boot, info = result.out, result.rigs, result.boot, result.info
    assert boot is not None
    comparisons = _comparisons(result)
    _heatmap(result, out / "heatmap.png")
    s = info.get("settings", {})
    lines = [
        "# TOLiD controlled cross-sensor study",
        "",
        f"Rigs: {', '.join(rigs)}; scene recipe `{s.get('scene')}`; {s.get('train_scenes')} train and "
        f"{s.get('val_scenes')} held-out val scenes x {s.get('frames')} frames (every frame a keyframe), "
        f"the same scenes and trajectories for every rig. Pretraining preset `{s.get('pretrain')}` "
        f"({boot.pretrain_seeds} pretraining seed(s) per row), linear probes (`{s.get('probe')}` preset: "
        f"frozen backbone, BatchNorm + linear head, CE + Lovász; {boot.probe_seeds} probe seeds averaged) "
        f"over `{s.get('classes')}`, every corpus paired with the fixed `{s.get('probe_rig')}` camera rig. "
        "mIoU (%) from one confusion matrix over the whole val split at full resolution (each point "
        "takes its voxel's prediction).",
        "",
        "Teachers: " + "; ".join(f"{n}: {t}" for n, t in info.get("teachers", {}).items()) + ".",
        "",
        f"Uncertainty: 95 % percentile intervals of a paired bootstrap over the {len(boot.scenes)} val "
        f"scenes ({s.get('bootstrap_draws')} draws; pretraining seeds resampled too when there are "
        "several). They cover which scenes were drawn, the largest source of variation here; they do not "
        "cover other scene recipes, other rigs or the gap to real data."
        + (
            f" With only {len(boot.scenes)} val scenes the bootstrap has few distinct draws: the intervals "
            "are coarse and tend to be too narrow; use `--config small` for a study that resolves its effect."
            if len(boot.scenes) < MIN_JUDGED_SCENES
            else ""
        ),
        "",
        "## Verdict",
        "",
    ]
    for d in comparisons.values():
        lines += _verdict_lines(d, boot)
    if any("random teacher" in n for n in result.backbones):
        lines += [
            "The random teacher is a seeded random ViT (no pretrained weights): a gain from it is a gain "
            "from distilling an untrained network's features, not evidence for the method. The oracle "
            "teacher knows the simulator's class and instance labels: a gain from it shows what the "
            "distillation transfers given a teacher that knows the scene, not what DINOv2 would give.",
            "",
        ]
    for name in result.backbones:
        lines += [f"## {name}", "", matrix_table(100 * result.matrix(name), rigs, False,
                                                 100 * boot.cell_intervals(name)), ""]  # fmt: skip
    for d in comparisons.values():
        table = matrix_table(np.asarray(d["cells"]), rigs, True, np.asarray(d["cell_intervals"]))
        lines += [f"## {d['name']} minus {d['base']} (mIoU points)", "", table, ""]
    lines += ["![cross-sensor matrices](heatmap.png)", ""]
    dist_lines, dist_record = _distance_section(result)
    lines += dist_lines
    if result.robustness is not None:
        lines += _robustness_section(result.robustness, result.backbones)
    lines += _run_lines(result)
    path = out / "report.md"
    path.write_text("\n".join(lines))
    record: dict[str, Any] = {
        "rigs": rigs,
        "backbones": result.backbones,
        "miou": result.miou,
        "miou_intervals": {n: boot.cell_intervals(n).tolist() for n in result.backbones},
        "miou_per_probe_seed": result.runs,
        "comparisons": {k: _plain(v) for k, v in comparisons.items()},
        "seconds": result.seconds,
        **dist_record,
        **({"robustness": result.robustness.to_dict()} if result.robustness is not None else {}),
        **info,
    }
    (out / "results.json").write_text(json.dumps(record, indent=2, default=str) + "\n")
    return path


def _percent_cell(value: float, interval: np.ndarray) -> str:
    """``value`` (a fraction) in percent with its ``[lo, hi]`` interval."""
    lo, hi = interval
    return f"{_pct(100 * value, False)} [{_pct(100 * lo, False)}, {_pct(100 * hi, False)}]"


def _robustness_section(rob: Robustness, backbones: list[str]) -> list[str]:
    """Markdown lines: per rig, every backbone's Robo3D CE and RR per condition, mCE and mRR (with 95 %
    intervals and the range over probe seeds), then its mIoU under each condition and severity."""
    levels = "; ".join(f"{c} {', '.join(map(str, s))}" for c, s in rob.levels.items())
    partial = [c for c, s in rob.levels.items() if len(s) < 3]
    lines = [
        "## Robustness under adverse conditions (Robo3D)",
        "",
        "Each probe trained on a rig's clean train split is also evaluated on that rig's val split captured "
        f"under each condition (the same {rob.scenes} val scenes and trajectories; conditions and "
        f"severities: {levels}; `tolid_sim/conditions/registry.py` cites their parameters). Robo3D's "
        "metrics (Kong et al., ICCV 2023, `docs/GET_STARTED.md`): corruption error CE_i = sum_l (1 - "
        f"mIoU_i,l) / sum_l (1 - mIoU_i,l of {rob.baseline}) (lower is better; {rob.baseline} is 100 % by "
        "definition), resilience rate RR_i = sum_l mIoU_i,l / (L_i x clean mIoU) (higher is better), mCE "
        f"and mRR their means over the {len(rob.levels)} condition(s); L_i is the number of severities "
        "evaluated for condition i. The same linear-probe protocol for every backbone; mIoU of the whole "
        "val split as above.",
        "",
    ]
    notes = []
    if partial or len(rob.levels) != 8:
        notes.append(
            f"Robo3D scores 8 corruptions at 3 severities each; this study has {len(rob.levels)} condition(s)"
            + (f" and fewer severities for {', '.join(partial)}" if partial else "")
            + ", so its mCE and mRR are not comparable with Robo3D's tables."
        )
    if rob.scenes < MIN_JUDGED_SCENES:
        notes.append(
            f"With only {rob.scenes} val scene(s) the 95 % intervals (paired scene bootstrap, "
            f"{rob.draws} draws) are coarse and tend to be too narrow."
        )
    if any("random teacher" in n for n in backbones):
        notes.append(
            "The random-teacher row distils an untrained ViT: its robustness is not evidence for the method."
        )
    if notes:
        lines += [" ".join(notes), ""]
    for a, rig in enumerate(rob.rigs):
        head = ["clean mIoU"] + [f"{c} {m}" for c in rob.levels for m in ("CE", "RR")]
        head += ["mCE", "mRR", "mCE over probe seeds"]
        lines += [f"### {rig}", "", "| backbone | " + " | ".join(head) + " |", "|---|" + "---:|" * len(head)]
        for n in rob.backbones:
            sc, iv, seeds = rob.scores(n), rob.intervals(n), rob.scores(n, "seeds")
            cells = [_percent_cell(rob.miou[n][a, 0], iv["miou"][a, 0])]
            for i in range(len(rob.levels)):
                cells += [_percent_cell(sc[k][a, i], iv[k][a, i]) for k in ("ce", "rr")]
            cells += [_percent_cell(sc[k][a], iv[k][a]) for k in ("mce", "mrr")]
            per_seed = 100 * seeds["mce"][:, a]
            cells.append(f"{_pct(float(per_seed.min()), False)} - {_pct(float(per_seed.max()), False)}")
            lines.append(f"| {n} | " + " | ".join(cells) + " |")
        lines += ["", f"mIoU (%) of the {rig} probes under each condition and severity:", ""]
        lines += ["| backbone | " + " | ".join(rob.columns) + " |", "|---|" + "---:|" * len(rob.columns)]
        for n in rob.backbones:
            iv = rob.intervals(n)["miou"]
            cells = [_percent_cell(v, lohi) for v, lohi in zip(rob.miou[n][a], iv[a], strict=True)]
            lines.append(f"| {n} | " + " | ".join(cells) + " |")
        lines.append("")
    return lines


def _plain(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, tuple):
        return list(value)
    return value


def _run_lines(result: StudyResult) -> list[str]:
    info, secs = result.info, result.seconds
    lines = ["## Run", ""]
    if info.get("command"):
        lines += [f"Command: `{info['command']}`", ""]
    total = sum(secs.values())
    lines += [
        f"Wall time: {total / 60:.1f} min (" + ", ".join(f"{k} {v:.0f} s" for k, v in secs.items()) + ").",
        "",
        f"Samples per rig: train {info.get('train_samples')}, val {info.get('val_samples')}.",
        "",
    ]
    if info.get("verify"):
        lines += _verify_table(info["verify"])
    for n, src in info.get("backbones", {}).items():
        lines.append(f"- {n}: {', '.join(src) if isinstance(src, list) else src}")
    return [*lines, ""]


def _verify_table(verified: dict[str, dict]) -> list[str]:
    """Markdown lines: each generated corpus' ``tolid-sim verify`` figures (all cameras together)."""
    lines = [
        "Generated corpora, `tolid-sim verify` (integrity and the consistency thresholds passed; LiDAR "
        "points against the stored depth and class images, all cameras):",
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
