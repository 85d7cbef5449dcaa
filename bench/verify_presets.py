"""Projection-consistency figures of every sensor preset, pooled and split into the static world and
moving bodies, and against another run's corpora at the same range and incidence mix: the measurement
behind "verify figures no worse than before" for a scene change.

    MUJOCO_GL=egl .venv/bin/python bench/verify_presets.py [--scene urban] [--seed 0] [--frames 2]
        [--noise-free] [--preset NAME ...] [--out DIR [--reuse]] [--reference DIR]

For each preset: one scene of ``--frames`` keyframes in the nuScenes layout (as ``tolid-sim generate
--rig R --scene S --scenes 1``) written to ``--out``/<preset>, then :func:`tolid_sim.verify.verify_corpus`
and its pooled figures: median |LiDAR depth − image depth|, p99 relative depth error, class agreement,
occluded fraction. Then, from verify's own comparison per point (:func:`compared_points`): the p99 on the
static world and on moving bodies (|sim/ velocity| > 1 mm/s; the latter also without the scene flow,
points as stored) and the p99 per depth bin. ``--noise-free`` sets every LiDAR's
``noise.range_std_m`` to 0, which leaves the projection's own error. ``--reuse`` reads the corpora an
earlier run left in ``--out`` instead of generating them.

Two worlds differ in where their surfaces lie and how they face the sensor. Range noise gives a
relative depth error σ / r, so a world with a trailer 2.5 m beside the ego reads a higher pooled p99
with the same projection; a divergent beam (nuscenes, ouster128) reports the nearest echo in its
footprint, short of the surface on its axis by about r·tan(θ)·β/2 at incidence θ, so a street whose
façades are seen more obliquely reads a higher median. ``--reference DIR`` (another run's ``--out``,
possibly of an older commit: run this file with that commit's tree first on ``PYTHONPATH``, which then
generates and verifies only) prints, per preset, these corpora's figures weighted to the reference's
mix of (depth, incidence) (:func:`mix_weights`) against the reference's own, with a 95 % interval of the
difference from a bootstrap over both corpora's (keyframe, camera) views. Both are read with the
current code: its comparison of a corpus without scene flow is that of the trees before it.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np
from PIL import Image

from tolid_sim.consistency import consistency_stats
from tolid_sim.formats import nuscenes_verify
from tolid_sim.formats.io import read_depth_png
from tolid_sim.formats.nuscenes import LABELS, NuScenesReader, sim_image_path, sim_points
from tolid_sim.generate import generate, make_job
from tolid_sim.presets import preset_names
from tolid_sim.spec import RigSpec, dump_rig, load_rig
from tolid_sim.verify import verify_corpus

DEPTH_BINS_M = (0.0, 3.0, 5.0, 10.0, 20.0, 40.0, np.inf)
"""Camera z-depth bins (m) of the printed breakdown."""
MIX_DEPTH_EDGES_M = np.geomspace(0.5, 200.0, 34)
"""Depth bin edges (m, each bin 20 % wide) of the mix."""
MIX_INCIDENCE_EDGES_DEG = np.array([30.0, 45.0, 60.0, 70.0, 80.0])
"""Incidence bin edges (degrees between the beam and the surface normal) of the mix."""
MIX_MIN_POINTS = 30
"""A (depth, incidence) cell with fewer of these corpora's points is left out of the mix (its weight
would rest on a handful of points)."""
BOOTSTRAP_ROUNDS = 400
FIGURES = (("median cm", 2), ("p99 rel %", 2), ("agreement %", 3))
"""The figures of :func:`figures`, with their printed decimals."""


def _rig_file(preset: str, noise_free: bool, folder: Path) -> str:
    """The preset's name, or a YAML of it with every LiDAR's range noise off."""
    if not noise_free:
        return preset
    data = load_rig(preset).to_dict()
    for lidar in ([data["lidar"]] if data.get("lidar") else []) + list(data.get("lidars") or []):
        lidar["noise"]["range_std_m"] = 0.0
    path = folder / f"{preset}.yaml"
    dump_rig(RigSpec.model_validate(data), path)
    return str(path)


def compared_points(root: Path) -> dict[str, np.ndarray]:
    """verify's compared points of the corpus at ``root``, pooled over keyframes and cameras; per point
    (M,): ``abs`` |Δz| (m), ``rel`` |Δz| / z, ``z`` camera depth (m), ``incidence`` (degrees, from the
    sim/ ``cos_incidence``), ``ok`` class agreement at the nearest pixel, ``view`` the (keyframe,
    camera) it was compared in, ``moving`` on a moving body; and ``stored`` (K,), the relative error of
    the moving points as stored instead of carried to the camera's time."""
    reader = NuScenesReader(root)
    keys = ("abs", "rel", "z", "incidence", "ok", "view", "moving", "stored")
    parts: dict[str, list[np.ndarray]] = {k: [] for k in keys}
    ego = LABELS.sim_to_raw["ego"]
    view_id = 0
    for i in range(len(reader)):
        sample = reader.sample(i)
        lidar = sample.lidar
        sim = sim_points(lidar)
        n = len(lidar.points)
        compared = nuscenes_verify._opaque_points(lidar, sim)
        compared = np.ones(n, bool) if compared is None else compared
        arrays = {} if sim is None else sim.arrays
        flow = arrays.get("velocity")
        moving = np.zeros(n, bool) if flow is None else np.linalg.norm(flow, axis=1) > 1e-3
        cos_incidence = np.asarray(arrays.get("cos_incidence", np.full(n, np.nan)), np.float64)
        for view in sample.cameras:
            depth = read_depth_png(sim_image_path(view.image_path, "depth"))
            cls = np.asarray(Image.open(sim_image_path(view.image_path, "class")), dtype=np.int64)
            T = view.T_cam_from_lidar(lidar)
            carried = nuscenes_verify._points_at(lidar, sim, view.timestamp)
            s = consistency_stats(
                carried, lidar.labels, depth, cls, view.K, T, keep_arrays=True, unrendered_class=ego,
                compared=compared,
            )  # fmt: skip
            idx = s["_index"]
            parts["abs"].append(s["_abs_err"])
            parts["rel"].append(s["_rel_err"])
            parts["z"].append(np.asarray(carried, np.float64)[idx] @ T[2, :3] + T[2, 3])
            parts["incidence"].append(np.degrees(np.arccos(np.clip(cos_incidence[idx], 0.0, 1.0))))
            parts["ok"].append(s["_class_ok"])
            parts["view"].append(np.full(len(idx), view_id))
            parts["moving"].append(moving[idx])
            stored = consistency_stats(
                lidar.points, lidar.labels, depth, cls, view.K, T, keep_arrays=True, unrendered_class=ego,
                compared=compared & moving,
            )  # fmt: skip
            parts["stored"].append(stored["_rel_err"])
            view_id += 1
    return {k: np.concatenate(v) if v else np.zeros(0) for k, v in parts.items()}


