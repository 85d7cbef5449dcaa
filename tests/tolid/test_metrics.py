"""Confusion matrix and mIoU against hand computations."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from tolid.metrics import ConfusionMatrix


def test_hand_made_confusion_matrix():
    cm = ConfusionMatrix(3)
    # truth 0: 3 right, 1 as class 1; truth 1: 2 right; truth 2: 1 right, 1 as class 0; two ignored points
    target = np.array([0, 0, 0, 0, 1, 1, 2, 2, 255, 255])
    pred = np.array([0, 0, 0, 1, 1, 1, 2, 0, 2, 1])
    cm.update(pred, target)
    np.testing.assert_array_equal(cm.matrix, [[3, 1, 0], [0, 2, 0], [1, 0, 1]])
    # IoU0 = 3 / (4 + 4 - 3) = 0.6; IoU1 = 2 / (2 + 3 - 2) = 2/3; IoU2 = 1 / (2 + 1 - 1) = 0.5
    np.testing.assert_allclose(cm.iou(), [0.6, 2 / 3, 0.5])
    assert cm.miou() == pytest.approx((0.6 + 2 / 3 + 0.5) / 3)
    assert cm.accuracy() == pytest.approx(6 / 8)


def test_absent_class_is_nan_and_skipped():
    cm = ConfusionMatrix(4)
    cm.update(torch.tensor([0, 1, 1]), torch.tensor([0, 1, 0]))
    iou = cm.iou()
    assert np.isnan(iou[2]) and np.isnan(iou[3])
    assert cm.miou() == pytest.approx((0.5 + 0.5) / 2)


def test_accumulates_over_batches_and_rejects_bad_classes(tmp_path):
    a, b = ConfusionMatrix(2), ConfusionMatrix(2)
    t = np.array([0, 1, 1, 0, 1])
    p = np.array([0, 1, 0, 0, 1])
    a.update(p, t)
    b.update(p[:2], t[:2])
    b.update(p[2:], t[2:])
    np.testing.assert_array_equal(a.matrix, b.matrix)
    with pytest.raises(ValueError, match="target class outside"):
        a.update(np.array([0]), np.array([5]))
    table = a.table(["road", "car"])
    assert "| road |" in table and "**mIoU**" in table
    a.save_png(tmp_path / "cm.png", ["road", "car"])
    assert (tmp_path / "cm.png").stat().st_size > 1000
