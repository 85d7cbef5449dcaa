"""Lovász-softmax: equals mean(1 − IoU) on one-hot predictions, zero when perfect, differentiable."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from tolid.lovasz import lovasz_softmax
from tolid.metrics import ConfusionMatrix


def test_one_hot_equals_jaccard_loss():
    rng = np.random.default_rng(0)
    labels = torch.from_numpy(rng.integers(0, 4, 200))
    pred = torch.from_numpy(rng.integers(0, 4, 200))
    probs = torch.nn.functional.one_hot(pred, 4).double()
    cm = ConfusionMatrix(4)
    cm.update(pred, labels)
    present = np.unique(labels.numpy())
    expected = np.mean(1 - cm.iou()[present])
    assert lovasz_softmax(probs, labels).item() == pytest.approx(expected)


def test_perfect_and_ignored():
    labels = torch.tensor([0, 1, 2, 255])
    probs = torch.nn.functional.one_hot(torch.tensor([0, 1, 2, 0]), 3).float()
    assert lovasz_softmax(probs, labels).item() == pytest.approx(0.0)
    assert lovasz_softmax(probs, torch.full((4,), 255)).item() == 0.0


def test_gradient_flows():
    logits = torch.randn(50, 5, requires_grad=True)
    labels = torch.randint(0, 5, (50,))
    lovasz_softmax(logits.softmax(-1), labels).backward()
    assert logits.grad is not None and logits.grad.abs().sum() > 0
