"""The coupled TOLiD model: WaffleIron ``L_theta`` interleaved with the student ViT ``G_phi``.

With ``J`` stages, ``D_w`` backbone layers and ``D_S`` student blocks, stage ``j`` (``0 <= j < J``)

1. advances ``L_theta`` by ``D_w / J`` layers (layers ``j*D_w/J .. (j+1)*D_w/J - 1``),
2. maps the point features to the token grids: Frustum Pooling (Eq. 3) at ``j = 0``, replacing the patch
   embedding (then CLS, positional embeddings and registers are added); Frustum Attention (Eqs. 4-6) at
   ``j > 0`` (or the FP ablation, :class:`~tolid.models.frustum.FrustumPoolingInject`),
3. runs student blocks ``j*D_S/J .. (j+1)*D_S/J - 1``.

So in the paper configuration (WI-48-768, ViT-B/14, ``J = 3``) FA sits before blocks 4 and 8 ("every 4th
ViT layer") and every backbone layer feeds the ViT. The final-norm student tokens are projected by
``psi`` to the teacher width. Downstream, :class:`tolid.downstream.deploy.DeploymentModel` lifts them to
the points (Eq. 11) and concatenates them with the last backbone features for its segmentation head.

Points are flat rows ``b * N + n`` of the ``(B, C_w, N)`` backbone output (or the ``N`` concatenated
points when ``sample_idx`` is used); views are flat over the batch (``V`` = all views of all samples),
and :class:`~tolid.models.frustum.FrustumIndex` holds the incidences between the two.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields
from typing import Any

import torch
from torch import Tensor, nn

from .frustum import FrustumAttention, FrustumIndex, FrustumPooling, FrustumPoolingInject
from .heads import Projector
from .vit import VIT_CONFIGS, DinoVisionTransformer, build_vit, normalize_images
from .waffleiron import WaffleIron, WaffleIronGrids

__all__ = ["TolidConfig", "TolidModel", "TolidOutput", "Teacher", "build_teacher", "count_parameters"]


@dataclass
class TolidConfig:
    """Configuration of the coupled model (and of the teacher it is distilled from).

    Backbone: ``in_channels``, ``wi_depth`` (``D_w``), ``wi_width`` (``C_w``), ``grids``,
    ``wi_layer_norm``, ``wi_layer_scale_init`` (``None``: the official ``U(-1, 1)`` draw),
    ``wi_drop_path``; ``knn_k`` is the neighbourhood size the
    data pipeline must use for the kNN indices. Student/teacher: ViT names of
    :func:`~tolid.models.vit.build_vit` and optional checkpoint paths. Coupling: ``num_stages`` (``J``),
    ``deep_op`` (``"fa"`` or ``"fp"`` for the ablation), ``fa_heads`` (``n_h``). Downstream: ``lift``
    (``"masked"``, Eq. 11, or ``"naive"``), the lifting the deployment model uses by default.
    ``img_size`` is the side of the (square) model input image; the token grid is ``img_size // p`` with
    ``p`` the student's patch size (14 for DINOv2; 8 for ``dino_vits8``, whose teacher must match).
    """

    in_channels: int = 5
    wi_depth: int = 48
    wi_width: int = 768
    grids: WaffleIronGrids = field(default_factory=WaffleIronGrids)
    wi_layer_norm: bool = True
    wi_layer_scale_init: float | None = None
    wi_drop_path: float = 0.0
    knn_k: int = 16
    student: str = "vitb14"
    teacher: str = "vitl14"
    student_checkpoint: str | None = None
    teacher_checkpoint: str | None = None
    num_stages: int = 3
    deep_op: str = "fa"
    fa_heads: int = 12
    lift: str = "masked"
    img_size: int = 518
    seed: int = 0

    @classmethod
    def paper(cls, **overrides: object) -> TolidConfig:
        """WI-48-768 (FOV +-64 m, z +-8 m, 0.5 m cells) with LayerNorm and the official LayerScale
        initialisation (``U(-1, 1)`` per channel, ``wi_layer_scale_init=None``) as in ScaLR's WI-48-768
        (``layernorm: True`` in configs/pretrain/WI_768_pretrain.yaml), ViT-B/14 student, ViT-L/14
        teacher, ``J = 3`` (FA before blocks 4 and 8, 12 heads), 518 x 518 input (37 x 37 tokens)."""
        return cls(**overrides)  # type: ignore[arg-type]

    @classmethod
    def tiny(cls, **overrides: object) -> TolidConfig:
        """CPU/test size: WaffleIron depth 4 width 32 (BatchNorm, LayerScale 1e-2; FOV +-32 m, z -4..6 m,
        64 x 64 x 10 cells of 1 m: on the shipped rigs' urban sweeps it keeps every labelled point within
        32 m of the sensor, and the grids cost little next to the points), ``vitt14``
        student (32-d, 4 blocks), ``vitm14`` teacher (48-d), ``J = 2``, 2 FA heads, 56 x 56 input
        (4 x 4 tokens), kNN ``k = 4``."""
        base: dict[str, object] = {
            "wi_depth": 4,
            "wi_width": 32,
            "grids": WaffleIronGrids((-32.0, -32.0, -4.0), (32.0, 32.0, 6.0), (64, 64, 10)),
            "wi_layer_norm": False,
            "wi_layer_scale_init": 1e-2,
            "knn_k": 4,
            "student": "vitt14",
            "teacher": "vitm14",
            "num_stages": 2,
            "fa_heads": 2,
            "img_size": 56,
        }
        base.update(overrides)
        return cls(**base)  # type: ignore[arg-type]

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> TolidConfig:
        """From a plain mapping (e.g. YAML); ``grids`` may be a mapping of :class:`WaffleIronGrids` fields.
        Unknown keys raise ``ValueError``."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"unknown TolidConfig fields: {unknown}")
        values = dict(data)
        grids = values.get("grids")
        if isinstance(grids, dict):
            values["grids"] = WaffleIronGrids(**{k: tuple(v) for k, v in grids.items()})
        return cls(**values)

    def to_dict(self) -> dict[str, Any]:
        """Plain mapping, inverse of :meth:`from_dict`."""
        return asdict(self)

    @property
    def grid_hw(self) -> tuple[int, int]:
        side = self.img_size // VIT_CONFIGS[self.student].patch_size
        return side, side

    @property
    def student_dim(self) -> int:
        return VIT_CONFIGS[self.student].embed_dim

    @property
    def teacher_dim(self) -> int:
        return VIT_CONFIGS[self.teacher].embed_dim

    def validate(self) -> None:
        """Raise ``ValueError`` on an inconsistent configuration."""
        for name in (self.student, self.teacher):
            if name not in VIT_CONFIGS:
                raise ValueError(f"unknown ViT {name!r}; choose from {sorted(VIT_CONFIGS)}")
        depth = VIT_CONFIGS[self.student].depth
        if self.num_stages < 1 or self.wi_depth % self.num_stages or depth % self.num_stages:
            raise ValueError(
                f"num_stages={self.num_stages} must divide the backbone depth {self.wi_depth} and the "
                f"student depth {depth}"
            )
        patch, teacher_patch = VIT_CONFIGS[self.student].patch_size, VIT_CONFIGS[self.teacher].patch_size
        if patch != teacher_patch:
            raise ValueError(
                f"student {self.student} (patch {patch}) and teacher {self.teacher} (patch {teacher_patch}) "
                "must share the token grid"
            )
        if self.img_size % patch:
            raise ValueError(f"img_size {self.img_size} is not a multiple of the patch size {patch}")
        if self.deep_op not in ("fa", "fp"):
            raise ValueError(f"deep_op must be 'fa' or 'fp', got {self.deep_op!r}")
        if self.lift not in ("masked", "naive"):
            raise ValueError(f"lift must be 'masked' or 'naive', got {self.lift!r}")
        if self.student_dim % self.fa_heads:
            raise ValueError(f"student width {self.student_dim} not divisible by fa_heads={self.fa_heads}")


