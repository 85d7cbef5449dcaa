"""Point-cloud augmentations of the TOLiD pretraining (rotation about z, XY flips, isotropic scale).

An augmentation is one ``(4, 4)`` similarity ``A = T_aug_from_lidar`` (rotation, reflections and a scale
about the LiDAR origin). Points become ``p' = A p``; every camera calibration becomes
``T_cam_from_aug = T_cam_from_lidar @ A^-1``, so :func:`tolid_sim.geometry.project_points` of the
augmented points through the updated calibration gives exactly the pixels of the original points.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tolid_sim.geometry import transform_points, yaw_matrix

__all__ = ["AugmentParams", "sample_augmentation", "apply_augmentation", "camera_from_augmented"]


@dataclass(frozen=True)
class AugmentParams:
    """What :func:`sample_augmentation` draws.

    ``rotate_z``: uniform yaw in ``[0, 2 pi)``; ``flip_xy``: each of x and y negated with probability 1/2;
    ``scale``: isotropic factor uniform in ``[1 - scale, 1 + scale]`` (0 disables it).
    """

    rotate_z: bool = True
    flip_xy: bool = True
    scale: float = 0.1


def sample_augmentation(rng: np.random.Generator, params: AugmentParams) -> np.ndarray:
    """Draw ``A = T_aug_from_lidar`` ``(4, 4)`` float64: ``A[:3, :3] = s * F @ R_z`` (no translation)."""
    M = np.eye(3)
    if params.rotate_z:
        M = yaw_matrix(rng.uniform(0.0, 2.0 * np.pi)) @ M
    if params.flip_xy:
        flips = np.where(rng.random(2) < 0.5, -1.0, 1.0)
        M = np.diag([flips[0], flips[1], 1.0]) @ M
    if params.scale:
        M = rng.uniform(1.0 - params.scale, 1.0 + params.scale) * M
    A = np.eye(4)
    A[:3, :3] = M
    return A


def apply_augmentation(A: np.ndarray, points: np.ndarray) -> np.ndarray:
    """``(N, 3)`` LiDAR-frame points -> ``(N, 3)`` float32 augmented points ``A p``."""
    return transform_points(A, points).astype(np.float32)


def camera_from_augmented(T_cam_from_lidar: np.ndarray, A: np.ndarray) -> np.ndarray:
    """``T_cam_from_aug = T_cam_from_lidar @ A^-1`` (``A`` is a similarity, inverted in general form)."""
    return T_cam_from_lidar @ np.linalg.inv(A)
