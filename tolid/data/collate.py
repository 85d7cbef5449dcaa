"""Collation: the points of a batch are concatenated (padding-free, ``B == 1`` with ``sample_idx``), the
views are flat over the batch, and the incidences refer to the concatenated points.

Shapes (``N`` points of all samples, ``k`` neighbours, ``V`` views, ``I`` incidences, ``S`` image side):
``feats (1, C_in, N)``, ``coords (1, N, 3)`` metres (augmented LiDAR frame), ``knn (1, N, k)`` indices into
the concatenation, ``sample_idx (N,)``, ``point_idx / view_idx / patch_idx (I,)``, ``uv (I, 2)`` pixels of
the ``S x S`` image, ``images (V, 3, S, S)`` uint8 (or None), ``oracle (V, 2, S, S)`` int32 simulator class
and instance ids of the crops (or None), ``view_sample (V,)``.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields, replace
from typing import Any

import numpy as np
import torch
from torch import Tensor

from tolid.models.frustum import FrustumIndex

__all__ = ["Batch", "Collator", "collate"]


@dataclass
class Batch:
    """A collated batch; see the module docstring for the shapes. ``meta`` holds one dict per sample
    (corpus, sample index, token, channels, the voxel ``inverse`` / ``keep`` maps, the augmentation)."""

    feats: Tensor
    coords: Tensor
    knn: Tensor
    sample_idx: Tensor
    point_offsets: Tensor
    point_idx: Tensor
    view_idx: Tensor
    patch_idx: Tensor
    uv: Tensor
    view_sample: Tensor
    images: Tensor | None
    labels: Tensor | None
    grid_hw: tuple[int, int]
    meta: list[dict[str, Any]] = field(default_factory=list)
    oracle: Tensor | None = None

    @property
    def num_samples(self) -> int:
        return int(self.point_offsets.numel() - 1)

    @property
    def num_views(self) -> int:
        return int(self.view_sample.numel())

    @property
    def num_points(self) -> int:
        return int(self.sample_idx.numel())

    def _map(self, fn) -> Batch:
        changes = {}
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, Tensor):
                changes[f.name] = fn(value)
        return replace(self, **changes)

    def to(self, device: torch.device | str, non_blocking: bool = False) -> Batch:
        return self._map(lambda t: t.to(device, non_blocking=non_blocking))

    def pin_memory(self) -> Batch:
        return self._map(lambda t: t.pin_memory())

    def frustum_index(self, validate: bool = False) -> FrustumIndex:
        """The incidence list of the batch (on the batch's device)."""
        return FrustumIndex.build(
            self.point_idx, self.view_idx, self.patch_idx, self.num_views, self.grid_hw,
            num_points=self.num_points, validate=validate,
        )  # fmt: skip

    def images_float(self, dtype: torch.dtype = torch.float32) -> Tensor:
        """``(V, 3, S, S)`` RGB in ``[0, 1]``."""
        if self.images is None:
            raise ValueError("this batch has no images")
        return self.images.to(dtype) / 255.0


def collate(items: list[dict[str, Any]], grid_hw: tuple[int, int]) -> Batch:
    """Concatenate dataset items (:class:`~tolid.data.dataset.CorpusDataset` outputs)."""
    feats, coords, knn, sidx, labels = [], [], [], [], []
    pidx, vidx, patch, uv, vsample, images, oracle = [], [], [], [], [], [], []
    offsets = [0]
    meta = []
    v = 0
    for s, item in enumerate(items):
        n = len(item["coords"])
        off = offsets[-1]
        feats.append(item["feats"])
        coords.append(item["coords"])
        knn.append(item["knn"] + off)
        sidx.append(np.full(n, s, dtype=np.int64))
        labels.append(item["labels"])
        for view in item["views"]:
            pidx.append(view.point_idx + off)
            vidx.append(np.full(len(view.point_idx), v, dtype=np.int64))
            patch.append(view.patch_idx)
            uv.append(view.uv)
            vsample.append(s)
            images.append(view.image)
            oracle.append(view.oracle)
            v += 1
        offsets.append(off + n)
        meta.append({
            "corpus": item.get("corpus", 0), "sample_index": item["sample_index"], "token": item["token"],
            "channels": [view.channel for view in item["views"]], "keep": item["keep"],
            "inverse": item["inverse"], "point_labels": item["point_labels"],
            "T_aug_from_lidar": item["T_aug_from_lidar"],
            "view_K": [view.K for view in item["views"]],
            "view_T_cam_from_points": [view.T_cam_from_points for view in item["views"]],
        })  # fmt: skip
    t = torch.from_numpy
    have_images = all(im is not None for im in images) and images
    have_labels = all(lab is not None for lab in labels)
    have_oracle = all(o is not None for o in oracle) and oracle
    return Batch(
        feats=t(np.concatenate(feats)).T.unsqueeze(0).contiguous(),
        coords=t(np.concatenate(coords)).unsqueeze(0),
        knn=t(np.concatenate(knn)).unsqueeze(0),
        sample_idx=t(np.concatenate(sidx)),
        point_offsets=torch.tensor(offsets, dtype=torch.int64),
        point_idx=t(np.concatenate(pidx)) if pidx else torch.zeros(0, dtype=torch.int64),
        view_idx=t(np.concatenate(vidx)) if vidx else torch.zeros(0, dtype=torch.int64),
        patch_idx=t(np.concatenate(patch)) if patch else torch.zeros(0, dtype=torch.int64),
        uv=t(np.concatenate(uv)) if uv else torch.zeros(0, 2),
        view_sample=torch.tensor(vsample, dtype=torch.int64),
        images=t(np.stack(images)) if have_images else None,
        labels=t(np.concatenate(labels).astype(np.int64)) if have_labels else None,
        grid_hw=grid_hw,
        meta=meta,
        oracle=t(np.stack(oracle)) if have_oracle else None,
    )


class Collator:
    """Picklable ``collate_fn`` for a ``DataLoader`` (binds the token grid)."""

    def __init__(self, grid_hw: tuple[int, int]) -> None:
        self.grid_hw = (int(grid_hw[0]), int(grid_hw[1]))

    def __call__(self, items: list[dict[str, Any]]) -> Batch:
        return collate(items, self.grid_hw)
