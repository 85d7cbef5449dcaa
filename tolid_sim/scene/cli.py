"""``tolid-sim scene``: preview, export or summarise a procedural scene.

    tolid-sim scene preview --scene urban --seed 3 --out DIR   # bird's-eye PNG + chase-camera PNG
    tolid-sim scene export  --scene urban --seed 3 --out scene.xml
    tolid-sim scene info    --scene urban --seed 0             # geom and agent counts (JSON)

``--scene`` is a preset name (see ``tolid-sim presets``) or a recipe YAML path. Errors in recipes or
assets print one line (no traceback) and exit with status 2.
"""

from __future__ import annotations

import argparse
import json
import os
import sys


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="scene_command", required=True, metavar="ACTION")
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--scene", default="urban", help="recipe preset name or YAML path (default: urban)")
    common.add_argument("--seed", type=int, default=0, help="scene seed (default: 0)")
    common.add_argument("--duration", type=float, default=None, help="scene duration in s (default: recipe)")
    p = sub.add_parser("preview", parents=[common], help="bird's-eye class map and a chase-camera image")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--time", type=float, default=0.0, help="time of the snapshot in s (default: 0)")
    p.add_argument("--pixels", type=int, default=1024, help="bird's-eye image size (default: 1024)")
    e = sub.add_parser("export", parents=[common], help="write the scene as MJCF (meshes inline)")
    e.add_argument("--out", required=True, help="output .xml file")
    sub.add_parser("info", parents=[common], help="print the scene's geom and agent counts as JSON")


def run(args: argparse.Namespace) -> int:
    from ..errors import UserError

    if args.seed < 0:
        raise UserError("--seed must be >= 0")
    if args.duration is not None and not args.duration > 0:
        raise UserError("--duration must be > 0")
    from .builder import build_scene

    scene = build_scene(args.scene, args.seed, args.duration)
    if args.scene_command == "info":
        print(json.dumps(scene.summary(), indent=2))
        return 0
    if args.scene_command == "export":
        from .export import export_mjcf

        path = export_mjcf(scene, args.out)
        print(f"wrote {path} ({scene.summary()['geoms']} geoms, {len(scene.agents)} agents)")
        return 0
    os.environ.setdefault("MUJOCO_GL", "egl")
    from .preview import bird_eye, chase_image

    if args.pixels < 64 or args.pixels > 1920:
        raise UserError("--pixels must lie in [64, 1920]")
    stem = f"{scene.name}_seed{scene.seed}"
    out = args.out
    try:
        bev = bird_eye(scene, os.path.join(out, f"{stem}_bev.png"), args.time, args.pixels)
        chase = chase_image(scene, os.path.join(out, f"{stem}_chase.png"), args.time)
    except OSError as err:
        raise UserError(f"{out}: cannot write previews ({err.strerror})") from None
    print(f"wrote {bev}\nwrote {chase}", file=sys.stdout)
    return 0
