"""Learning-rate schedule: linear warmup then cosine decay (the paper: 5e-4 -> 1e-6, 10 % warmup)."""

from __future__ import annotations

import math

import torch

__all__ = ["warmup_cosine", "make_scheduler", "warmup_steps"]


def warmup_steps(total_steps: int, warmup_frac: float) -> int:
    """Number of warmup steps: ``round(warmup_frac * total_steps)``."""
    return int(round(warmup_frac * total_steps))


def warmup_cosine(step: int, total_steps: int, base_lr: float, min_lr: float, warmup_frac: float) -> float:
    """Learning rate of (0-based) optimiser step ``step``.

    Warmup: ``base_lr * (step + 1) / W`` for ``step < W``; then
    ``min_lr + (base_lr - min_lr) * (1 + cos(pi * t)) / 2`` with ``t`` going from 0 (step ``W``) to 1 (the
    last step, ``total_steps - 1``), and ``min_lr`` after that.
    """
    warm = warmup_steps(total_steps, warmup_frac)
    if step < warm:
        return base_lr * (step + 1) / warm
    span = total_steps - 1 - warm
    t = 1.0 if span <= 0 else min(max((step - warm) / span, 0.0), 1.0)
    return min_lr + 0.5 * (base_lr - min_lr) * (1.0 + math.cos(math.pi * t))


def make_scheduler(
    optimizer: torch.optim.Optimizer, total_steps: int, base_lr: float, min_lr: float, warmup_frac: float
) -> torch.optim.lr_scheduler.LambdaLR:
    """A ``LambdaLR`` following :func:`warmup_cosine` (the optimiser's groups start at ``base_lr``)."""

    def factor(step: int) -> float:
        return warmup_cosine(step, total_steps, base_lr, min_lr, warmup_frac) / base_lr

    return torch.optim.lr_scheduler.LambdaLR(optimizer, factor)
