"""``tolid-sim verify``: a corpus' integrity and its projection consistency, from the stored files alone.

Integrity: every table row's links resolve, every referenced file exists with the right size, dtype and
shape, and nothing is truncated or corrupt (each problem is named with its file and frame).
Consistency (nuScenes layout with ``sim/`` ground truth): every keyframe's points projected with the
stored calibration are compared with the stored depth and class images of each camera.
"""

from __future__ import annotations

import argparse
import json
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from PIL import Image

from .errors import UserError
from .formats.nuscenes import TABLES

MAX_PROBLEMS_SHOWN = 20


@dataclass
class VerifyReport:
    root: Path
    fmt: str
    problems: list[str] = field(default_factory=list)
    counts: dict[str, int] = field(default_factory=dict)
    consistency: dict[str, dict] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return not self.problems

    def problem(self, where: str, what: str) -> None:
        self.problems.append(f"{where}: {what}")

    def text(self) -> str:
        lines = [f"verify {self.root} ({self.fmt})"]
        lines.append("  " + ", ".join(f"{k} {v}" for k, v in self.counts.items()))
        for name, s in self.consistency.items():
            lines.append(
                f"  consistency {name}: {s['n_compared']} points compared of {s['n_visible']} visible, depth "
                f"median |err| {100 * s['median_abs_depth_error_m']:.2f} cm, p99 rel err "
                f"{100 * s['p99_rel_depth_error']:.2f} %, class agreement "
                f"{100 * s['class_agreement']:.2f} %, visibility violations {s['visibility_violations']}"
            )
        if self.ok:
            lines.append("  OK: integrity checks passed")
        else:
            lines.append(f"  FAILED: {len(self.problems)} problem(s)")
            lines += [f"    {p}" for p in self.problems[:MAX_PROBLEMS_SHOWN]]
            if len(self.problems) > MAX_PROBLEMS_SHOWN:
                lines.append(f"    ... and {len(self.problems) - MAX_PROBLEMS_SHOWN} more")
        return "\n".join(lines)


def _check_image(
    report: VerifyReport, where: str, path: Path, size: tuple[int, int], mode: str | None
) -> bool:
    if not path.exists():
        report.problem(where, f"{path} missing")
        return False
    try:
        with Image.open(path) as im:
            im.load()
            if im.size != size:
                report.problem(where, f"{path} is {im.size[0]}x{im.size[1]}, expected {size[0]}x{size[1]}")
                return False
            mode_ok = im.mode.startswith("I;16") if mode == "I;16" else im.mode == mode
            if not mode_ok:
                report.problem(where, f"{path} has pixel mode {im.mode}, expected {mode}")
                return False
    except (OSError, SyntaxError) as err:
        report.problem(where, f"{path} is corrupt or truncated ({err})")
        return False
    return True


