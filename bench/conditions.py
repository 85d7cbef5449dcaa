"""Generation cost of each adverse condition relative to the clean capture, measured side by side.

One scene of ``--scene`` is built once; the clean rig and the rig under every condition at every
severity (24 captures) each capture the same keyframes (LiDAR sweep and every camera, with the
conditions' world, LiDAR and camera effects) through the generator's own session and frame capture
(:mod:`tolid_sim.generate`, without encoding or writing files). The captures are interleaved
repetition by repetition, so load on a shared machine falls on all of them alike; each condition's
time is the median over the repetitions and is printed with its ratio to the clean one.

    .venv/bin/python bench/conditions.py [--rig nuscenes] [--scene urban] [--frames 2] [--repeat 3]
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from tolid_sim.conditions import CONDITIONS, SEVERITIES, ConditionRef
from tolid_sim.generate import UnitResult, build_job_scene, capture_frame, make_job, open_rig_session


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rig", default="nuscenes")
    parser.add_argument("--scene", default="urban")
    parser.add_argument("--frames", type=int, default=2, help="keyframes per capture")
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    groups: list[tuple[ConditionRef, ...]] = [()]
    groups += [(ConditionRef(n, s),) for n in CONDITIONS for s in SEVERITIES]
    job = make_job([args.rig], args.scene, 1, args.frames, args.seed, keyframe_every=1, conditions=groups)
    rigs = job.rig_specs()
    scene = build_job_scene(job, 0, args.frames - 1)
    sessions = [open_rig_session(job, scene, 0, r, rig, None) for r, rig in enumerate(rigs)]
    seconds: dict[int, list[float]] = {r: [] for r in range(len(rigs))}
    stages: dict[int, dict[str, float]] = {r: {"raycast": 0.0, "render": 0.0} for r in range(len(rigs))}
    points: dict[int, int] = {}
    try:
        for _ in range(args.repeat):
            for r, session in enumerate(sessions):
                result = UnitResult()
                tic = time.perf_counter()
                for f in range(args.frames):
                    capture_frame(job, session, r, 0, scene.name, f, np.eye(4), stages[r], result)
                seconds[r].append(time.perf_counter() - tic)
                points[r] = result.points
    finally:
        for session in sessions:
            session.renderer.close()
    clean = statistics.median(seconds[0])
    print(f"{args.rig} on {args.scene}, {args.frames} keyframes per capture, median of {args.repeat}:")
    print(f"{'capture':<22} {'s/keyframe':>10} {'x clean':>8} {'raycast':>8} {'render':>8} {'points':>8}")
    for r, refs in enumerate(groups):
        t = statistics.median(seconds[r])
        label = " + ".join(str(x) for x in refs) or "clean"
        share = {k: v / args.repeat / args.frames for k, v in stages[r].items()}
        print(
            f"{label:<22} {t / args.frames:10.3f} {t / clean:8.2f} {share['raycast']:8.3f} "
            f"{share['render']:8.3f} {points[r] // args.frames:8d}"
        )


if __name__ == "__main__":
    main()
