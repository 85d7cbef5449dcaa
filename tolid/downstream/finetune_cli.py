"""``tolid finetune``: label-efficient (1 %, 10 %) or full finetuning of the deployment model.

tolid finetune --run RUN --train nuscenes:DIR --val nuscenes:DIR [--labels 1%|10%|100%]
               [--split-file FILE] [--classes ...] [--rig nuscenes] [--out DIR] [key=value ...]
"""

from __future__ import annotations

import argparse

from tolid_sim.classes import CLASS_SETS

from .cli_common import add_common, backbone_from_args, config_from_args, out_dir, setup_logging

__all__ = ["add_arguments", "run"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--train", required=True, metavar="KIND:DIR", help="labelled training corpus")
    parser.add_argument("--val", required=True, metavar="KIND:DIR", help="labelled evaluation corpus")
    parser.add_argument(
        "--labels",
        default="100%",
        metavar="1%|10%|100%",
        help="fraction of the training samples with labels (fixed split, saved in --out)",
    )
    parser.add_argument("--split-file", default=None, metavar="FILE", help="reuse a saved split_<p>pct.json")
    parser.add_argument(
        "--classes",
        choices=sorted(CLASS_SETS),
        default=None,
        help="class set (default: the training corpus' own)",
    )
    add_common(parser)


def run(args: argparse.Namespace) -> int:
    from .data import open_labelled
    from .finetune import run_finetune
    from .splits import parse_fraction

    setup_logging()
    parse_fraction(args.labels)
    cfg = config_from_args(args)
    backbone = backbone_from_args(args)
    train = open_labelled(args.train, backbone.geometry, args.classes, args.rig, what="--train")
    val = open_labelled(args.val, backbone.geometry, train.class_set, args.rig, what="--val")
    out = out_dir(args, f"finetune{args.labels.rstrip('%')}", train.spec.root)
    result = run_finetune(backbone, train, val, cfg, args.labels, out, args.lift, args.split_file)
    print(result.confusion.table(result.class_names))
    print(result.summary())
    return 0
