"""WaffleIron point backbone (``L_theta`` in the TOLiD paper; Puy et al., ICCV 2023), pure PyTorch.

Tokens are channels-first ``(B, C, N)``; a 1x1 ``Conv1d`` is the per-point linear layer. Coordinates are
in metres in the LiDAR frame. Each layer is a SpatialMix (mean of the point features in each cell of a 2D
plane grid, depthwise 3x3 conv -> ReLU -> depthwise 3x3 conv, each point gathers its cell back) followed
by a ChannelMix (Conv1d -> ReLU -> Conv1d), both residual with LayerScale and DropPath:
``x <- x + DropPath(gamma * f(Norm(x)))``. The plane cycles with the layer index ``l``: ``l % 3 == 0``
projects along z (x-y grid), ``1`` along y (x-z grid), ``2`` along x (y-z grid).

Batching: ``B`` samples of ``N`` points each, ``(B, C, N)``; alternatively ``B == 1`` with the points of
several samples concatenated and a ``sample_idx (N,)`` (padding-free). Every grid reduction is per sample.
Features after any layer are available through :meth:`WaffleIron.run_layers`, so a caller can take
stages every ``D_w / J`` layers.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor, nn

__all__ = [
    "WaffleIron",
    "WaffleIronGrids",
    "PointEmbedding",
    "SpatialMix",
    "ChannelMix",
    "knn_indices",
    "knn_indices_batched",
    "PLANES",
]

# Axis pairs of the 2D planes, cycled with the layer index: x-y (along z), x-z (along y), y-z (along x).
PLANES: tuple[tuple[int, int], ...] = ((0, 1), (0, 2), (1, 2))


def knn_indices(points: np.ndarray | Tensor, k: int) -> Tensor:
    """Indices of the ``k`` nearest neighbours of every point, itself excluded (scipy cKDTree).

    Args:
        points: ``(N, 3)`` coordinates in metres, ``N > k``.
        k: number of neighbours (16 in WaffleIron).

    Returns:
        ``(N, k)`` int64 tensor, neighbours sorted by distance. With duplicated points the point itself
        is removed wherever it appears among the ``k + 1`` nearest.
    """
    from scipy.spatial import cKDTree

    pts = points.detach().cpu().numpy() if isinstance(points, Tensor) else np.asarray(points)
    pts = np.asarray(pts, dtype=np.float64)
    n = pts.shape[0]
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError(f"points must be (N, 3), got {pts.shape}")
    if n <= k:
        raise ValueError(f"need more than k={k} points for a kNN graph, got {n}")
    _, idx = cKDTree(pts).query(pts, k=k + 1)
    idx = np.asarray(idx, dtype=np.int64)
    is_self = idx == np.arange(n)[:, None]
    no_self = ~is_self.any(axis=1)
    is_self[no_self, -1] = True  # drop the farthest where self was not among the k + 1 (duplicates)
    first = is_self.cumsum(axis=1) == 1
    drop = is_self & first  # exactly one dropped entry per row
    return torch.from_numpy(idx[~drop].reshape(n, k))


def knn_indices_batched(points: np.ndarray | Tensor, k: int) -> Tensor:
    """:func:`knn_indices` for ``(B, N, 3)`` points; returns ``(B, N, k)`` indices local to each sample."""
    return torch.stack([knn_indices(p, k) for p in points])


@dataclass(frozen=True)
class WaffleIronGrids:
    """The field of view (metres) and the number of cells along each axis of the 2D plane grids.

    ``cell = floor((p - fov_min) / (fov_max - fov_min) * grid)``; WI-48-768 (ScaLR): FOV
    ``[-64, 64] x [-64, 64] x [-8, 8]`` m and ``(256, 256, 32)`` cells (0.5 m). The data pipelines crop the
    points outside the FOV (:func:`tolid.data.voxel.fov_mask`, as WaffleIron / ScaLR), so the clamp to the
    grid in :meth:`WaffleIron.prepare` only guards callers that feed raw points.
    """

    fov_min: tuple[float, float, float] = (-64.0, -64.0, -8.0)
    fov_max: tuple[float, float, float] = (64.0, 64.0, 8.0)
    grid: tuple[int, int, int] = (256, 256, 32)

    def plane_shape(self, plane: int) -> tuple[int, int]:
        a, b = PLANES[plane]
        return self.grid[a], self.grid[b]


class ChannelNorm(nn.Module):
    """LayerNorm over the channels of ``(B, C, N)`` tokens (per point)."""

    def __init__(self, channels: int) -> None:
        super().__init__()
        self.norm = nn.LayerNorm(channels)

    def forward(self, x: Tensor) -> Tensor:
        return self.norm(x.transpose(1, 2)).transpose(1, 2)


def make_norm(channels: int, layer_norm: bool) -> nn.Module:
    return ChannelNorm(channels) if layer_norm else nn.BatchNorm1d(channels)


OFFICIAL_LAYER_SCALE_BOUND = 1.0
"""The official WaffleIron LayerScale is a depthwise ``Conv1d(C, C, 1, groups=C, bias=False)`` left at
PyTorch's default initialisation (``kaiming_uniform_(a=sqrt(5))`` on a fan-in of 1): every channel's scale
is drawn from ``U(-1, 1)`` (waffleiron/backbone.py, ``ChannelMix.scale`` / ``SpatialMix.scale``)."""


class LayerScale(nn.Module):
    """Per-channel scale ``gamma (C,)`` of ``(B, C, N)`` tokens.

    ``init``: a constant initial value, or ``None`` for the official WaffleIron initialisation,
    ``gamma ~ U(-1, 1)`` per channel (:data:`OFFICIAL_LAYER_SCALE_BOUND`), drawn from the global RNG.
    """

    def __init__(self, channels: int, init: float | None) -> None:
        super().__init__()
        if init is None:
            bound = OFFICIAL_LAYER_SCALE_BOUND
            self.gamma = nn.Parameter(torch.empty(channels).uniform_(-bound, bound))
        else:
            self.gamma = nn.Parameter(torch.full((channels,), float(init)))

    def forward(self, x: Tensor) -> Tensor:
        return x * self.gamma.view(1, -1, 1)


class DropPath(nn.Module):
    """Stochastic depth per sample; with ``sample_idx`` each concatenated sample is dropped as a whole."""

    def __init__(self, prob: float) -> None:
        super().__init__()
        self.prob = float(prob)

    def forward(self, x: Tensor, sample_idx: Tensor | None = None, num_samples: int = 1) -> Tensor:
        if not self.training or self.prob == 0.0:
            return x
        keep = 1.0 - self.prob
        if sample_idx is None:
            mask = x.new_empty(x.shape[0], 1, 1).bernoulli_(keep)
        else:
            mask = x.new_empty(num_samples).bernoulli_(keep)[sample_idx].view(1, 1, -1)
        return x * mask / keep


@dataclass
class PlaneCells:
    """Flat cell ids of every point in one plane: ``cell (B*N,)`` in ``[0, num_samples * Ga * Gb)``
    (sample-major), their counts ``(num_samples * Ga * Gb,)`` and the grid ``(num_samples, Ga, Gb)``."""

    cell: Tensor
    counts: Tensor
    shape: tuple[int, int, int]


class PointEmbedding(nn.Module):
    """Point embedding: ``Conv1d(BN(x))`` concatenated with a kNN neighbourhood branch, merged by
    ``Conv1d(2C -> C)``.

    Neighbourhood branch: ``x_j - x_i`` for the ``k`` neighbours ``j`` of ``i`` (self excluded),
    BN2d -> 1x1 Conv2d -> BN2d -> ReLU -> 1x1 Conv2d, max over the neighbours.
    """

    def __init__(self, in_channels: int, channels: int) -> None:
        super().__init__()
        self.norm = nn.BatchNorm1d(in_channels)
        self.point = nn.Conv1d(in_channels, channels, 1)
        self.neighbours = nn.Sequential(
            nn.BatchNorm2d(in_channels),
            nn.Conv2d(in_channels, channels, 1, bias=False),
            nn.BatchNorm2d(channels),
            nn.ReLU(inplace=True),
            nn.Conv2d(channels, channels, 1, bias=False),
        )
        self.merge = nn.Conv1d(2 * channels, channels, 1)

    def forward(self, feats: Tensor, knn: Tensor) -> Tensor:
        """``feats (B, C_in, N)``, ``knn (B, N, k)`` sample-local neighbour indices -> ``(B, C, N)``."""
        x = self.norm(feats)
        B, C, N = x.shape
        k = knn.shape[-1]
        flat = knn.reshape(B, 1, N * k).expand(B, C, N * k)
        neigh = torch.gather(x, 2, flat).view(B, C, N, k) - x.unsqueeze(-1)  # (B, C_in, N, k)
        local = self.neighbours(neigh).amax(dim=-1)  # (B, C, N)
        return self.merge(torch.cat([self.point(x), local], dim=1))


class SpatialMix(nn.Module):
    """Token mixing on one 2D plane: flatten (cell mean) -> depthwise conv -> ReLU -> depthwise conv ->
    inflate (gather), residual with LayerScale and DropPath."""

    def __init__(
        self, channels: int, layer_norm: bool, layer_scale_init: float | None, drop_path: float
    ) -> None:
        super().__init__()
        self.norm = make_norm(channels, layer_norm)
        self.ffn = nn.Sequential(
            nn.Conv2d(channels, channels, 3, padding=1, groups=channels),
            nn.ReLU(inplace=True),
            nn.Conv2d(channels, channels, 3, padding=1, groups=channels),
        )
        self.scale = LayerScale(channels, layer_scale_init)
        self.drop_path = DropPath(drop_path)

    def forward(self, x: Tensor, cells: PlaneCells, sample_idx: Tensor | None, num_samples: int) -> Tensor:
        B, C, N = x.shape
        y = self.norm(x).permute(0, 2, 1).reshape(B * N, C)  # (B*N, C)
        S, Ga, Gb = cells.shape
        grid = y.new_zeros(S * Ga * Gb, C).index_add_(0, cells.cell, y)
        grid = grid / cells.counts.clamp(min=1).to(y.dtype).unsqueeze(1)  # flatten: cell means
        grid = self.ffn(grid.view(S, Ga, Gb, C).permute(0, 3, 1, 2))  # (S, C, Ga, Gb)
        y = grid.permute(0, 2, 3, 1).reshape(S * Ga * Gb, C).index_select(0, cells.cell)  # inflate
        y = y.view(B, N, C).permute(0, 2, 1)
        return x + self.drop_path(self.scale(y), sample_idx, num_samples)


class ChannelMix(nn.Module):
    """Per-point MLP ``Conv1d(C -> C) -> ReLU -> Conv1d(C -> C)``, residual with LayerScale and DropPath."""

    def __init__(
        self, channels: int, layer_norm: bool, layer_scale_init: float | None, drop_path: float
    ) -> None:
        super().__init__()
        self.norm = make_norm(channels, layer_norm)
        self.mlp = nn.Sequential(
            nn.Conv1d(channels, channels, 1),
            nn.ReLU(inplace=True),
            nn.Conv1d(channels, channels, 1),
        )
        self.scale = LayerScale(channels, layer_scale_init)
        self.drop_path = DropPath(drop_path)

    def forward(self, x: Tensor, sample_idx: Tensor | None, num_samples: int) -> Tensor:
        return x + self.drop_path(self.scale(self.mlp(self.norm(x))), sample_idx, num_samples)


class WaffleIronLayer(nn.Module):
    """SpatialMix on plane ``plane`` then ChannelMix."""

    def __init__(
        self, channels: int, plane: int, layer_norm: bool, layer_scale_init: float | None, drop_path: float
    ) -> None:
        super().__init__()
        self.plane = plane
        self.spatial = SpatialMix(channels, layer_norm, layer_scale_init, drop_path)
        self.channel = ChannelMix(channels, layer_norm, layer_scale_init, drop_path)

    def forward(
        self, x: Tensor, cells: Sequence[PlaneCells], sample_idx: Tensor | None, num_samples: int
    ) -> Tensor:
        x = self.spatial(x, cells[self.plane], sample_idx, num_samples)
        return self.channel(x, sample_idx, num_samples)


class WaffleIron(nn.Module):
    """WaffleIron backbone ``L_theta``: point embedding and ``depth`` layers of width ``width``.

    Args:
        in_channels: point feature channels (5: intensity, x, y, z, range).
        depth: number of layers ``D_w`` (48 in the paper).
        width: feature width ``C_w`` (768 in the paper).
        grids: field of view and cells per axis.
        layer_norm: LayerNorm over channels instead of BatchNorm1d in the layers (ScaLR's WI-48-768).
        layer_scale_init: initial LayerScale value, or ``None`` for the official ``U(-1, 1)`` draw
            (:class:`LayerScale`).
        drop_path: stochastic-depth rate of every SpatialMix and ChannelMix residual branch, the same in
            all layers as in the official WaffleIron (``WaffleIron(..., drop_path_prob)`` hands one rate to
            every layer); :meth:`set_drop_path` changes it (finetuning: ScaLR's 0.2).

    Call :meth:`forward` for the whole backbone, or :meth:`prepare` / :meth:`embed` /
    :meth:`run_layers` to advance a few layers at a time.
    """

    def __init__(
        self,
        in_channels: int = 5,
        depth: int = 48,
        width: int = 768,
        grids: WaffleIronGrids | None = None,
        layer_norm: bool = False,
        layer_scale_init: float | None = 1e-5,
        drop_path: float = 0.0,
    ) -> None:
        super().__init__()
        self.in_channels = in_channels
        self.depth = depth
        self.width = width
        self.grids = grids or WaffleIronGrids()
        g = self.grids
        self.register_buffer("fov_min", torch.tensor(g.fov_min, dtype=torch.float32), persistent=False)
        self.register_buffer("fov_max", torch.tensor(g.fov_max, dtype=torch.float32), persistent=False)
        self.register_buffer("grid_size", torch.tensor(g.grid, dtype=torch.int64), persistent=False)
        self.embedding = PointEmbedding(in_channels, width)
        self.layers = nn.ModuleList(
            WaffleIronLayer(width, i % len(PLANES), layer_norm, layer_scale_init, drop_path)
            for i in range(depth)
        )

    def set_drop_path(self, rate: float) -> None:
        """Set the stochastic-depth rate of every layer's two residual branches to ``rate`` (in ``[0, 1)``);
        it acts in training mode only."""
        if not 0.0 <= rate < 1.0:
            raise ValueError(f"drop-path rate must be in [0, 1), got {rate}")
        for module in self.layers.modules():
            if isinstance(module, DropPath):
                module.prob = float(rate)

    def prepare(
        self, coords: Tensor, sample_idx: Tensor | None = None, num_samples: int | None = None
    ) -> list[PlaneCells]:
        """Cell ids of every point in the three planes.

        Args:
            coords: ``(B, N, 3)`` point coordinates in metres (LiDAR frame).
            sample_idx: ``(N,)`` sample of each point when ``B == 1`` holds concatenated samples.
            num_samples: number of concatenated samples (computed from ``sample_idx`` if omitted).
        """
        B, N, _ = coords.shape
        scale = self.grid_size.to(coords.dtype) / (self.fov_max - self.fov_min).to(coords.dtype)
        ijk = torch.floor((coords - self.fov_min.to(coords.dtype)) * scale).long()
        ijk = torch.minimum(ijk.clamp(min=0), self.grid_size - 1).reshape(B * N, 3)
        if sample_idx is None:
            samples = torch.arange(B, device=coords.device).repeat_interleave(N)
            num = B
        else:
            if B != 1:
                raise ValueError("sample_idx requires B == 1 (concatenated samples)")
            samples = sample_idx
            num = int(sample_idx.max()) + 1 if num_samples is None else num_samples
        out = []
        for plane, (a, b) in enumerate(PLANES):
            ga, gb = self.grids.plane_shape(plane)
            cell = (samples * ga + ijk[:, a]) * gb + ijk[:, b]
            counts = torch.bincount(cell, minlength=num * ga * gb)
            out.append(PlaneCells(cell, counts, (num, ga, gb)))
        return out

    def embed(self, feats: Tensor, knn: Tensor) -> Tensor:
        """``feats (B, C_in, N)``, ``knn (B, N, k)`` -> tokens ``(B, C_w, N)`` before the first layer."""
        return self.embedding(feats, knn)

    def run_layers(
        self,
        x: Tensor,
        cells: Sequence[PlaneCells],
        start: int,
        stop: int,
        sample_idx: Tensor | None = None,
    ) -> Tensor:
        """Apply layers ``start .. stop - 1`` to tokens ``x (B, C_w, N)``."""
        num_samples = cells[0].shape[0]
        for layer in self.layers[start:stop]:
            x = layer(x, cells, sample_idx, num_samples)
        return x

    def forward(
        self,
        feats: Tensor,
        coords: Tensor,
        knn: Tensor,
        sample_idx: Tensor | None = None,
        return_layers: Sequence[int] = (),
    ) -> Tensor | tuple[Tensor, list[Tensor]]:
        """Full backbone.

        Args:
            feats: ``(B, C_in, N)`` point features.
            coords: ``(B, N, 3)`` coordinates in metres for the grids.
            knn: ``(B, N, k)`` neighbour indices, local to each of the ``B`` rows (see :func:`knn_indices`).
            sample_idx: see :meth:`prepare`.
            return_layers: also return the features after these layers (``l`` = after ``l`` layers,
                ``0`` = the embedding).

        Returns:
            ``(B, C_w, N)`` features, and the list of requested intermediate features if any.
        """
        cells = self.prepare(coords, sample_idx)
        x = self.embed(feats, knn)
        wanted = sorted(set(return_layers))
        taken: dict[int, Tensor] = {}
        if 0 in wanted:
            taken[0] = x
        done = 0
        for stop in [*[w for w in wanted if w > 0], self.depth]:
            x = self.run_layers(x, cells, done, stop, sample_idx)
            done = stop
            taken[stop] = x
        if return_layers:
            return x, [taken[i] for i in return_layers]
        return x
