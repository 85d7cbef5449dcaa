"""``tolid study``: the controlled cross-sensor study (generate, pretrain, probe matrix, report).

    tolid study --rig nuscenes --rig semantickitti --rig pandasetgt --scene urban --out STUDY
                [--config tiny|paper] [--train-scenes N] [--val-scenes N] [--frames N] [--mix all|RIG+RIG ...]
                [--seed S] [--workers W] [--teacher random|oracle ...] [--pretrain-seeds P]
                [--teacher-checkpoint PATH.pth --student-checkpoint PATH.pth]
                [--condition NAME:SEVERITIES ...]

Rows: the random-init backbone, and one pretrained backbone per teacher (default: ``random``, a seeded
random ViT, and ``oracle``, simulator labels) and mix; with DINOv2 checkpoints a ``dinov2`` row too.

Ablations apply to every backbone of the study (random-init included) through the pretraining
configuration: ``--pretrain-set model.lift=naive`` (naive instead of masked bilinear lifting) and
``--pretrain-set model.deep_op=fp`` (Frustum Pooling instead of Attention at the deeper stages).

``--condition fog:1,2,3 --condition snow:2`` also captures the val split under those conditions and
severities and reports Robo3D's corruption error and resilience rate of every backbone against random-init
(:mod:`tolid.study.robustness`).

The work is in :mod:`tolid.study.study`; this module is the command registered in :mod:`tolid.cli`.
"""

from __future__ import annotations

import argparse
import dataclasses

__all__ = ["add_arguments", "run"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The study's flags: rigs, scene, folder, size preset and sizes, mixes, classes, seed and workers,
    then the rows (:func:`_add_row_arguments`); every number bounded at parse time."""
    from tolid.study.study import MAX_PRETRAIN_SEEDS, STUDY_PRESETS, VAL_SEED_OFFSET
    from tolid_sim.argtypes import MAX_SEED, bounded_int, output_dir
    from tolid_sim.classes import CLASS_SETS
    from tolid_sim.generate import MAX_FRAMES, MAX_SCENES, MAX_WORKERS

    scenes, frames = bounded_int(1, MAX_SCENES), bounded_int(1, MAX_FRAMES)
    # val scenes use seed + VAL_SEED_OFFSET, pretrainings seed .. seed + P - 1: all stay 32-bit
    seed = bounded_int(0, MAX_SEED - VAL_SEED_OFFSET - MAX_PRETRAIN_SEEDS)

    parser.add_argument(
        "--rig",
        action="append",
        default=None,
        metavar="PRESET|YAML",
        help="a rig (repeat); default: nuscenes, semantickitti, pandasetgt",
    )
    parser.add_argument("--scene", default="urban", help="scene recipe preset or YAML (default urban)")
    parser.add_argument(
        "--out", required=True, type=output_dir, metavar="STUDY",
        help="study folder (corpora, runs, report): new, empty or a study to resume; a folder of other "
        "files is refused",
    )  # fmt: skip
    parser.add_argument(
        "--config",
        default="tiny",
        choices=sorted(STUDY_PRESETS),
        help="study size: tiny (CPU, minutes), small (CPU, under 75 min on 2 cores; resolves 2-point "
        "effects) or paper (default tiny)",
    )
    parser.add_argument("--train-scenes", type=scenes, default=None, help="train scenes (preset default)")
    parser.add_argument(
        "--val-scenes", type=scenes, default=None, help="held-out val scenes (preset default)"
    )
    parser.add_argument("--frames", type=frames, default=None, help="frames per scene (preset default)")
    parser.add_argument(
        "--mix",
        action="append",
        default=None,
        metavar="all|RIG+RIG",
        help="a pretraining mix (repeat); default: one mix of every rig",
    )
    parser.add_argument(
        "--classes",
        default=None,
        choices=sorted(CLASS_SETS),
        help="class set of the probes (default nuscenes16)",
    )
    parser.add_argument("--seed", type=seed, default=None, help="generation and training seed")
    parser.add_argument(
        "--workers", type=bounded_int(1, MAX_WORKERS), default=None, help="generator worker processes"
    )
    parser.add_argument(
        "--condition",
        action="append",
        default=None,
        metavar="NAME:SEVERITIES",
        help="also evaluate every probe on the val split under this adverse condition at these severities "
        "(repeat), e.g. fog:1,2,3 or snow:2; reports Robo3D's CE, RR, mCE and mRR against random-init",
    )
    _add_row_arguments(parser)


def _add_row_arguments(parser: argparse.ArgumentParser) -> None:
    """The flags choosing the study's pretrained rows (teachers, checkpoints, seeds) and the extra
    pretraining and probe overrides."""
    from tolid.study.study import MAX_PRETRAIN_SEEDS
    from tolid_sim.argtypes import bounded_int

    parser.add_argument(
        "--teacher",
        action="append",
        default=None,
        choices=["random", "oracle"],
        help="teacher of a pretrained row (repeat; default: random and oracle)",
    )
    parser.add_argument("--teacher-checkpoint", metavar="PATH.pth", help="DINOv2 teacher: adds a dinov2 row")
    parser.add_argument("--student-checkpoint", metavar="PATH.pth", help="DINOv2 weights of the student")
    parser.add_argument(
        "--pretrain-seeds",
        type=bounded_int(1, MAX_PRETRAIN_SEEDS),
        default=None,
        help="pretrainings per row (default 1)",
    )
    parser.add_argument(
        "--pretrain-set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="extra pretraining override, e.g. max_steps=50, model.lift=naive, model.deep_op=fp (repeat)",
    )
    parser.add_argument(
        "--probe-set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="extra probe override, e.g. epochs=5 (repeat)",
    )


def run(args: argparse.Namespace) -> int:
    from tolid.downstream.cli_common import setup_logging
    from tolid.study.study import STUDY_PRESETS, command_line, parse_mix, rig_names, run_study

    setup_logging()
    s = STUDY_PRESETS[args.config]
    changes: dict = {}
    if args.rig:
        changes["rigs"] = tuple(args.rig)
    if args.teacher:
        changes["teachers"] = tuple(dict.fromkeys(args.teacher))
    if args.condition:
        changes["conditions"] = tuple(args.condition)
    for key in ("scene", "train_scenes", "val_scenes", "frames", "classes", "seed", "workers",
                "teacher_checkpoint", "student_checkpoint", "pretrain_seeds"):  # fmt: skip
        value = getattr(args, key)
        if value is not None:
            changes[key] = value
    s = dataclasses.replace(s, **changes)
    if args.mix:
        names = rig_names(s.rigs)
        s = dataclasses.replace(s, mixes=tuple(parse_mix(m, names) for m in args.mix))
    s = dataclasses.replace(
        s,
        pretrain_overrides=s.pretrain_overrides + tuple(args.pretrain_set),
        probe_overrides=s.probe_overrides + tuple(args.probe_set),
    )
    result = run_study(s, args.out, command_line())
    print((result.out / "report.md").read_text())
    return 0
