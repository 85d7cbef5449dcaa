"""Heads: the projector ``psi`` to the teacher width and the per-point segmentation head."""

from __future__ import annotations

from torch import Tensor, nn

__all__ = ["Projector", "SegHead"]


class Projector(nn.Module):
    """``psi: R^{C_S} -> R^{C_T}``, a linear map of student tokens ``(..., C_S)`` to ``(..., C_T)``."""

    def __init__(self, in_dim: int, out_dim: int) -> None:
        super().__init__()
        self.linear = nn.Linear(in_dim, out_dim)

    def forward(self, x: Tensor) -> Tensor:
        return self.linear(x)


class SegHead(nn.Module):
    """Per-point classifier ``BatchNorm1d -> Conv1d(1x1)`` on channels-first features ``(B, C, N)``.

    With ``zero_init`` the classifier starts at zero (the ScaLR linear-probing protocol).
    """

    def __init__(self, in_channels: int, num_classes: int, zero_init: bool = False) -> None:
        super().__init__()
        self.norm = nn.BatchNorm1d(in_channels)
        self.classifier = nn.Conv1d(in_channels, num_classes, 1)
        if zero_init:
            nn.init.zeros_(self.classifier.weight)
            nn.init.zeros_(self.classifier.bias)

    def forward(self, x: Tensor) -> Tensor:
        """``(B, C, N)`` -> logits ``(B, num_classes, N)``."""
        return self.classifier(self.norm(x))
