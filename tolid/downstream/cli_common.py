"""Arguments shared by ``tolid probe``, ``tolid finetune`` and ``tolid adapt``."""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

from tolid_sim.errors import UserError

from .backbone import Backbone, load_backbone
from .config import DOWNSTREAM_PRESETS, DownstreamConfig, architecture_preset, downstream_config
from .data import DEFAULT_RIG

__all__ = ["add_common", "backbone_from_args", "config_from_args", "out_dir", "setup_logging"]


def add_common(parser: argparse.ArgumentParser) -> None:
    src = parser.add_mutually_exclusive_group(required=True)
    src.add_argument("--run", metavar="RUN", help="pretraining run folder (`tolid pretrain --out RUN`)")
    src.add_argument(
        "--random-init",
        action="store_true",
        help="no pretraining: the --config architecture with its seeded random initialisation",
    )
    parser.add_argument(
        "--config",
        default="tiny",
        choices=sorted(DOWNSTREAM_PRESETS),
        help="downstream optimisation preset (paper: ScaLR's probe, or with `tolid finetune` its finetuning "
        "recipe for the --labels fraction; paper_finetune / paper_finetune100 name those explicitly), and "
        "the architecture with --random-init (tiny or paper; default tiny)",
    )
    parser.add_argument("--out", metavar="DIR", help="results folder (default: RUN/<task>_<corpus>)")
    parser.add_argument(
        "--rig",
        default=DEFAULT_RIG,
        metavar="PRESET|YAML|dominant",
        help="fixed dataset-level camera rig the LiDAR is paired with (default: nuscenes)",
    )
    parser.add_argument(
        "--lift",
        choices=("masked", "naive"),
        default=None,
        help="2D->3D lifting: masked bilinear sampling (Eq. 11, default) or naive bilinear",
    )
    parser.add_argument(
        "--deep-op",
        choices=("fa", "fp"),
        default=None,
        help="deeper-stage operator, Frustum Attention or Pooling (random init only; a run keeps its own)",
    )
    parser.add_argument(
        "overrides",
        nargs="*",
        metavar="KEY=VALUE",
        help="downstream settings, e.g. epochs=5 batch_size=4 lr=1e-3 augment=false",
    )


def setup_logging() -> None:
    logger = logging.getLogger("tolid.downstream")
    if not logger.handlers:
        handler = logging.StreamHandler(sys.stderr)
        handler.setFormatter(logging.Formatter("%(message)s"))
        logger.addHandler(handler)
        logger.setLevel(logging.INFO)


def backbone_from_args(args: argparse.Namespace) -> Backbone:
    if args.random_init:
        return load_backbone(None, architecture_preset(args.config), lift=args.lift, deep_op=args.deep_op)
    return load_backbone(args.run, lift=args.lift, deep_op=args.deep_op)


def config_from_args(args: argparse.Namespace, preset: str | None = None) -> DownstreamConfig:
    """``preset`` (default ``--config``) with the command line's ``key=value`` overrides."""
    return downstream_config(preset or args.config, args.overrides)


def out_dir(args: argparse.Namespace, task: str, corpus_root: str) -> Path:
    if args.out:
        return Path(args.out)
    if args.run:
        return Path(args.run) / f"{task}_{Path(corpus_root).name}"
    raise UserError("--random-init needs --out DIR for the results")