def weighted_quantile(x: np.ndarray, weights: np.ndarray, q: float) -> float:
    """The smallest value of ``x`` (N,) at which the cumulative ``weights`` (N,) reach ``q`` (0..1) of
    their sum; NaN when the weights sum to 0."""
    order = np.argsort(x, kind="stable")
    cum = np.cumsum(weights[order])
    if not len(x) or cum[-1] <= 0:
        return float("nan")
    return float(x[order][min(np.searchsorted(cum, q * cum[-1]), len(x) - 1)])


def figures(e: dict[str, np.ndarray], weights: np.ndarray | None = None) -> tuple[float, float, float]:
    """(median |Δz| cm, p99 |Δz| / z %, class agreement %) of compared points ``e``
    (:func:`compared_points`), each weighted by ``weights`` (None = equally)."""
    w = np.ones(len(e["rel"])) if weights is None else weights
    if not len(w) or w.sum() <= 0:
        return float("nan"), float("nan"), float("nan")
    agreement = float(np.sum(w * e["ok"]) / w.sum())
    return (
        100 * weighted_quantile(e["abs"], w, 0.5),
        100 * weighted_quantile(e["rel"], w, 0.99),
        100 * agreement,
    )


def _mix_cells(e: dict[str, np.ndarray]) -> np.ndarray:
    """(N,) the (depth, incidence) cell of each point; -1 without a depth or an incidence."""
    d = np.digitize(np.nan_to_num(e["z"], nan=1.0), MIX_DEPTH_EDGES_M)
    a = np.digitize(np.nan_to_num(e["incidence"], nan=0.0), MIX_INCIDENCE_EDGES_DEG)
    cell = d * (len(MIX_INCIDENCE_EDGES_DEG) + 1) + a
    return np.where(np.isfinite(e["z"]) & np.isfinite(e["incidence"]), cell, -1)