def verify_nuscenes(root: Path, consistency: bool = True, max_samples: int | None = None) -> VerifyReport:
    report = VerifyReport(root, "nuscenes")
    versions = sorted(p for p in root.glob("v1.0-*") if p.is_dir())
    if len(versions) != 1:
        raise UserError(f"{root}: expected one v1.0-* table folder, found {len(versions)}")
    tdir = versions[0]
    tables: dict[str, list[dict]] = {}
    for name in TABLES:
        if name == "lidarseg":
            continue
        path = tdir / f"{name}.json"
        try:
            tables[name] = json.loads(path.read_text())
        except FileNotFoundError:
            report.problem("tables", f"{path} missing")
            tables[name] = []
        except json.JSONDecodeError as err:
            report.problem("tables", f"{path} is corrupt JSON (line {err.lineno})")
            tables[name] = []
    seg_path = tdir / "lidarseg.json"
    tables["lidarseg"] = json.loads(seg_path.read_text()) if seg_path.exists() else []
    tok = {name: {r["token"]: r for r in rows} for name, rows in tables.items()}

    def link(where: str, table: str, value: str, allow_empty: bool = False) -> None:
        if allow_empty and value == "":
            return
        if value not in tok[table]:
            report.problem(where, f"token {value!r} not found in {table}")

    for r in tables["calibrated_sensor"]:
        link(f"calibrated_sensor {r['token']}", "sensor", r["sensor_token"])
    for r in tables["scene"]:
        where = f"scene {r['name']}"
        link(where, "log", r["log_token"])
        link(where, "sample", r["first_sample_token"])
        link(where, "sample", r["last_sample_token"])
    for r in tables["sample"]:
        link(f"sample {r['token']}", "scene", r["scene_token"])
        link(f"sample {r['token']}", "sample", r["prev"], True)
        link(f"sample {r['token']}", "sample", r["next"], True)
    for r in tables["sample_annotation"]:
        where = f"sample_annotation {r['token']}"
        link(where, "sample", r["sample_token"])
        link(where, "instance", r["instance_token"])
        link(where, "visibility", r["visibility_token"])
        for a in r["attribute_tokens"]:
            link(where, "attribute", a)
    for r in tables["map"]:
        if r.get("filename") and not (root / r["filename"]).exists():
            report.problem(f"map {r['token']}", f"{root / r['filename']} missing")
    for r in tables["instance"]:
        link(f"instance {r['token']}", "category", r["category_token"])
    seg_by_sd = {r["sample_data_token"]: r["filename"] for r in tables["lidarseg"]}
    for r in tables["lidarseg"]:
        link(f"lidarseg {r['token']}", "sample_data", r["sample_data_token"])
    n_categories = len(tables["category"])
    sample_scene = {s["token"]: s["scene_token"] for s in tables["sample"]}
    scene_name = {s["token"]: s["name"] for s in tables["scene"]}
    modality = {}
    channel = {}
    for cs in tables["calibrated_sensor"]:
        s = tok["sensor"].get(cs["sensor_token"])
        if s is not None:
            modality[cs["token"]], channel[cs["token"]] = s["modality"], s["channel"]
    points_per_sd: dict[str, int] = {}
    n_images = n_sweeps = n_points = 0
    for sd in tables["sample_data"]:
        scene = scene_name.get(sample_scene.get(sd["sample_token"], ""), "?")
        where = f"frame {scene} @ {sd['timestamp']} ({sd['token']})"
        link(where, "sample", sd["sample_token"])
        link(where, "ego_pose", sd["ego_pose_token"])
        link(where, "calibrated_sensor", sd["calibrated_sensor_token"])
        link(where, "sample_data", sd["prev"], True)
        link(where, "sample_data", sd["next"], True)
        path = root / sd["filename"]
        kind = modality.get(sd["calibrated_sensor_token"])
        ch = channel.get(sd["calibrated_sensor_token"], "?")
        stem = Path(sd["filename"]).name.split(".")[0]
        sim_dir = root / "sim" / ch
        if not path.exists():
            report.problem(where, f"{path} missing")
            continue
        if kind == "lidar":
            n_sweeps += 1
            size = path.stat().st_size
            if size == 0 or size % 20:
                report.problem(
                    where, f"{path} has {size} bytes: not a whole number of 5-float32 points (truncated?)"
                )
                continue
            n = size // 20
            points_per_sd[sd["token"]] = n
            n_points += n
            cloud = np.fromfile(path, dtype=np.float32)
            if not np.isfinite(cloud).all():
                report.problem(where, f"{path} contains NaN or infinite values")
            if sd["token"] in seg_by_sd:
                seg = root / seg_by_sd[sd["token"]]
                if not seg.exists():
                    report.problem(where, f"{seg} missing")
                elif seg.stat().st_size != n:
                    report.problem(where, f"{seg} has {seg.stat().st_size} labels for {n} points")
                elif np.fromfile(seg, dtype=np.uint8).max(initial=0) >= n_categories:
                    report.problem(where, f"{seg} holds a label outside the {n_categories} categories")
            elif sd["is_key_frame"] and tables["lidarseg"]:
                report.problem(where, "keyframe sweep without lidarseg labels")
            npz = sim_dir / f"{stem}.npz"
            if npz.exists():
                try:
                    with np.load(npz) as z:
                        for key in ("instance", "time"):
                            if key not in z or len(z[key]) != n:
                                report.problem(where, f"{npz}: {key} missing or not {n} long")
                except (OSError, ValueError) as err:
                    report.problem(where, f"{npz} is corrupt ({err})")
            elif (root / "sim").exists():
                report.problem(where, f"{npz} missing")
        elif kind == "camera":
            n_images += 1
            size = (int(sd["width"]), int(sd["height"]))
            _check_image(report, where, path, size, "RGB")
            if (root / "sim").exists():
                for suffix in ("depth", "class", "instance"):
                    _check_image(report, where, sim_dir / f"{stem}_{suffix}.png", size, "I;16")
        else:
            report.problem(where, "sample_data of an unknown sensor")
    report.counts = {
        "scenes": len(tables["scene"]), "samples": len(tables["sample"]), "sweeps": n_sweeps,
        "images": n_images, "points": n_points, "annotations": len(tables["sample_annotation"]),
    }  # fmt: skip
    if consistency and report.ok and (root / "sim").exists():
        report.consistency = nuscenes_consistency(root, max_samples)
    return report


