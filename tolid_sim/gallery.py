"""``tolid-sim gallery``: every adverse condition at every severity on one sheet (``docs/conditions.png``).

One scene, one frame, captured exactly as ``tolid-sim generate --condition ...`` captures it (the same
sessions and frame capture of :mod:`tolid_sim.generate`, without writing a corpus): a row per condition
(the clean capture first), a column per severity, each cell the front camera's RGB image beside the
LiDAR's bird's-eye view coloured by class (fog and snow returns in the ``weather`` colour, crosstalk and
mirror ghosts in ``noise`` grey). Regenerate the shipped sheet with::

    tolid-sim gallery --rig nuscenes --scene urban --seed 0 --out docs/conditions.png
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

import numpy as np

from .argtypes import seed
from .conditions import CONDITIONS, SEVERITIES, SEVERITY_NAMES, ConditionRef
from .errors import UserError

CELL_W = 300
"""Width (px) of the camera image and of the bird's-eye view in one cell."""
BEV_EXTENT_M = 40.0
"""Half-width (m) of the bird's-eye view."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--rig", default="nuscenes", help="rig preset or YAML (default nuscenes)")
    parser.add_argument("--scene", default="urban", help="scene recipe preset or YAML (default urban)")
    parser.add_argument("--seed", type=seed, default=0, help="run seed, 0 to 2^32-1")
    parser.add_argument("--camera", default=None, help="camera shown (default: the rig's first)")
    parser.add_argument("--out", type=Path, required=True, help="the PNG sheet to write")
    parser.add_argument("--max-kb", type=int, default=900, help="largest PNG size (default 900 KB)")


def _cell(frame: Any, camera: str, rig: Any, title: str) -> np.ndarray:
    """(H, 2·CELL_W, 3) uint8: the camera's RGB beside the main LiDAR's bird's-eye view, titled."""
    from . import geometry
    from .preview import _fit, _label, bev_image

    cam = next(c for c in frame.cameras if c.channel == camera)
    rgb = _fit(np.asarray(cam.rgb), CELL_W)
    lidar = frame.lidars[0]
    T_ego_from_sensor = np.asarray(lidar.T_ego_from_sensor, dtype=np.float64)
    points = geometry.transform_points(T_ego_from_sensor, np.asarray(lidar.points, dtype=np.float64))
    returned = np.linalg.norm(np.asarray(lidar.points), axis=1) > 0  # no-return points sit at the origin
    bev = bev_image(points[returned], np.asarray(lidar.sim_class)[returned], rig, BEV_EXTENT_M, 2 * CELL_W)
    bev = _fit(bev, CELL_W)
    h = max(rgb.shape[0], bev.shape[0])
    out = np.zeros((h, 2 * CELL_W, 3), np.uint8)
    out[: rgb.shape[0], :CELL_W] = rgb
    out[: bev.shape[0], CELL_W:] = bev
    return _label(out, title)


def gallery(rig_name: str, scene: str, seed_value: int, camera: str | None = None) -> tuple[np.ndarray, dict]:
    """The sheet (clean row, then one row per condition, columns = severities) and, per capture, its
    point count and seconds (the cost of each condition relative to clean)."""
    from .generate import UnitResult, build_job_scene, capture_frame, make_job, open_rig_session

    groups: list[tuple[ConditionRef, ...]] = [()]
    groups += [(ConditionRef(name, s),) for name in CONDITIONS for s in SEVERITIES]
    job = make_job([rig_name], scene, 1, 1, seed_value, keyframe_every=1, conditions=groups)
    rigs = job.rig_specs()
    cam = camera or (rigs[0].cameras[0].name if rigs[0].cameras else None)
    if cam is None:
        raise UserError(f"--rig {rig_name}: the rig has no camera to show")
    if cam not in [c.name for c in rigs[0].cameras]:
        names = ", ".join(c.name for c in rigs[0].cameras)
        raise UserError(f"--camera {cam}: rig {rigs[0].name} has no such camera; expected one of {names}")
    scene_obj = build_job_scene(job, 0, 0)
    cells: dict[tuple[ConditionRef, ...], np.ndarray] = {}
    info: dict[str, dict] = {}
    for r, (rig, refs) in enumerate(zip(rigs, groups, strict=True)):
        session = open_rig_session(job, scene_obj, 0, r, rig, None)
        try:
            tic = time.perf_counter()
            timings = {"raycast": 0.0, "render": 0.0}
            frame = capture_frame(job, session, r, 0, scene_obj.name, 0, np.eye(4), timings, UnitResult())
            seconds = time.perf_counter() - tic
        finally:
            session.renderer.close()
        label = " + ".join(str(x) for x in refs) or "clean"
        n = int((np.linalg.norm(np.asarray(frame.lidars[0].points), axis=1) > 0).sum())
        info[label] = {"points": n, "seconds": seconds, **timings}
        title = f"{label} ({SEVERITY_NAMES[refs[0].severity]})" if refs else "clean"
        cells[refs] = _cell(frame, cam, rig, f"{title}: {n} points")
    h = max(c.shape[0] for c in cells.values())
    blank = np.zeros((h, 2 * CELL_W, 3), np.uint8)

    def pad(img: np.ndarray) -> np.ndarray:
        out = blank.copy()
        out[: img.shape[0]] = img
        return out

    rows = [np.concatenate([pad(cells[()]), blank, blank], axis=1)]
    for name in CONDITIONS:
        rows.append(np.concatenate([pad(cells[(ConditionRef(name, s),)]) for s in SEVERITIES], axis=1))
    return np.concatenate(rows, axis=0), info


def run(args: argparse.Namespace) -> int:
    from .preview import save_png_under

    if args.max_kb < 50:
        raise UserError(f"--max-kb {args.max_kb}: give at least 50 KB")
    if args.out.suffix.lower() != ".png":
        raise UserError(f"--out {args.out}: the sheet is a PNG; give a path ending in .png")
    sheet, info = gallery(args.rig, args.scene, args.seed, args.camera)
    try:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        w, h = save_png_under(sheet, args.out, args.max_kb)
    except OSError as err:
        raise UserError(f"{err.filename or args.out}: cannot write the gallery ({err.strerror})") from None
    clean = info["clean"]["seconds"]
    print(f"gallery {args.out} ({w}x{h}, {args.out.stat().st_size // 1024} KB)")
    for label, v in info.items():
        ratio = v["seconds"] / clean
        print(f"  {label:<20} {v['points']:>7} points  {v['seconds']:6.2f} s  ({ratio:4.2f}x clean)")
    return 0
