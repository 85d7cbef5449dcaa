"""Label-efficient (1 %, 10 %) and full (100 %) finetuning of the whole deployment model (ScaLR's recipe).

Every parameter the deployment path uses is trained (``L_theta``, Frustum modules, ``G_phi``) and a
segmentation head on ``[f_i || r_i]``, re-initialised as ScaLR does for finetuning and probing alike
(BatchNorm + zero-initialised 1x1 conv); CE + Lovász on the labelled split (:mod:`tolid.downstream.splits`),
evaluated on the whole validation corpus. Learning rates (:func:`finetune_param_groups`): the head ``lr``,
the pretrained parameters ``cfg.backbone_lr_scale x lr``, times the layer-wise decay when
``cfg.layer_decay`` is set (:mod:`tolid.downstream.config`). ``cfg.drop_path`` is applied to every
WaffleIron residual branch of the finetuned copy (ScaLR: 0.2).
"""

from __future__ import annotations

import copy
from pathlib import Path

import torch
from torch import nn

from .backbone import Backbone
from .config import DownstreamConfig
from .data import LabelledCorpus
from .deploy import DeploymentModel, make_head
from .engine import evaluate, fit, load_batch
from .results import TaskResult, write_results
from .splits import choose_split, load_split, parse_fraction, save_split

__all__ = ["run_finetune", "labelled_split", "finetune_param_groups", "layer_id"]

UNUSED_IN_DEPLOYMENT = ("student.mask_token", "student.patch_embed.", "projector.")
"""Parameters the deployment model never uses (kept frozen so that no optimiser state is wasted)."""


def labelled_split(
    train: LabelledCorpus,
    labels: str,
    out: str | Path | None,
    split_file: str | Path | None = None,
    seed: int = 0,
) -> tuple[LabelledCorpus, float]:
    """The ``labels`` (e.g. ``"1%"``) split of ``train`` (or the one saved in ``split_file``); saved to
    ``out/split_<p>pct.json``."""
    percent = parse_fraction(labels)
    tokens = train.tokens()
    positions = load_split(split_file, tokens) if split_file else choose_split(tokens, percent, seed)
    if out is not None:
        save_split(
            Path(out) / f"split_{labels.rstrip('%')}pct.json", train.spec.root, tokens, positions, percent
        )
    return train.subset([train.indices[p] for p in positions]), percent


def layer_id(name: str, depth: int) -> int:
    """ScaLR's layer id of the deployment-model parameter ``name`` (``DeploymentModel.tolid`` names) for
    a WaffleIron of ``depth`` layers: the embedding 0, ``backbone.layers.i`` ``i + 1``, anything else
    (Frustum modules, student, head) ``depth + 1``."""
    if name.startswith("backbone.embedding."):
        return 0
    if name.startswith("backbone.layers."):
        return int(name.split(".")[2]) + 1
    return depth + 1


def finetune_param_groups(deploy: DeploymentModel, head: nn.Module, cfg: DownstreamConfig) -> list[dict]:
    """AdamW parameter groups of finetuning (trainable parameters only), each with ``lr`` and
    ``weight_decay`` and, for the record, ``name`` and ``layer``.

    Without ``cfg.layer_decay``: the head at ``cfg.lr``, the rest at ``cfg.lr * cfg.backbone_lr_scale``.
    With it (ScaLR ``param_groups_lrd``): parameter ``p`` of layer ``l`` (:func:`layer_id`) in a WaffleIron
    of depth ``D`` gets ``cfg.lr * layer_decay ** (D + 1 - l)``, times ``backbone_lr_scale`` unless it
    belongs to the head; 1-D parameters (norms, biases, LayerScale) take no weight decay.
    """
    if cfg.layer_decay is None:
        return [
            {"name": "head", "params": [p for p in head.parameters() if p.requires_grad], "lr": cfg.lr},
            {
                "name": "backbone",
                "params": [p for p in deploy.parameters() if p.requires_grad],
                "lr": cfg.lr * cfg.backbone_lr_scale,
            },
        ]
    depth = deploy.tolid.cfg.wi_depth
    named = [(f"head.{n}", p, True) for n, p in head.named_parameters()]
    named += [(n, p, False) for n, p in deploy.tolid.named_parameters()]
    groups: dict[str, dict] = {}
    for name, p, is_head in named:
        if not p.requires_grad:
            continue
        layer = depth + 1 if is_head else layer_id(name, depth)
        no_decay = p.ndim == 1
        key = f"{'head' if is_head else 'layer'}_{layer}_{'no_decay' if no_decay else 'decay'}"
        if key not in groups:
            lr = cfg.lr * cfg.layer_decay ** (depth + 1 - layer) * (1.0 if is_head else cfg.backbone_lr_scale)
            wd = 0.0 if no_decay else cfg.weight_decay
            groups[key] = {"name": key, "layer": layer, "params": [], "lr": lr, "weight_decay": wd}
        groups[key]["params"].append(p)
    return list(groups.values())


def run_finetune(
    backbone: Backbone,
    train: LabelledCorpus,
    val: LabelledCorpus,
    cfg: DownstreamConfig,
    labels: str = "100%",
    out: str | Path | None = None,
    lift: str | None = None,
    split_file: str | Path | None = None,
) -> TaskResult:
    """Finetune on the ``labels`` split of ``train``, evaluate on ``val`` (``cfg``: e.g. the
    ``paper_finetune`` recipe, :func:`tolid.downstream.config.finetune_preset`)."""
    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    subset, percent = labelled_split(train, labels, out, split_file, cfg.seed)
    # a copy: finetuning must not change the backbone other tasks may still use
    dev = cfg.torch_device()
    model = copy.deepcopy(backbone.model).to(dev)
    model.backbone.set_drop_path(cfg.drop_path)
    deploy = DeploymentModel(model, lift or backbone.model.cfg.lift, frozen=False)
    deploy.tolid.requires_grad_(True)
    for name, p in deploy.tolid.named_parameters():
        if name.startswith(UNUSED_IN_DEPLOYMENT):
            p.requires_grad_(False)
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(cfg.seed)
        head = make_head("linear", deploy.out_channels, train.num_classes).to(dev)

    def forward(positions: list[int], epoch: int):
        batch = load_batch(subset, positions, epoch, cfg)
        feats, _ = deploy(batch)
        assert batch.labels is not None
        return head(feats.T.unsqueeze(0))[0].T, batch.labels.to(dev)

    groups = finetune_param_groups(deploy, head, cfg)
    records = fit(forward, [deploy, head], groups, len(subset), cfg, f"finetune {labels} {train.label}")
    cm = evaluate(deploy, head, val)
    info = {
        "task": "finetune",
        "labels_percent": percent,
        "train_samples": len(subset),
        "backbone": backbone.source,
        "pretrained": backbone.pretrained,
        "train": train.spec.root,
        "val": val.spec.root,
        "class_set": train.class_set,
        "rig": train.rig.name,
        "lift": deploy.lift,
        "config": cfg.to_dict(),
    }
    if out is not None:
        write_results(out, cm, list(train.class_names), f"finetune {labels} on {val.label}", info)
        torch.save(
            {"model": deploy.tolid.state_dict(), "head": head.state_dict(), "config": backbone.config},
            Path(out) / "finetuned.pt",
        )
    return TaskResult.from_confusion("finetune", cm, list(train.class_names), out, records, info)
