"""Downstream evaluation of TOLiD: the LiDAR-only deployment model, linear probing, label-efficient and
full finetuning, cross-sensor domain adaptation, mIoU evaluation and the controlled cross-sensor study."""

from .adapt import run_adapt
from .backbone import Backbone, Geometry, load_backbone
from .config import DOWNSTREAM_PRESETS, DownstreamConfig, downstream_config
from .data import DEFAULT_RIG, LabelledCorpus, open_labelled
from .deploy import DeploymentModel, MLPHead, make_head
from .engine import CachedSample, evaluate, evaluate_cached, extract_features, fit
from .finetune import labelled_split, run_finetune
from .probe import deployment, run_probe, train_frozen_head
from .results import TaskResult, write_results
from .splits import choose_split, load_split, parse_fraction, save_split

__all__ = [
    "DEFAULT_RIG",
    "DOWNSTREAM_PRESETS",
    "Backbone",
    "CachedSample",
    "DeploymentModel",
    "DownstreamConfig",
    "Geometry",
    "LabelledCorpus",
    "MLPHead",
    "TaskResult",
    "choose_split",
    "deployment",
    "downstream_config",
    "evaluate",
    "evaluate_cached",
    "extract_features",
    "fit",
    "labelled_split",
    "load_backbone",
    "load_split",
    "make_head",
    "open_labelled",
    "parse_fraction",
    "run_adapt",
    "run_finetune",
    "run_probe",
    "save_split",
    "train_frozen_head",
    "write_results",
]