@dataclass
class TolidOutput:
    """Outputs of :class:`TolidModel` (``V`` views, ``P = h*w`` patches).

    Attributes:
        cls: ``(V, C_S)`` final-norm student CLS tokens ``z_cls^S``.
        patches: ``(V, P, C_S)`` final-norm student patch tokens ``z_t^S``.
        cls_proj: ``(V, C_T)`` ``psi(z_cls^S)``.
        patch_proj: ``(V, P, C_T)`` ``psi(z_t^S)``.
        mask: ``(V, P)`` bool occupancy ``M``.
        point_feats: ``(B, C_w, N)`` backbone features after the last layer ``f_i``.
    """

    cls: Tensor
    patches: Tensor
    cls_proj: Tensor
    patch_proj: Tensor
    mask: Tensor
    point_feats: Tensor


class TolidModel(nn.Module):
    """``L_theta`` + Frustum modules + ``G_phi`` + ``psi``. The teacher is separate
    (:func:`build_teacher`); the downstream heads live in :mod:`tolid.downstream.deploy`.

    Submodules: ``backbone`` (:class:`WaffleIron`), ``student`` (:class:`DinoVisionTransformer`),
    ``pool`` (:class:`FrustumPooling`), ``inject`` (``J - 1`` :class:`FrustumAttention` or
    :class:`FrustumPoolingInject`), ``projector`` (:class:`Projector`). The student's ``patch_embed`` and
    ``mask_token`` are unused and frozen (``requires_grad=False``); every other parameter receives a
    gradient from the distillation loss.
    """

    def __init__(self, cfg: TolidConfig) -> None:
        super().__init__()
        cfg.validate()
        self.cfg = cfg
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(cfg.seed)
            self.backbone = WaffleIron(
                cfg.in_channels, cfg.wi_depth, cfg.wi_width, cfg.grids,
                cfg.wi_layer_norm, cfg.wi_layer_scale_init, cfg.wi_drop_path,
            )  # fmt: skip
            c_w, c_s = cfg.wi_width, cfg.student_dim
            self.pool = FrustumPooling(c_w, c_s)
            deep: list[nn.Module] = [
                FrustumAttention(c_w, c_s, cfg.fa_heads)
                if cfg.deep_op == "fa"
                else FrustumPoolingInject(c_w, c_s)
                for _ in range(cfg.num_stages - 1)
            ]
            self.inject = nn.ModuleList(deep)
            self.projector = Projector(c_s, cfg.teacher_dim)
        self.student: DinoVisionTransformer = build_vit(
            cfg.student, cfg.student_checkpoint, seed=cfg.seed + 1
        )
        # Frustum Pooling replaces the patch embedding, and nothing is masked: both stay in the state dict
        # (checkpoint layout) but are frozen, so that DDP sees no unused trainable parameters.
        self.student.patch_embed.requires_grad_(False)
        if self.student.cfg.has_mask_token:  # DINOv2 only (DINO v1 has none)
            self.student.mask_token.requires_grad_(False)

    def forward(
        self,
        feats: Tensor,
        coords: Tensor,
        knn: Tensor,
        index: FrustumIndex,
        sample_idx: Tensor | None = None,
    ) -> TolidOutput:
        """Run the coupled model.

        Args:
            feats: ``(B, C_in, N)`` point features (intensity, x, y, z, range).
            coords: ``(B, N, 3)`` point coordinates in metres (LiDAR frame) for the WaffleIron grids.
            knn: ``(B, N, k)`` sample-local neighbour indices (``k = cfg.knn_k``).
            index: incidences between the ``B*N`` flat points and the ``V`` views, grid ``index.grid_hw``.
            sample_idx: ``(N,)`` sample of each point when ``B == 1`` holds concatenated samples.
        """
        cfg = self.cfg
        J = cfg.num_stages
        wi_step = cfg.wi_depth // J
        vit_step = self.student.depth // J
        cells = self.backbone.prepare(coords, sample_idx)
        x = self.backbone.embed(feats, knn)
        B, C, N = x.shape
        r = self.student.num_prefix_tokens
        seq = mask = None
        for j in range(J):
            x = self.backbone.run_layers(x, cells, j * wi_step, (j + 1) * wi_step, sample_idx)
            f = x.permute(0, 2, 1).reshape(B * N, C)  # (B*N, C_w) rows = flat point index
            if j == 0:
                patches, mask = self.pool(f, index)
                seq = self.student.tokens_from_patches(patches, index.grid_hw)
            else:
                assert seq is not None
                patches, _ = self.inject[j - 1](seq[:, r:], f, index)
                seq = torch.cat([seq[:, :r], patches], dim=1)
            seq = self.student.forward_blocks(seq, j * vit_step, (j + 1) * vit_step)
        assert seq is not None and mask is not None
        tokens = self.student.split_tokens(seq)
        return TolidOutput(
            cls=tokens["cls"],
            patches=tokens["patches"],
            cls_proj=self.projector(tokens["cls"]),
            patch_proj=self.projector(tokens["patches"]),
            mask=mask,
            point_feats=x,
        )


