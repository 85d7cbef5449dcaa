"""The pretrained (or randomly initialised) coupled model that downstream tasks start from.

``--run RUN`` is a pretraining run folder of ``tolid pretrain`` (``RUN/config.yaml``,
``RUN/checkpoints/step_XXXXXXXX.pt``); its last checkpoint gives the weights of ``L_theta``, the Frustum
modules and ``G_phi``, and its configuration gives the architecture and the data geometry (voxel size,
depth threshold, crop mode, image size) the deployment model must reproduce. Without a run, the same
architecture is built from a preset with its seeded random initialisation (the random-init baseline).
"""

from __future__ import annotations

import dataclasses
import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from tolid.models import TolidConfig, TolidModel
from tolid.models.vit import VIT_CONFIGS
from tolid.train import checkpoint as ckpt
from tolid.train.config import PretrainConfig, load_config, validate_config
from tolid_sim.errors import UserError

__all__ = ["Geometry", "Backbone", "load_backbone"]


@dataclass(frozen=True)
class Geometry:
    """How LiDAR sweeps are turned into network inputs and token grids (taken from the pretraining run).

    Attributes:
        voxel_size: voxel edge in metres.
        knn_k: neighbours per point for the WaffleIron embedding.
        img_size: side ``S`` of the square model image in pixels; the token grid is ``S / patch_size``.
        patch_size: ViT patch size in pixels.
        min_depth: a point is seen by a camera only beyond this depth (metres).
        crop: crop of each view before the resize to ``S x S`` (``tight``, ``square``, ``full``).
        min_crop: minimum crop side in source pixels.
        fov_min, fov_max: the WaffleIron grids' field of view (metres); points outside it are cropped from
            the network input (:meth:`tolid.downstream.data.LabelledCorpus.item`).
    """

    voxel_size: float = 0.1
    knn_k: int = 16
    img_size: int = 518
    patch_size: int = 14
    min_depth: float = 1.0
    crop: str = "tight"
    min_crop: int = 28
    fov_min: tuple[float, float, float] = (-64.0, -64.0, -8.0)
    fov_max: tuple[float, float, float] = (64.0, 64.0, 8.0)

    @property
    def grid_hw(self) -> tuple[int, int]:
        side = self.img_size // self.patch_size
        return side, side

    @property
    def fov(self) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        return self.fov_min, self.fov_max

    @classmethod
    def from_pretrain(cls, cfg: PretrainConfig) -> Geometry:
        m = cfg.tolid_config()
        d = cfg.data
        return cls(
            d.voxel_size,
            m.knn_k,
            m.img_size,
            VIT_CONFIGS[m.student].patch_size,
            d.min_depth,
            d.crop,
            d.min_crop,
            tuple(float(v) for v in m.grids.fov_min),  # type: ignore[arg-type]
            tuple(float(v) for v in m.grids.fov_max),  # type: ignore[arg-type]
        )


@dataclass
class Backbone:
    """A coupled model to deploy: the model (no segmentation head), its geometry and provenance.

    Attributes:
        model: :class:`TolidModel` (weights loaded, on the CPU).
        geometry: the data geometry of its pretraining.
        pretrained: whether weights came from a run (False: seeded random initialisation).
        source: run folder and checkpoint, or ``"random-init (<preset>)"``.
        config: the resolved pretraining configuration.
    """

    model: TolidModel
    geometry: Geometry
    pretrained: bool
    source: str
    config: dict[str, Any]


def _with_model_overrides(cfg: TolidConfig, deep_op: str | None, lift: str | None) -> TolidConfig:
    # Weights come from the run (or the seeded initialisation): never re-read the DINOv2 files.
    changes: dict[str, Any] = {"student_checkpoint": None, "teacher_checkpoint": None}
    if deep_op is not None:
        changes["deep_op"] = deep_op
    if lift is not None:
        changes["lift"] = lift
    return dataclasses.replace(cfg, **changes)


def load_backbone(
    run: str | Path | None,
    preset: str = "tiny",
    *,
    lift: str | None = None,
    deep_op: str | None = None,
    checkpoint: str | Path | None = None,
    overrides: list[str] | None = None,
) -> Backbone:
    """Load the last checkpoint of the run folder ``run`` (or ``checkpoint``), or build ``preset``'s model
    with its seeded random initialisation when ``run`` is None (``overrides``: pretraining config
    ``key=value`` overrides of the preset, e.g. those a study pretrains with: one architecture for both).

        ``lift`` (``masked``/``naive``) may always be chosen; ``deep_op`` (``fa``/``fp``) changes the
        architecture, so with a run it must match the pretrained one. Problems are one-line UserErrors: a
        folder that is not a run, a run without a checkpoint, an unreadable or mismatching checkpoint.
    """
    for name, value, allowed in (("lift", lift, ("masked", "naive")), ("deep_op", deep_op, ("fa", "fp"))):
        if value is not None and value not in allowed:
            raise UserError(f"--{name.replace('_', '-')} {value!r}: expected one of {', '.join(allowed)}")
    if run is None:
        cfg = load_config(preset, overrides)
        mcfg = _with_model_overrides(cfg.tolid_config(), deep_op, lift)
        model = TolidModel(mcfg)
        return Backbone(model, Geometry.from_pretrain(cfg), False, f"random-init ({preset})", cfg.resolved())
    run_dir = Path(run)
    if not run_dir.is_dir():
        raise UserError(f"--run {run_dir}: not a folder (expected a `tolid pretrain --out` run folder)")
    path = Path(checkpoint) if checkpoint is not None else ckpt.latest_checkpoint(run_dir)
    if path is None:
        raise UserError(
            f"--run {run_dir}: no checkpoint in {ckpt.checkpoint_dir(run_dir)} (did the pretraining "
            "run save one? checkpoints are written every checkpoint_every steps and at the end)"
        )
    state = ckpt.load_checkpoint(path)
    raw = state.get("config")
    if not isinstance(raw, dict):
        raise UserError(f"{path}: the checkpoint holds no run configuration")
    cfg = validate_config(raw, str(path))
    pretrained_cfg = cfg.tolid_config()
    if deep_op is not None and deep_op != pretrained_cfg.deep_op:
        raise UserError(
            f"--deep-op {deep_op}: the run was pretrained with deep_op={pretrained_cfg.deep_op}; the "
            "deeper-stage operator is part of the architecture (pretrain with model.deep_op=... to ablate it)"
        )
    mcfg = _with_model_overrides(pretrained_cfg, None, lift)
    vit_log = logging.getLogger("tolid.models.vit")
    level = vit_log.level
    vit_log.setLevel(logging.ERROR)  # "no checkpoint, random initialisation": the run's weights follow
    try:
        model = TolidModel(mcfg)
    finally:
        vit_log.setLevel(level)
    # runs saved before the coupled model lost its (never used) segmentation head may still hold it
    weights = {k: v for k, v in state["model"].items() if not k.startswith("seg_head.")}
    ckpt.check_state_dict(model, weights, f"checkpoint {path}")
    model.load_state_dict(weights)
    return Backbone(model, Geometry.from_pretrain(cfg), True, f"{run_dir} ({path.name})", cfg.resolved())
