"""Distillation losses (Eqs. 7-10 of the TOLiD paper) and the teacher-token standardiser (DUNE).

Shapes: ``V`` views, ``P = h*w`` patches, ``C_T`` teacher width. Student tokens are already projected by
``psi`` to ``C_T``.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import torch
import torch.distributed as dist
import torch.nn.functional as F
from torch import Tensor, nn

__all__ = [
    "dist_loss",
    "cls_loss",
    "masked_patch_loss",
    "distillation_loss",
    "DistillationLoss",
    "TeacherStandardizer",
    "cosine_momentum",
]


def dist_loss(p: Tensor, q: Tensor, beta: float = 1.0) -> Tensor:
    """Eq. 7 per token: ``0.5 * (1 - cos(p, q)) + 0.5 * SmoothL1(p, q)`` (SmoothL1 averaged over the
    channels, ``beta = 1``). ``p, q (..., C)`` -> ``(...)``."""
    cos = F.cosine_similarity(p, q, dim=-1)
    sl1 = F.smooth_l1_loss(p, q, reduction="none", beta=beta).mean(dim=-1)
    return 0.5 * (1.0 - cos) + 0.5 * sl1


def cls_loss(student_cls: Tensor, teacher_cls: Tensor) -> Tensor:
    """Eq. 8: ``L_dist(psi(z_cls^S), z_cls^T)`` averaged over the views; ``(V, C_T)`` each."""
    return dist_loss(student_cls, teacher_cls).mean()


def masked_patch_loss(student: Tensor, teacher: Tensor, mask: Tensor) -> Tensor:
    """Eq. 9: per view, the mean of ``L_dist`` over the occupied patches (``M_t^v = 1``); then the mean
    over the views with at least one occupied patch (0 if there is none).

    Unoccupied tokens are never read into the loss, so their values (even non-finite) do not matter.

    Args:
        student: ``(V, P, C_T)`` projected student patch tokens.
        teacher: ``(V, P, C_T)`` (standardised) teacher patch tokens.
        mask: ``(V, P)`` bool occupancy.
    """
    view, patch = mask.nonzero(as_tuple=True)
    if view.numel() == 0:
        return student.sum() * 0.0
    per_token = dist_loss(student[view, patch], teacher[view, patch])  # (K,)
    n_per_view = mask.sum(dim=1)  # (V,)
    weights = 1.0 / n_per_view[view].to(per_token.dtype)
    num_views = (n_per_view > 0).sum().to(per_token.dtype)
    return (per_token * weights).sum() / num_views


class DistillationLoss(NamedTuple):
    """``total = 0.5 * (cls + patch)`` (Eq. 10) and its two terms, all scalars."""

    total: Tensor
    cls: Tensor
    patch: Tensor


def distillation_loss(
    student_cls: Tensor, student_patches: Tensor, teacher_cls: Tensor, teacher_patches: Tensor, mask: Tensor
) -> DistillationLoss:
    """Eq. 10: ``L = 0.5 * (L_cls + L_patch)``.

    Args:
        student_cls: ``(V, C_T)`` projected student CLS tokens.
        student_patches: ``(V, P, C_T)`` projected student patch tokens.
        teacher_cls: ``(V, C_T)``; teacher_patches: ``(V, P, C_T)`` (standardised).
        mask: ``(V, P)`` bool occupancy ``M``.
    """
    lc = cls_loss(student_cls, teacher_cls)
    lp = masked_patch_loss(student_patches, teacher_patches, mask)
    return DistillationLoss(0.5 * (lc + lp), lc, lp)


def cosine_momentum(step: int, total_steps: int, start: float = 1.0, end: float = 0.001) -> float:
    """Cosine schedule from ``start`` (step 0) to ``end`` (step ``total_steps - 1`` and after)."""
    if total_steps <= 1:
        return end
    t = min(max(step, 0), total_steps - 1) / (total_steps - 1)
    return end + 0.5 * (start - end) * (1.0 + math.cos(math.pi * t))


class TeacherStandardizer(nn.Module):
    """Per-dimension standardisation of teacher tokens, separately for CLS and patch tokens (DUNE).

    Training mode: standardise with the current batch statistics (summed across processes with
    ``torch.distributed.all_reduce`` when a process group is initialised), then update the running
    statistics ``stat <- stat * (1 - m) + batch * m`` with ``m`` = :func:`cosine_momentum` at the
    current step (1.0 at step 0, so the first batch initialises them), and advance the step.
    Evaluation mode: standardise with the running statistics. ``x' = (x - mean) / (std + eps)``.

    Buffers: ``cls_mean``, ``cls_std``, ``patch_mean``, ``patch_std`` ``(C_T,)`` and ``step``.
    """

    def __init__(
        self,
        dim: int,
        total_steps: int,
        momentum_start: float = 1.0,
        momentum_end: float = 0.001,
        eps: float = 1e-6,
    ) -> None:
        super().__init__()
        self.total_steps = int(total_steps)
        self.momentum_start = momentum_start
        self.momentum_end = momentum_end
        self.eps = eps
        for kind in ("cls", "patch"):
            self.register_buffer(f"{kind}_mean", torch.zeros(dim))
            self.register_buffer(f"{kind}_std", torch.ones(dim))
        self.register_buffer("step", torch.zeros((), dtype=torch.long))

    def momentum(self, step: int | None = None) -> float:
        """Momentum ``m`` at ``step`` (default: the current one)."""
        s = int(self.step) if step is None else step
        return cosine_momentum(s, self.total_steps, self.momentum_start, self.momentum_end)

    @staticmethod
    def batch_stats(x: Tensor) -> tuple[Tensor, Tensor]:
        """Mean and (population) std over all rows of ``x (..., C)``, reduced across processes."""
        flat = x.detach().reshape(-1, x.shape[-1]).double()
        count = flat.new_tensor([float(flat.shape[0])])
        packed = torch.cat([flat.sum(0), (flat * flat).sum(0), count])
        if dist.is_available() and dist.is_initialized():
            dist.all_reduce(packed, op=dist.ReduceOp.SUM)
        c = flat.shape[1]
        n = packed[-1]
        mean = packed[:c] / n
        var = (packed[c : 2 * c] / n - mean * mean).clamp(min=0.0)
        return mean.to(x.dtype), var.sqrt().to(x.dtype)

    def _update(self, kind: str, mean: Tensor, std: Tensor, m: float) -> None:
        running_mean = getattr(self, f"{kind}_mean")
        running_std = getattr(self, f"{kind}_std")
        running_mean.mul_(1.0 - m).add_(mean.to(running_mean.dtype), alpha=m)
        running_std.mul_(1.0 - m).add_(std.to(running_std.dtype), alpha=m)

    def forward(self, cls: Tensor, patches: Tensor) -> tuple[Tensor, Tensor]:
        """``cls (V, C_T)``, ``patches (V, P, C_T)`` -> standardised tokens of the same shapes."""
        if self.training:
            cls_mean, cls_std = self.batch_stats(cls)
            patch_mean, patch_std = self.batch_stats(patches)
            with torch.no_grad():
                m = self.momentum()
                self._update("cls", cls_mean, cls_std, m)
                self._update("patch", patch_mean, patch_std, m)
                self.step.add_(1)
        else:
            cls_mean, cls_std = self.cls_mean.to(cls.dtype), self.cls_std.to(cls.dtype)
            patch_mean, patch_std = self.patch_mean.to(patches.dtype), self.patch_std.to(patches.dtype)
        cls_out = (cls - cls_mean) / (cls_std + self.eps)
        patch_out = (patches - patch_mean) / (patch_std + self.eps)
        return cls_out, patch_out