def mix_weights(e: dict[str, np.ndarray], reference: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Per-point weights ``(of e (N,), of reference (R,))`` on the two corpora's common support: the
    (depth, incidence) cells (:data:`MIX_DEPTH_EDGES_M` x :data:`MIX_INCIDENCE_EDGES_DEG`) holding at
    least :data:`MIX_MIN_POINTS` of ``e``'s points (fewer would rest the weight on a handful). There the
    reference's points weigh 1 and ``e``'s the cell's reference share over its own, which gives ``e`` the
    reference's mix; elsewhere, and for points without a depth or an incidence, both weigh 0."""
    cells = (len(MIX_DEPTH_EDGES_M) + 1) * (len(MIX_INCIDENCE_EDGES_DEG) + 1)

    def counts(c: np.ndarray) -> np.ndarray:
        return np.bincount(c[c >= 0], minlength=cells).astype(np.float64)

    own_cells, ref_cells = _mix_cells(e), _mix_cells(reference)
    n_own, n_ref = counts(own_cells), counts(ref_cells)
    used = n_own >= MIX_MIN_POINTS
    per_cell = np.where(used, n_ref / np.where(used, n_own, 1.0), 0.0)
    own_w = np.where(own_cells >= 0, per_cell[np.maximum(own_cells, 0)], 0.0)
    ref_w = np.where(ref_cells >= 0, used[np.maximum(ref_cells, 0)], False).astype(np.float64)
    return own_w, ref_w


def _by_view(e: dict[str, np.ndarray]) -> dict[int, np.ndarray]:
    """The indices of ``e``'s points compared in each of its views."""
    return {int(v): np.flatnonzero(e["view"] == v) for v in np.unique(e["view"])}


def _select_views(
    e: dict[str, np.ndarray], by_view: dict[int, np.ndarray], views: np.ndarray
) -> dict[str, np.ndarray]:
    """The points of ``e`` compared in ``views`` (a resample of its view ids, repeats kept; ``by_view``
    from :func:`_by_view`)."""
    idx = np.concatenate([by_view[int(v)] for v in views]) if len(views) else np.zeros(0, np.int64)
    return {k: e[k][idx] for k in ("abs", "rel", "z", "incidence", "ok")}


def at_reference_mix(
    e: dict[str, np.ndarray], reference: dict[str, np.ndarray], rng: np.random.Generator
) -> list[tuple[float, float, float, float]]:
    """Per figure of :func:`figures`: (these points at the reference's mix, the reference, both on their
    common support (:func:`mix_weights`), and the 95 % interval of their difference over a bootstrap of
    both corpora's (keyframe, camera) views, each resampled with replacement, :data:`BOOTSTRAP_ROUNDS`
    times)."""
    own_w, ref_w = mix_weights(e, reference)
    own, ref = figures(e, own_w), figures(reference, ref_w)
    own_by_view, ref_by_view = _by_view(e), _by_view(reference)
    own_views, ref_views = np.array(list(own_by_view)), np.array(list(ref_by_view))
    diffs = []
    for _ in range(BOOTSTRAP_ROUNDS):
        a = _select_views(e, own_by_view, rng.choice(own_views, len(own_views)))
        b = _select_views(reference, ref_by_view, rng.choice(ref_views, len(ref_views)))
        a_w, b_w = mix_weights(a, b)
        diffs.append(np.subtract(figures(a, a_w), figures(b, b_w)))
    lo, hi = np.nanpercentile(np.array(diffs), [2.5, 97.5], axis=0)
    return [(own[i], ref[i], float(lo[i]), float(hi[i])) for i in range(len(FIGURES))]


def by_depth(e: dict[str, np.ndarray]) -> str:
    """The share of compared points and their p99 relative depth error (%) per :data:`DEPTH_BINS_M` bin."""
    b = np.digitize(e["z"], DEPTH_BINS_M[1:-1])
    cells = []
    for k, (lo, hi) in enumerate(zip(DEPTH_BINS_M[:-1], DEPTH_BINS_M[1:], strict=True)):
        here = e["rel"][b == k]
        name = f"{lo:.0f}-{hi:.0f}" if np.isfinite(hi) else f">{lo:.0f}"
        p99 = f"{_p99(here):.2f}" if len(here) else "-"
        cells.append(f"{name} m {100 * len(here) / max(len(b), 1):.0f}% {p99}")
    return "    by depth (share, p99 rel %): " + "; ".join(cells)


def _p99(rel: np.ndarray) -> float:
    """The 99th percentile of ``rel`` in %; NaN when empty."""
    return float(np.percentile(rel, 99) * 100) if len(rel) else float("nan")


def _has_point_indices() -> bool:
    """Whether this tree's ``consistency_stats`` names its compared points (a tree older than that, on
    ``PYTHONPATH``, generates and verifies only)."""
    probe = consistency_stats(
        np.array([[0.0, 0.0, 1.0]]), np.zeros(1), np.ones((2, 2)), None, np.eye(3), keep_arrays=True
    )
    return "_index" in probe


def _corpus(folder: Path) -> Path:
    """The one rig corpus (a folder with a manifest) under ``folder``."""
    (root,) = [p.parent for p in sorted(folder.rglob("manifest.json"))]
    return root


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scene", default="urban")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--frames", type=int, default=2)
    parser.add_argument("--noise-free", action="store_true", help="every LiDAR's range noise off")
    parser.add_argument("--preset", action="append", help="a sensor preset (default: every one)")
    parser.add_argument("--out", type=Path, default=None, help="keep the corpora here (default: a temp dir)")
    parser.add_argument(
        "--reuse",
        action="store_true",
        help="verify and analyse the corpora already in --out, generating none",
    )
    parser.add_argument(
        "--reference", type=Path, default=None, help="another run's --out: compare at its depth/incidence mix"
    )
    args = parser.parse_args(argv)
    presets = args.preset or preset_names("sensors")
    analyse = _has_point_indices()
    with tempfile.TemporaryDirectory() as tmp:
        out = args.out or Path(tmp)
        out.mkdir(parents=True, exist_ok=True)
        noise = "off" if args.noise_free else "on"
        print(f"{args.scene} seed {args.seed}, 1 scene x {args.frames} keyframes, LiDAR range noise {noise}")
        print("pooled: median cm / p99 rel % / agreement % / occluded %;  p99 rel %: static, moving [stored]")
        for preset in presets:
            if not args.reuse:
                rig = _rig_file(preset, args.noise_free, out)
                job = make_job([rig], args.scene, 1, args.frames, args.seed, keyframe_every=1)
                generate(job, out / preset, workers=1, progress=False)
            root = _corpus(out / preset)
            report = verify_corpus(root)
            a = report.consistency.get("all cameras", {})
            line = (
                f"{preset:14s} {'ok' if report.ok else 'FAIL'}  {a['median_abs_depth_error_m'] * 100:.2f} / "
                f"{a['p99_rel_depth_error'] * 100:.2f} / {a['class_agreement'] * 100:.3f} / "
                f"{a['occluded_fraction'] * 100:.2f}"
            )
            if not analyse:
                print(f"{line}  (n = {a['n_compared']})", flush=True)
                continue
            e = compared_points(root)
            static, moving = _p99(e["rel"][~e["moving"]]), _p99(e["rel"][e["moving"]])
            print(f"{line};  {static:.2f}, {moving:.2f} [{_p99(e['stored']):.2f}]  (n = {a['n_compared']})")
            print(by_depth(e), flush=True)
            if args.reference is not None and (args.reference / preset).is_dir():
                ref = compared_points(_corpus(args.reference / preset))
                rows = at_reference_mix(e, ref, np.random.default_rng(args.seed))
                text = ", ".join(
                    f"{name} {own:.{d}f} vs {there:.{d}f} [{lo:+.{d}f}, {hi:+.{d}f}]"
                    for (name, d), (own, there, lo, hi) in zip(FIGURES, rows, strict=True)
                )
                print(
                    f"    at the reference's mix (vs reference [95 % CI of the difference]): {text}",
                    flush=True,
                )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
