"""Checkpoints of a run: ``RUN/checkpoints/step_XXXXXXXX.pt``, written atomically, the last K kept.

A checkpoint is a plain dict of tensors, numbers, strings, lists and dicts, so it loads with
``torch.load(weights_only=True)``: ``format``, ``step``, ``model``, ``optimizer``, ``scheduler``,
``standardizer``, ``scaler``, ``config`` (the resolved configuration), ``intensity`` (per-corpus mean and
std), ``world_size``.
"""

from __future__ import annotations

import os
import re
from pathlib import Path
from typing import Any

import torch
from torch import nn

from tolid.models.state import state_dict_mismatch
from tolid_sim.errors import UserError

__all__ = [
    "FORMAT",
    "checkpoint_dir",
    "list_checkpoints",
    "latest_checkpoint",
    "save_checkpoint",
    "load_checkpoint",
    "check_state_dict",
]

FORMAT = "tolid-pretrain-1"
_NAME = re.compile(r"^step_(\d{8})\.pt$")


def checkpoint_dir(run_dir: str | Path) -> Path:
    return Path(run_dir) / "checkpoints"


def list_checkpoints(run_dir: str | Path) -> list[Path]:
    """Checkpoints of a run, oldest first."""
    d = checkpoint_dir(run_dir)
    if not d.is_dir():
        return []
    return sorted(p for p in d.iterdir() if _NAME.match(p.name))


def latest_checkpoint(run_dir: str | Path) -> Path | None:
    found = list_checkpoints(run_dir)
    return found[-1] if found else None


def save_checkpoint(run_dir: str | Path, step: int, state: dict[str, Any], keep: int) -> Path:
    """Write ``state`` as the checkpoint of ``step`` (temporary file, then rename), then delete all but
    the ``keep`` newest checkpoints."""
    d = checkpoint_dir(run_dir)
    d.mkdir(parents=True, exist_ok=True)
    path = d / f"step_{step:08d}.pt"
    tmp = path.with_suffix(".pt.tmp")
    torch.save({"format": FORMAT, "step": int(step), **state}, tmp)
    os.replace(tmp, path)
    for old in list_checkpoints(run_dir)[:-keep]:
        old.unlink(missing_ok=True)
    return path


def load_checkpoint(path: str | Path) -> dict[str, Any]:
    """``torch.load(path, weights_only=True)`` on the CPU, with one-line errors."""
    path = Path(path)
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except FileNotFoundError:
        raise UserError(f"{path}: checkpoint not found") from None
    except Exception as err:  # noqa: BLE001 - unpickling errors have many types
        raise UserError(
            f"{path}: not a readable checkpoint ({type(err).__name__}: {str(err)[:200]})"
        ) from None
    if not isinstance(state, dict) or state.get("format") != FORMAT:
        raise UserError(f"{path}: not a TOLiD pretraining checkpoint (format {FORMAT})")
    return state


def check_state_dict(module: nn.Module, state: dict[str, torch.Tensor], what: str) -> None:
    """UserError naming the differing keys when ``state`` does not fit ``module``'s architecture."""
    parts = state_dict_mismatch(module.state_dict(), state)
    if parts:
        raise UserError("; ".join([f"{what} does not match the model architecture", *parts]))
