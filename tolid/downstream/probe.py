"""Linear probing (the ScaLR protocol) and the frozen-backbone head training it shares with adaptation.

The coupled model is frozen in eval mode; a head on ``[f_i || r_i]`` is trained with CE + Lovász:
a BatchNorm + zero-initialised 1x1 conv for probing (:func:`run_probe`), an MLP for domain adaptation.
Without augmentation (``cfg.augment`` false and ``cfg.cache_features``) the frozen features of every voxel
are computed once and reused every epoch (each step draws ``cfg.max_points`` random voxels per sample),
which is what makes CPU-sized studies fast.
"""

from __future__ import annotations

from pathlib import Path

import torch
from torch import nn

from .backbone import Backbone
from .config import DownstreamConfig
from .data import LabelledCorpus
from .deploy import DeploymentModel, make_head
from .engine import CachedSample, evaluate, extract_features, fit, load_batch
from .results import TaskResult, write_results

__all__ = ["train_frozen_head", "run_probe", "deployment"]


def deployment(
    backbone: Backbone, lift: str | None = None, frozen: bool = True, device: torch.device | None = None
) -> DeploymentModel:
    """The deployment model of ``backbone`` (lifting from ``lift`` or the backbone's configuration), moved
    to ``device`` (the backbone's model moves with it)."""
    deploy = DeploymentModel(backbone.model, lift or backbone.model.cfg.lift, frozen=frozen)
    return deploy.to(device) if device is not None else deploy


def train_frozen_head(
    deploy: DeploymentModel,
    head: nn.Module,
    train: LabelledCorpus,
    cfg: DownstreamConfig,
    desc: str = "probe",
    cache: list[CachedSample] | None = None,
) -> list[dict]:
    """Train ``head`` on the frozen ``deploy`` features of ``train`` (cached unless augmenting)."""
    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    use_cache = cache is not None or (cfg.cache_features and not cfg.augment)
    if use_cache and cache is None:
        cache = extract_features(deploy, train)

    def take(s: CachedSample) -> tuple[torch.Tensor, torch.Tensor]:
        if cfg.max_points is None or len(s.labels) <= cfg.max_points:
            return s.feats, s.labels
        pick = torch.randperm(len(s.labels))[: cfg.max_points]  # seeded per step by fit()
        return s.feats[pick], s.labels[pick]

    dev = next(head.parameters()).device

    def forward(positions: list[int], epoch: int):
        if cache is not None:
            parts = [take(cache[p]) for p in positions]
            feats = torch.cat([f for f, _ in parts]).to(dev)
            labels = torch.cat([lab for _, lab in parts]).to(dev)
        else:
            batch = load_batch(train, positions, epoch, cfg)
            feats, _ = deploy(batch)
            assert batch.labels is not None
            labels = batch.labels.to(dev)
        return head(feats.T.unsqueeze(0))[0].T, labels

    groups = [{"params": [p for p in head.parameters() if p.requires_grad], "lr": cfg.lr}]
    return fit(forward, [deploy, head], groups, len(train), cfg, desc)


def run_probe(
    backbone: Backbone,
    train: LabelledCorpus,
    val: LabelledCorpus,
    cfg: DownstreamConfig,
    out: str | Path | None = None,
    lift: str | None = None,
) -> TaskResult:
    """Linear probing of ``backbone`` trained on ``train``, evaluated on ``val`` (same class set)."""
    if train.class_set != val.class_set:
        raise ValueError("train and val must use the same class set")
    dev = cfg.torch_device()
    deploy = deployment(backbone, lift, device=dev)
    head = make_head("linear", deploy.out_channels, train.num_classes).to(dev)
    records = train_frozen_head(deploy, head, train, cfg, f"probe {train.label}")
    cm = evaluate(deploy, head, val)
    info = {
        "task": "probe",
        "backbone": backbone.source,
        "pretrained": backbone.pretrained,
        "train": train.spec.root,
        "val": val.spec.root,
        "class_set": train.class_set,
        "rig": train.rig.name,
        "lift": deploy.lift,
        "deep_op": backbone.model.cfg.deep_op,
        "config": cfg.to_dict(),
    }
    if out is not None:
        write_results(out, cm, list(train.class_names), f"linear probe on {val.label}", info)
        torch.save(
            {"head": head.state_dict(), **{k: v for k, v in info.items() if k != "config"}},
            Path(out) / "head.pt",
        )
    return TaskResult.from_confusion("probe", cm, list(train.class_names), out, records, info)
