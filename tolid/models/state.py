"""Comparing a checkpoint's state dict with a model's: which keys are missing, unexpected or mis-shaped."""

from __future__ import annotations

from collections.abc import Mapping

from torch import Tensor


def state_dict_mismatch(
    expected: Mapping[str, Tensor], state: Mapping[str, Tensor], shown: int = 5
) -> list[str]:
    """Human-readable differences (empty when ``state`` loads strictly into a model with ``expected``)."""
    missing = [k for k in expected if k not in state]
    unexpected = [k for k in state if k not in expected]
    shapes = [
        f"{k}: checkpoint {tuple(state[k].shape)} vs model {tuple(v.shape)}"
        for k, v in expected.items()
        if k in state and tuple(state[k].shape) != tuple(v.shape)
    ]
    parts = []
    if missing:
        parts.append(f"missing keys ({len(missing)}): {', '.join(missing[:shown])}")
    if unexpected:
        parts.append(f"unexpected keys ({len(unexpected)}): {', '.join(unexpected[:shown])}")
    if shapes:
        parts.append(f"shape mismatches ({len(shapes)}): {'; '.join(shapes[:shown])}")
    return parts
