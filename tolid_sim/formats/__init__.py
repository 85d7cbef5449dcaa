"""Corpus formats (nuScenes, SemanticKITTI): writers and readers; no mujoco, no torch."""

from __future__ import annotations

from pathlib import Path

from ..errors import UserError

FORMATS = ("nuscenes", "semantickitti")


def open_corpus(kind: str, root: str | Path, **kwargs):
    """Reader for a corpus of ``kind`` at ``root`` (the trainer's ``nuscenes:DIR`` style arguments)."""
    if kind == "nuscenes":
        from .nuscenes import NuScenesReader

        return NuScenesReader(root, **kwargs)
    if kind == "semantickitti":
        from .semantickitti import SemanticKittiReader

        return SemanticKittiReader(root, **kwargs)
    raise UserError(f"unknown corpus format {kind!r}; expected one of {', '.join(FORMATS)}")