def nuscenes_consistency(root: Path, max_samples: int | None = None) -> dict[str, dict]:
    """Per-camera and overall projection-consistency figures of the stored keyframes."""
    from .consistency import consistency_stats, merge_stats
    from .formats.io import read_depth_png
    from .formats.nuscenes import NuScenesReader

    reader = NuScenesReader(root)
    per_camera: dict[str, list] = defaultdict(list)
    n = len(reader) if max_samples is None else min(len(reader), max_samples)
    for i in range(n):
        sample = reader.sample(i)
        lidar = sample.lidar
        if lidar.labels is None:
            continue
        for view in sample.cameras:
            stem = view.image_path.name.split(".")[0]
            sim_dir = root / "sim" / view.channel
            depth = read_depth_png(sim_dir / f"{stem}_depth.png")
            cls = np.asarray(Image.open(sim_dir / f"{stem}_class.png"), dtype=np.int64)
            stats = consistency_stats(
                lidar.points, lidar.labels, depth, cls, view.K, view.T_cam_from_lidar(lidar), keep_arrays=True
            )
            per_camera[view.channel].append(stats)
    out = {ch: merge_stats(s) for ch, s in sorted(per_camera.items())}
    if per_camera:
        out["all cameras"] = merge_stats([s for v in per_camera.values() for s in v])
    return out


def verify_semantickitti(root: Path) -> VerifyReport:
    from .formats.semantickitti import parse_calib

    report = VerifyReport(root, "semantickitti")
    seqs = (
        sorted(p for p in (root / "sequences").iterdir() if p.is_dir())
        if (root / "sequences").is_dir()
        else []
    )
    if not seqs:
        raise UserError(f"{root}: not a SemanticKITTI corpus (no sequences/*)")
    n_scans = n_points = 0
    for seq in seqs:
        try:
            parse_calib(seq / "calib.txt")
        except UserError as err:
            report.problem(f"sequence {seq.name}", str(err))
        scans = sorted((seq / "velodyne").glob("*.bin"))
        poses = (seq / "poses.txt").read_text().splitlines() if (seq / "poses.txt").exists() else []
        if len(poses) != len(scans):
            report.problem(f"sequence {seq.name}", f"poses.txt has {len(poses)} lines for {len(scans)} scans")
        for scan in scans:
            where = f"frame {seq.name}/{scan.stem}"
            size = scan.stat().st_size
            n_scans += 1
            if size == 0 or size % 16:
                report.problem(
                    where, f"{scan} has {size} bytes: not a whole number of 4-float32 points (truncated?)"
                )
                continue
            n = size // 16
            n_points += n
            label = seq / "labels" / f"{scan.stem}.label"
            if not label.exists():
                report.problem(where, f"{label} missing")
            elif label.stat().st_size != 4 * n:
                report.problem(where, f"{label} has {label.stat().st_size // 4} labels for {n} points")
            image = seq / "image_2" / f"{scan.stem}.png"
            if image.exists():
                try:
                    with Image.open(image) as im:
                        im.load()
                except (OSError, SyntaxError) as err:
                    report.problem(where, f"{image} is corrupt or truncated ({err})")
            else:
                report.problem(where, f"{image} missing")
    report.counts = {"sequences": len(seqs), "scans": n_scans, "points": n_points}
    return report


def verify_corpus(root: Path, consistency: bool = True, max_samples: int | None = None) -> VerifyReport:
    """Verify the corpus at ``root`` (format from its manifest, else from its layout)."""
    root = Path(root)
    if not root.is_dir():
        raise UserError(f"{root}: corpus folder not found")
    manifest = root / "manifest.json"
    fmt = None
    if manifest.exists():
        try:
            fmt = json.loads(manifest.read_text()).get("format")
        except json.JSONDecodeError:
            raise UserError(f"{manifest}: corrupt manifest") from None
    if fmt is None:
        fmt = "semantickitti" if (root / "sequences").is_dir() else "nuscenes"
    if fmt == "semantickitti":
        return verify_semantickitti(root)
    return verify_nuscenes(root, consistency, max_samples)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("corpus", type=Path, help="a corpus folder (DIR/<rig-name>)")
    parser.add_argument("--no-consistency", action="store_true", help="integrity checks only")
    parser.add_argument("--max-samples", type=int, default=None, help="consistency on the first N keyframes")


def run(args: argparse.Namespace) -> int:
    report = verify_corpus(args.corpus, not args.no_consistency, args.max_samples)
    print(report.text())
    return 0 if report.ok else 1
