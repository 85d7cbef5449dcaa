"""Cross-sensor domain adaptation (source only, no self-training), as in MuDDoS and the TOLiD paper.

The pretrained backbone is frozen; an MLP head on ``[f_i || r_i]`` is trained on the labelled source
corpus over the 10 shared classes and evaluated on the target corpus (its labels are used only for the
metric). Both corpora are paired with the same fixed camera rig, so the deployment model sees the same
camera geometry on both sides.
"""

from __future__ import annotations

from pathlib import Path

import torch

from .backbone import Backbone
from .config import DownstreamConfig
from .data import LabelledCorpus
from .deploy import make_head
from .engine import evaluate
from .probe import deployment, train_frozen_head
from .results import TaskResult, write_results

__all__ = ["run_adapt"]


def run_adapt(
    backbone: Backbone,
    source: LabelledCorpus,
    target: LabelledCorpus,
    cfg: DownstreamConfig,
    out: str | Path | None = None,
    lift: str | None = None,
) -> TaskResult:
    """Train the MLP head on ``source``, evaluate on ``target`` (both in the same class set, shared10)."""
    if source.class_set != target.class_set:
        raise ValueError("source and target must use the same class set")
    dev = cfg.torch_device()
    deploy = deployment(backbone, lift, device=dev)
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(cfg.seed)
        head = make_head("mlp", deploy.out_channels, source.num_classes, cfg.mlp_hidden).to(dev)
    records = train_frozen_head(deploy, head, source, cfg, f"adapt {source.label}")
    cm = evaluate(deploy, head, target)
    info = {
        "task": "adapt",
        "backbone": backbone.source,
        "pretrained": backbone.pretrained,
        "source": source.spec.root,
        "target": target.spec.root,
        "class_set": source.class_set,
        "rig": source.rig.name,
        "lift": deploy.lift,
        "config": cfg.to_dict(),
    }
    if out is not None:
        write_results(
            out, cm, list(source.class_names), f"{source.label} -> {target.label} (source only)", info
        )
        torch.save({"head": head.state_dict()}, Path(out) / "head.pt")
    return TaskResult.from_confusion("adapt", cm, list(source.class_names), out, records, info)
