"""Generator throughput: nuScenes keyframes (32-beam sweep + 6 images at 1600x900) per second on urban.

Runs the same job with 1 and with 2 workers side by side and prints frames/s, their ratio and the
share of worker time in scene building, ray casting, rendering, encoding and writing.

    .venv/bin/python bench/generate.py [--scenes 2] [--frames 40] [--rig nuscenes]

The default scene length is a nuScenes scene's: 40 keyframes (20 s at 2 Hz). Each worker starts a
process and builds its scene once (about 4 s together: imports, recipe, MuJoCo compile, BVH, GL
context), so shorter scenes pay more per keyframe (``--frames 10``: about 15 % less throughput).
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
from pathlib import Path

from tolid_sim.generate import generate, make_job


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rig", default="nuscenes")
    parser.add_argument("--scene", default="urban")
    parser.add_argument("--scenes", type=int, default=2)
    parser.add_argument("--frames", type=int, default=40)
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    args = parser.parse_args()
    job = make_job([args.rig], args.scene, args.scenes, args.frames, seed=0, keyframe_every=1)
    rows = []
    for workers in args.workers:
        out = Path(tempfile.mkdtemp(prefix="bench_generate_"))
        try:
            s = generate(job, out, workers=workers, progress=False)
        finally:
            shutil.rmtree(out, ignore_errors=True)
        rows.append((workers, s))
    base = rows[0][1]["frames"] / rows[0][1]["seconds"]
    render = job.rig_specs()[0].render
    print(
        f"{args.rig} rig on {args.scene}: {args.scenes} scenes x {args.frames} keyframes; "
        f"render quality {render.quality}, shadows {'on' if render.shadows else 'off'}"
    )
    print("| workers | keyframes/s | vs 1st | scene | raycast | render | encode | write |")
    print("|---:|---:|---:|---:|---:|---:|---:|---:|")
    for workers, s in rows:
        fps = s["frames"] / s["seconds"]
        st = s["stage_seconds"]
        busy = sum(st.values()) or 1.0
        shares = " | ".join(
            f"{100 * st.get(k, 0.0) / busy:.0f}%" for k in ("scene", "raycast", "render", "encode", "write")
        )
        print(f"| {workers} | {fps:.3f} | {fps / base:.2f}x | {shares} |")


if __name__ == "__main__":
    main()
