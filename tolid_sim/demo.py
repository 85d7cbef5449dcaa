"""``tolid-sim demo``: the main job on the embedded defaults, at a size that runs in minutes on a CPU.

It summarises the presets, then (where the generator is installed) generates a small two-rig corpus
(nuScenes and SemanticKITTI rigs over the same urban scenes) and verifies it.
"""

from __future__ import annotations

import argparse
import importlib.util
from pathlib import Path

from .presets import preset_names
from .spec import load_rig
from .spec_cli import summary


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", type=Path, default=Path("out/demo"), help="output folder (default out/demo)")


def run(args: argparse.Namespace) -> int:
    for name in preset_names("sensors"):
        print(summary(load_rig(name)))
        print()
    if importlib.util.find_spec("tolid_sim.generate") is None:
        return 0
    from .generate import run_demo

    return run_demo(args.out)
