"""The LiDAR-only deployment model (Eq. 11) and the downstream heads.

``L_theta`` and ``G_phi`` are fed LiDAR-derived tokens in every view of the fixed rig (Frustum Pooling at
the input, Frustum Attention or the FP ablation at deeper stages, as in pretraining); the final student
tokens are lifted back to the points by masked (or naive) bilinear sampling, averaged over the views that
see each point, and concatenated with the point features: ``h_i = [f_i || r_i]`` with
``C = C_w + C_S`` channels. A point no view sees gets ``r_i = 0``.

Frozen (probing, adaptation), the coupled model stays in eval mode whatever ``train()`` is called with,
and its features are computed without gradients.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

from tolid.data.collate import Batch
from tolid.models import SegHead, TolidModel
from tolid.models.lifting import grid_coords_from_uv, lift_to_points
from tolid.models.vit import VIT_CONFIGS

__all__ = ["DeploymentModel", "MLPHead", "make_head"]


class DeploymentModel(nn.Module):
    """Per-point features ``[f_i || r_i]`` of a collated LiDAR-only batch.

    Args:
        tolid: the coupled model (its ``projector`` is not used).
        lift: ``"masked"`` (Eq. 11) or ``"naive"`` bilinear sampling of the token grids.
        frozen: no gradients and eval mode for the coupled model (linear probing, adaptation).
    """

    def __init__(self, tolid: TolidModel, lift: str = "masked", frozen: bool = True) -> None:
        super().__init__()
        if lift not in ("masked", "naive"):
            raise ValueError(f"lift must be 'masked' or 'naive', got {lift!r}")
        self.tolid = tolid
        self.lift = lift
        self.frozen = frozen
        self.patch_size = VIT_CONFIGS[tolid.cfg.student].patch_size
        if frozen:
            self.tolid.requires_grad_(False)
        self.train(False)

    @property
    def out_channels(self) -> int:
        return self.tolid.cfg.wi_width + self.tolid.cfg.student_dim

    def train(self, mode: bool = True) -> DeploymentModel:
        super().train(mode and not self.frozen)
        return self

    def forward(self, batch: Batch) -> tuple[Tensor, Tensor]:
        """``batch`` (``B == 1`` concatenated samples, all rig views) -> ``feats (N, C_w + C_S)`` and
        ``seen (N,)`` bool (the point projects into at least one view), on the model's device (the batch is
        moved there)."""
        batch = batch.to(next(self.tolid.parameters()).device)
        with torch.set_grad_enabled(torch.is_grad_enabled() and not self.frozen):
            return self._features(batch)

    def _features(self, batch: Batch) -> tuple[Tensor, Tensor]:
        m = self.tolid
        n = batch.num_points
        if batch.num_views == 0:  # no view sees any point: point features only
            cells = m.backbone.prepare(batch.coords, batch.sample_idx, batch.num_samples)
            x = m.backbone.run_layers(
                m.backbone.embed(batch.feats, batch.knn), cells, 0, m.cfg.wi_depth, batch.sample_idx
            )
            f = x[0].T
            seen = torch.zeros(n, dtype=torch.bool, device=f.device)
            return torch.cat([f, f.new_zeros(n, m.cfg.student_dim)], 1), seen
        index = batch.frustum_index()
        out = m(batch.feats, batch.coords, batch.knn, index, sample_idx=batch.sample_idx)
        grid_xy = grid_coords_from_uv(batch.uv.to(out.patches.dtype), self.patch_size)
        lifted, seen = lift_to_points(
            out.patches,
            out.mask,
            index.grid_hw,
            index.point_idx,
            index.view_idx,
            grid_xy,
            n,
            masked=self.lift == "masked",
        )
        f = out.point_feats[0].T  # (N, C_w)
        return torch.cat([f, lifted], dim=1), seen


class MLPHead(nn.Module):
    """Domain-adaptation head on ``(B, C, N)`` features: BN -> 1x1 conv (C -> H) -> BN -> ReLU -> 1x1 conv."""

    def __init__(self, in_channels: int, num_classes: int, hidden: int = 0) -> None:
        super().__init__()
        hidden = hidden or in_channels
        self.net = nn.Sequential(
            nn.BatchNorm1d(in_channels),
            nn.Conv1d(in_channels, hidden, 1),
            nn.BatchNorm1d(hidden),
            nn.ReLU(),
            nn.Conv1d(hidden, num_classes, 1),
        )

    def forward(self, x: Tensor) -> Tensor:
        return self.net(x)


def make_head(kind: str, in_channels: int, num_classes: int, hidden: int = 0) -> nn.Module:
    """``linear``: :class:`~tolid.models.SegHead` (BatchNorm + 1x1 conv, zero-initialised: the head ScaLR
    re-initialises for linear probing and finetuning alike); ``mlp``: :class:`MLPHead` (adaptation)."""
    if kind == "linear":
        return SegHead(in_channels, num_classes, zero_init=True)
    if kind == "mlp":
        return MLPHead(in_channels, num_classes, hidden)
    raise ValueError(f"unknown head {kind!r}")