class Teacher(nn.Module):
    """The frozen teacher ``T``: ImageNet-normalises ``(V, 3, H, W)`` RGB images in ``[0, 1]`` and returns
    final-norm ``cls (V, C_T)`` and ``patches (V, (H/p)(W/p), C_T)`` (``p`` its patch size: 14 for DINOv2, 8
    for ``dino_vits8``). Always in eval mode, no gradients."""

    def __init__(self, vit: DinoVisionTransformer) -> None:
        super().__init__()
        self.vit = vit
        self.vit.requires_grad_(False)
        self.train(False)

    def train(self, mode: bool = True) -> Teacher:
        super().train(False)
        return self

    @torch.no_grad()
    def forward(self, images: Tensor) -> tuple[Tensor, Tensor]:
        out = self.vit.forward_features(normalize_images(images))
        return out["cls"], out["patches"]


def build_teacher(cfg: TolidConfig) -> Teacher:
    """The frozen teacher of ``cfg`` (``cfg.teacher`` loaded from ``cfg.teacher_checkpoint`` if set)."""
    return Teacher(build_vit(cfg.teacher, cfg.teacher_checkpoint, seed=cfg.seed + 2))


def count_parameters(module: nn.Module, trainable_only: bool = False) -> int:
    """Number of parameters (works on the meta device)."""
    return sum(p.numel() for p in module.parameters() if p.requires_grad or not trainable_only)
