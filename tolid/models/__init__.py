"""TOLiD models: WaffleIron (``L_theta``), DINOv2 ViTs (``G_phi``, ``T``), Frustum operators, lifting, heads
and the coupled model."""

from .frustum import (
    FrustumAttention,
    FrustumIndex,
    FrustumPooling,
    FrustumPoolingInject,
    patch_index_from_uv,
)
from .heads import Projector, SegHead
from .lifting import bilinear_lift, grid_coords_from_uv, lift_to_points, mean_over_views
from .tolid import Teacher, TolidConfig, TolidModel, TolidOutput, build_teacher, count_parameters
from .vit import DinoVisionTransformer, ViTConfig, build_vit, normalize_images
from .waffleiron import WaffleIron, WaffleIronGrids, knn_indices, knn_indices_batched

__all__ = [
    "DinoVisionTransformer",
    "FrustumAttention",
    "FrustumIndex",
    "FrustumPooling",
    "FrustumPoolingInject",
    "Projector",
    "SegHead",
    "Teacher",
    "TolidConfig",
    "TolidModel",
    "TolidOutput",
    "ViTConfig",
    "WaffleIron",
    "WaffleIronGrids",
    "bilinear_lift",
    "build_teacher",
    "build_vit",
    "count_parameters",
    "grid_coords_from_uv",
    "knn_indices",
    "knn_indices_batched",
    "lift_to_points",
    "mean_over_views",
    "normalize_images",
    "patch_index_from_uv",
]
