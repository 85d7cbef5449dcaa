"""Label-efficient (1 %, 10 %) and full (100 %) finetuning of the whole deployment model.

Every parameter the deployment path uses is trained (``L_theta``, Frustum modules, ``G_phi``) with
``cfg.backbone_lr_scale x lr``, the segmentation head on ``[f_i || r_i]`` with ``lr``; CE + Lovász on
the labelled split (:mod:`tolid.downstream.splits`), evaluated on the whole validation corpus.
"""

from __future__ import annotations

import copy
from pathlib import Path

import torch

from .backbone import Backbone
from .config import DownstreamConfig
from .data import LabelledCorpus
from .deploy import DeploymentModel, make_head
from .engine import evaluate, fit, load_batch
from .results import TaskResult, write_results
from .splits import choose_split, load_split, parse_fraction, save_split

__all__ = ["run_finetune", "labelled_split"]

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
    """Finetune on the ``labels`` split of ``train``, evaluate on ``val``."""
    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    subset, percent = labelled_split(train, labels, out, split_file, cfg.seed)
    # a copy: finetuning must not change the backbone other tasks may still use
    dev = cfg.torch_device()
    model = copy.deepcopy(backbone.model).to(dev)
    deploy = DeploymentModel(model, lift or backbone.model.cfg.lift, frozen=False)
    deploy.tolid.requires_grad_(True)
    for name, p in deploy.tolid.named_parameters():
        if name.startswith(UNUSED_IN_DEPLOYMENT):
            p.requires_grad_(False)
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(cfg.seed)
        head = make_head("seg", deploy.out_channels, train.num_classes).to(dev)

    def forward(positions: list[int], epoch: int):
        batch = load_batch(subset, positions, epoch, cfg)
        feats, _ = deploy(batch)
        assert batch.labels is not None
        return head(feats.T.unsqueeze(0))[0].T, batch.labels.to(dev)

    groups = [
        {"params": list(head.parameters()), "lr": cfg.lr},
        {"params": [p for p in deploy.parameters() if p.requires_grad], "lr": cfg.lr * cfg.backbone_lr_scale},
    ]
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
