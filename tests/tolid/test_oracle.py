"""The oracle teacher: features from class and instance maps, checked against a hand computation."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from tolid.models.oracle import (
    INSTANCE_WEIGHT,
    NUM_CLASSES,
    ORACLE_SEED,
    OracleTeacher,
    class_codes,
    instance_codes,
)


def test_class_codes_are_orthonormal_and_fixed() -> None:
    c = class_codes(32, 48)
    assert c.shape == (32, 48)
    torch.testing.assert_close(c @ c.T, torch.eye(32), atol=1e-5, rtol=0)
    assert torch.equal(c, class_codes(32, 48))  # a function of the fixed seed only
    assert not torch.allclose(c, class_codes(32, 48, seed=ORACLE_SEED + 1))
    assert NUM_CLASSES == 32  # the nuScenes categories of the stored class images
    wide = class_codes(64, 48)  # more classes than dimensions: unit vectors
    torch.testing.assert_close(wide.norm(dim=1), torch.ones(64), atol=1e-5, rtol=0)


def test_instance_codes_unit_and_zero_for_background() -> None:
    e = instance_codes(np.array([0, 7, 9, 7]), 16)
    assert torch.equal(e[0], torch.zeros(16))
    torch.testing.assert_close(e[1:].norm(dim=1), torch.ones(3), atol=1e-6, rtol=0)
    assert torch.equal(e[1], e[3]) and not torch.allclose(e[1], e[2])


def test_two_class_image_matches_hand_computation() -> None:
    """4 x 4 image, 2 x 2 patches: columns 0-2 class 1, column 3 class 2; instance 7 on pixel (0, 0)."""
    dim, p = 48, 2
    classes = torch.ones(1, 4, 4, dtype=torch.int64)
    classes[0, :, 3] = 2
    instances = torch.zeros(1, 4, 4, dtype=torch.int64)
    instances[0, 0, 0] = 7
    cls, patches = OracleTeacher(dim, p)(classes, instances)
    c = class_codes(NUM_CLASSES, dim)
    e7 = instance_codes(np.array([7]), dim)[0]
    expected = torch.stack(
        [
            c[1] + INSTANCE_WEIGHT * e7 / 4,  # patch (0, 0): all class 1, one pixel of 4 in instance 7
            0.5 * c[1] + 0.5 * c[2],  # patch (0, 1): columns 2 (class 1) and 3 (class 2)
            c[1],  # patch (1, 0)
            0.5 * c[1] + 0.5 * c[2],  # patch (1, 1)
        ]
    )
    assert patches.shape == (1, 4, dim) and cls.shape == (1, dim)
    torch.testing.assert_close(patches[0], expected, atol=1e-6, rtol=0)
    torch.testing.assert_close(cls[0], expected.mean(0), atol=1e-6, rtol=0)
    # the class part of a patch is recoverable: its dot products with the codes are the class fractions
    fractions = patches[0] @ c[:3].T
    torch.testing.assert_close(fractions[1], torch.tensor([0.0, 0.5, 0.5]), atol=1e-5, rtol=0)


def test_views_are_independent_and_shape_checked() -> None:
    t = OracleTeacher(16, 2)
    a = torch.randint(0, 5, (1, 4, 4))
    b = torch.randint(0, 5, (1, 4, 4))
    ia = torch.randint(0, 3, (1, 4, 4))
    ib = torch.randint(0, 3, (1, 4, 4))
    _, both = t(torch.cat([a, b]), torch.cat([ia, ib]))
    _, one = t(b, ib)
    torch.testing.assert_close(both[1], one[0])
    with pytest.raises(ValueError, match="multiple of the patch size"):
        t(torch.zeros(1, 5, 4, dtype=torch.int64), torch.zeros(1, 5, 4, dtype=torch.int64))
    assert not t.train().training and not list(t.parameters())
