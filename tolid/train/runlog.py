"""What a run leaves in its folder: ``config.yaml`` (resolved), ``run.json`` (the run record: corpora,
environment, warnings), ``train.log`` (the log), ``log.jsonl`` (one record per logged step: losses,
learning rate, momentum, gradient norm, throughput) and ``loss_curve.png``."""

from __future__ import annotations

import json
import logging
import math
from pathlib import Path
from typing import Any

import yaml

__all__ = ["JsonlLog", "write_run_record", "write_config", "attach_file_log", "plot_loss_curve", "read_jsonl"]

log = logging.getLogger("tolid.train")


def read_jsonl(path: str | Path) -> list[dict[str, Any]]:
    path = Path(path)
    if not path.exists():
        return []
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


class JsonlLog:
    """Append-only JSONL of step records (``step`` = optimiser steps done)."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)

    def truncate_after(self, step: int) -> None:
        """Drop records past ``step`` (written after the checkpoint a resumed run restarts from)."""
        kept = [r for r in read_jsonl(self.path) if r.get("step", 0) <= step]
        self.path.write_text("".join(json.dumps(r) + "\n" for r in kept))

    def write(self, record: dict[str, Any]) -> None:
        with self.path.open("a") as f:
            f.write(json.dumps(record) + "\n")


def write_config(run_dir: Path, resolved: dict[str, Any]) -> Path:
    path = run_dir / "config.yaml"
    path.write_text(yaml.safe_dump(resolved, sort_keys=False))
    return path


def write_run_record(run_dir: Path, record: dict[str, Any]) -> Path:
    path = run_dir / "run.json"
    path.write_text(json.dumps(record, indent=2, default=str) + "\n")
    return path


def attach_file_log(run_dir: Path) -> logging.Handler:
    """Send the ``tolid`` loggers (INFO and up) to ``RUN/train.log``; returns the handler to remove."""
    handler = logging.FileHandler(run_dir / "train.log")
    handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s"))
    root = logging.getLogger("tolid")
    root.addHandler(handler)
    if root.level == logging.NOTSET or root.level > logging.INFO:
        root.setLevel(logging.INFO)
    return handler


def _running_mean(values: list[float], window: int) -> list[float]:
    """Trailing mean over up to ``window`` values."""
    out, total = [], 0.0
    for i, v in enumerate(values):
        total += v
        if i >= window:
            total -= values[i - window]
        out.append(total / min(i + 1, window))
    return out


def plot_loss_curve(
    records: list[dict[str, Any]], path: str | Path, title: str = "TOLiD pretraining"
) -> Path:
    """Loss and learning rate against the step, saved as a small PNG: the per-step total loss (faint) and
    running means (over ``max(1, n // 20)`` logged steps) of the total, CLS and patch terms."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    steps = [r["step"] for r in records]
    window = max(1, len(records) // 20)
    fig, ax = plt.subplots(figsize=(6.0, 3.6), dpi=100)
    ax.plot(steps, [r.get("loss", math.nan) for r in records], "-", color="C0", alpha=0.25, lw=0.8)
    for key, style, colour in (("loss", "-", "C0"), ("loss_cls", ":", "C1"), ("loss_patch", "--", "C2")):
        ys = _running_mean([r.get(key, math.nan) for r in records], window)
        name = "total" if key == "loss" else key.replace("loss_", "")
        label = f"{name} (mean of {window})" if window > 1 else name
        ax.plot(steps, ys, style, color=colour, label=label)
    ax.set_xlabel("step")
    ax.set_ylabel("distillation loss")
    ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3)
    ax2 = ax.twinx()
    ax2.plot(steps, [r.get("lr", math.nan) for r in records], color="0.6", lw=0.8, label="lr")
    ax2.set_ylabel("learning rate", color="0.4")
    ax2.ticklabel_format(axis="y", style="sci", scilimits=(0, 0))
    lines = ax.get_legend_handles_labels()
    lines2 = ax2.get_legend_handles_labels()
    ax.legend(lines[0] + lines2[0], lines[1] + lines2[1], fontsize=8, loc="upper right")
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path)
    plt.close(fig)
    return path
