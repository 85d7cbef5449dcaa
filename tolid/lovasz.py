"""Lovász-softmax loss (Berman et al., CVPR 2018): a convex surrogate of the per-class Jaccard loss.

For class c with ground-truth mask g and predicted probabilities p_c, the errors e = |g − p_c| sorted in
decreasing order are weighted by the discrete gradient of the Jaccard loss along that order; the loss
is the mean over the classes present in the batch. On one-hot predictions it equals mean(1 − IoU_c).
"""

from __future__ import annotations

import torch
from torch import Tensor


def _jaccard_gradient(gt_sorted: Tensor) -> Tensor:
    """(N,) gradient of the Jaccard loss w.r.t. the sorted errors, for a sorted binary mask."""
    total = gt_sorted.sum()
    intersection = total - gt_sorted.cumsum(0)
    union = total + (1.0 - gt_sorted).cumsum(0)
    jaccard = 1.0 - intersection / union
    if gt_sorted.numel() > 1:
        jaccard[1:] = jaccard[1:] - jaccard[:-1]
    return jaccard


def lovasz_softmax(probs: Tensor, labels: Tensor, ignore_index: int = 255) -> Tensor:
    """Lovász-softmax of (N, C) class probabilities against (N,) labels; ignored labels are dropped."""
    keep = labels != ignore_index
    probs, labels = probs[keep], labels[keep]
    if labels.numel() == 0:
        return probs.sum() * 0.0
    losses = []
    for c in torch.unique(labels).tolist():
        fg = (labels == c).to(probs.dtype)
        errors = (fg - probs[:, c]).abs()
        errors_sorted, order = torch.sort(errors, descending=True)
        losses.append(torch.dot(errors_sorted, _jaccard_gradient(fg[order])))
    return torch.stack(losses).mean()
